"""``sweep.toml``: a sweep's scenario and plan, enough to rerun it exactly.

``bilateral sweep DIR/sweep.toml --out NEW`` reruns it; ``--resume`` compares the
plan it is given with the one stored (the chunk size is an execution setting: the
stored one is used, since results do not depend on it).
"""

from __future__ import annotations

import tomllib
from typing import Any

import tomli_w

from ..errors import ConfigError
from .plan import Plan, make_plan

HEADER = "# a bilateral sweep; rerun it with: bilateral sweep sweep.toml --out NEW_FOLDER\n"


def plan_record(plan: Plan) -> dict[str, Any]:
    """The plan as plain data (no chunk size: it is not part of the result)."""
    return {
        "points": plan.n_points,
        "dims": list(plan.dims),
        "shape": list(plan.shape),
        "samples": plan.samples,
        "seed": plan.seed,
        "metrics": list(plan.metrics),
        "stability": plan.stability,
        "axis": [{"key": a.key, "spacing": a.spacing, "text": a.text, "values": list(a.values)}
                 for a in plan.axes],
        "random": [{"key": d.key, "distribution": d.text} for d in plan.draws],
    }


def plan_to_toml(plan: Plan) -> str:
    from .._version import __version__

    data = {"sweep": {**plan_record(plan), "chunk": plan.chunk, "bilateral_version": __version__},
            "scenario": plan.scenario.to_dict()}
    return HEADER + tomli_w.dumps(data)


def is_sweep_file(text: str) -> bool:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return False
    return isinstance(data.get("sweep"), dict) and isinstance(data.get("scenario"), dict)


def plan_from_toml(text: str, chunk: int | None = None) -> Plan:
    """Rebuild a plan from ``sweep.toml`` (``chunk`` overrides the stored one)."""
    from ..scenarios import Scenario

    try:
        data = tomllib.loads(text)
        sw, scd = data["sweep"], data["scenario"]
    except (tomllib.TOMLDecodeError, KeyError, TypeError):
        raise ConfigError("sweep.toml", "not a sweep file",
                          "a sweep.toml written by bilateral sweep") from None
    sc = Scenario.from_dict(scd)
    grid = {a["key"]: (a["text"] if a["spacing"] in ("linear", "log") else a["values"])
            for a in sw.get("axis", [])}
    random = {d["key"]: d["distribution"] for d in sw.get("random", [])}
    plan = make_plan(sc, grid=grid, random=random or None, samples=sw.get("samples") or None,
                     seed=sw.get("seed", 0), metrics=sw.get("metrics"),
                     stability=sw.get("stability", False),
                     chunk=chunk if chunk is not None else sw.get("chunk"))
    stored = {k: sw[k] for k in plan_record(plan) if k in sw}
    if stored != plan_record(plan):
        raise ConfigError("sweep.toml", "the stored values differ from the ones its axes give now",
                          "a sweep.toml of this version of bilateral")
    return plan
