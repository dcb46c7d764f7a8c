"""The record of one stability test's findings: :class:`Verdict` (``bilateral stability``).

Apart from :mod:`.stability` because the loop analyses that make verdicts
(:mod:`.teleop_loop`, :mod:`.network_loop`, :mod:`.predictor_loop`) are also what
:mod:`.stability` runs: the record sits below both (``tests/test_layers.py``: no circle).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np


@dataclass
class Verdict:
    """What one stability test says for one scenario.

    Attributes
    ----------
    test : str
        Key of the test in :data:`bilateral.analysis.stability.TESTS`.
    model : str
        What is analysed, in words.
    delay_s : float
        The delay the model is evaluated at (s): ``D_c`` for eq 66, ``T_rt`` for the built loop.
    stable : bool or None
        The verdict at that delay (None: inconclusive, e.g. an infeasible sufficient test).
    delay_independent : bool or None
        Stable for every constant delay.
    delay_margin_s : float or None
        Exact delay margin (``inf`` if delay-independent); None if the test gives none.
    details : dict
        Test-specific values (matrices, Hurwitz checks, sup |p1/p0|, ...).
    head : str
        The test's findings in words (the start of :meth:`summary`).
    """

    test: str
    model: str
    delay_s: float
    stable: bool | None
    delay_independent: bool | None
    delay_margin_s: float | None
    details: dict = field(default_factory=dict)
    head: str = ""

    def summary(self) -> str:
        """One line: the findings, then the verdict at ``delay_s``."""
        if self.delay_independent:
            tail = "stable for every constant delay -> STABLE"
        elif self.delay_margin_s is not None:
            word = "STABLE" if self.stable else "UNSTABLE"
            tail = (f"delay margin {self.delay_margin_s * 1e3:.4g} ms vs delay "
                    f"{self.delay_s * 1e3:.4g} ms -> {word}")
        else:
            tail = {True: "STABLE", False: "UNSTABLE", None: "inconclusive"}[self.stable]
        return f"{self.head}; {tail}" if self.head else tail

    def to_json(self) -> dict:
        """JSON-safe dict: an infinite margin is ``null`` with ``delay_independent = true``."""
        out = asdict(self)
        m = out["delay_margin_s"]
        out["delay_margin_s"] = None if m is None or not math.isfinite(m) else float(m)
        out["details"] = _jsonable(out["details"])
        out.pop("head")
        out["summary"] = self.summary()
        return out


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.bool_ | bool):
        return bool(value)
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    return value


