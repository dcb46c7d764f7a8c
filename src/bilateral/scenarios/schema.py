"""A scenario: every parameter of one experiment, validated, with a TOML form.

A scenario has named sections, each a frozen parameter dataclass::

    [sim] [master] [slave] [encoder] [estimators] [controller] [operator] [environment]

plus a few descriptive keys (``name``, ``summary``, ``figure``, ``rationale``).
Presets live in ``presets/*.toml`` and only state what differs from the defaults;
``Scenario.to_toml()`` writes the fully resolved form, which loads back to the
same scenario (``bilateral show NAME`` prints it, ``scenario.toml`` in every run
folder is it).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from typing import Any

from .._params import allowed_text
from ..controllers.bilateral import BilateralParams
from ..devices import EstimatorParams
from ..errors import ConfigError
from ..plants.environment import WallParams
from ..plants.motor import EncoderParams, MotorParams
from ..plants.operator import OperatorParams
from ..sim.params import SimParams

SECTIONS: dict[str, type] = {
    "sim": SimParams,
    "master": MotorParams,
    "slave": MotorParams,
    "encoder": EncoderParams,
    "estimators": EstimatorParams,
    "controller": BilateralParams,
    "operator": OperatorParams,
    "environment": WallParams,
}
DESCRIPTIVE = ("name", "summary", "figure", "rationale")


def _build_section(section: str, values: dict[str, Any]):
    cls = SECTIONS[section]
    names = {f.name for f in dataclasses.fields(cls)}
    for key in values:
        if key not in names:
            raise ConfigError(f"{section}.{key}", "unknown key",
                              "one of " + ", ".join(sorted(names)))
    try:
        return cls(**values)
    except ConfigError as err:
        raise ConfigError(f"{section}.{err.key}", err.message, err.allowed) from None


@dataclass(frozen=True)
class Scenario:
    """One fully specified experiment."""

    name: str = "custom"
    summary: str = ""
    figure: str = ""
    rationale: str = ""
    sim: SimParams = field(default_factory=SimParams)
    master: MotorParams = field(default_factory=MotorParams)
    slave: MotorParams = field(default_factory=MotorParams)
    encoder: EncoderParams = field(default_factory=EncoderParams)
    estimators: EstimatorParams = field(default_factory=EstimatorParams)
    controller: BilateralParams = field(default_factory=BilateralParams)
    operator: OperatorParams = field(default_factory=OperatorParams)
    environment: WallParams = field(default_factory=WallParams)

    def __post_init__(self) -> None:
        _check_integrator(self)

    # -- construction -------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scenario:
        """Build from a nested mapping (parsed TOML); unknown keys are errors."""
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            if key in DESCRIPTIVE:
                if not isinstance(value, str):
                    raise ConfigError(key, f"expected a string, got {value!r}", "a string")
                kwargs[key] = value
            elif key in SECTIONS:
                if not isinstance(value, dict):
                    raise ConfigError(key, "expected a table", f"[{key}] with keys")
                kwargs[key] = _build_section(key, value)
            else:
                raise ConfigError(key, "unknown key",
                                  "one of " + ", ".join(list(DESCRIPTIVE) + list(SECTIONS)))
        return cls(**kwargs)

    @classmethod
    def from_toml(cls, text: str) -> Scenario:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise ConfigError("scenario", f"not valid TOML: {err}") from None
        return cls.from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {k: getattr(self, k) for k in DESCRIPTIVE}
        for section in SECTIONS:
            data[section] = dataclasses.asdict(getattr(self, section))
        return data

    # -- changes --------------------------------------------------------------------
    def get(self, key: str) -> Any:
        """Value of a dotted key such as ``"controller.force_gain"``."""
        section, _, name = key.partition(".")
        if section in DESCRIPTIVE and not name:
            return getattr(self, section)
        if section not in SECTIONS or not name:
            raise ConfigError(key, "unknown key", "section.field, e.g. controller.force_gain")
        obj = getattr(self, section)
        if not hasattr(obj, name):
            names = sorted(f.name for f in dataclasses.fields(obj))
            raise ConfigError(key, "unknown key", "one of " + ", ".join(names))
        return getattr(obj, name)

    def with_changes(self, changes: dict[str, Any]) -> Scenario:
        """A new, validated scenario with dotted keys changed."""
        data = self.to_dict()
        for key, value in changes.items():
            self.get(key)  # unknown keys fail here with the allowed names
            section, _, name = key.partition(".")
            if name:
                data[section][name] = value
            else:
                data[section] = value
        return Scenario.from_dict(data)

    # -- output ----------------------------------------------------------------------
    def to_toml(self, comments: bool = True) -> str:
        """The fully resolved scenario as TOML, with units, meaning and source as comments."""
        lines = []
        for key in DESCRIPTIVE:
            lines.append(f"{key} = {_toml_value(getattr(self, key))}")
        for section in SECTIONS:
            lines.append("")
            lines.append(f"[{section}]")
            obj = getattr(self, section)
            for f in dataclasses.fields(obj):
                text = f"{f.name} = {_toml_value(getattr(obj, f.name))}"
                if comments:
                    meta = f.metadata
                    note = meta.get("doc", "")
                    note += f"; allowed {allowed_text(meta)}" if meta else ""
                    if meta.get("source"):
                        note += f"; source: {meta['source']}"
                    text = f"{text:<44} # {note}"
                lines.append(text)
        return "\n".join(lines) + "\n"


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
        return f'"{escaped}"'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def _check_integrator(sc: Scenario) -> None:
    """Refuse stiffness/damping that the fixed physics sub-step cannot integrate stably.

    Semi-implicit Euler on ``m x'' = -k x - d x'`` is accurate for ``dt sqrt(k/m) << 1``
    and stable for ``dt d / m < 2``; we demand ``dt sqrt(k/m) <= 0.2`` and
    ``dt d / m <= 0.5`` so the simulated contact is faithful, not just bounded.
    """
    dt = sc.sim.period_s / sc.sim.substeps
    m_master = sc.master.mass_kg + sc.operator.hand_mass_kg
    checks = [
        ("operator.hand_stiffness_n_per_m", sc.operator.hand_stiffness_n_per_m, m_master, "k"),
        ("operator.hand_damping_n_s_per_m",
         sc.operator.hand_damping_n_s_per_m + sc.master.viscous_n_s_per_m, m_master, "d"),
        ("master.viscous_n_s_per_m", sc.master.viscous_n_s_per_m, m_master, "d"),
        ("slave.viscous_n_s_per_m", sc.slave.viscous_n_s_per_m, sc.slave.mass_kg, "d"),
    ]
    if sc.environment.enabled:
        checks += [
            ("environment.stiffness_n_per_m", sc.environment.stiffness_n_per_m,
             sc.slave.mass_kg, "k"),
            ("environment.damping_n_s_per_m",
             sc.environment.damping_n_s_per_m + sc.slave.viscous_n_s_per_m, sc.slave.mass_kg, "d"),
        ]
    for key, value, mass, kind in checks:
        if kind == "k":
            limit = mass * (0.2 / dt) ** 2
            unit = "N/m"
        else:
            limit = 0.5 * mass / dt
            unit = "N s/m"
        if value > limit:
            raise ConfigError(
                key, f"{value:g} is too {'stiff' if kind == 'k' else 'damped'} for the physics "
                f"sub-step {dt:g} s (raise sim.substeps)",
                f"<= {limit:.4g} {unit} at sim.substeps = {sc.sim.substeps}")
    if sc.sim.duration_s < sc.sim.period_s:
        raise ConfigError("sim.duration_s", "shorter than one control period",
                          f">= sim.period_s = {sc.sim.period_s:g} s")
