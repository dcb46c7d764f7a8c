"""Devices with n independent axes: per-axis parameter lists and the one-axis scenarios.

A scenario with ``sim.axes = n`` describes a Cartesian set-up: every device has
n axes, each a linear motor of its own with its own encoder, estimators,
controller, hand and wall plane, and no coupling between them. A numeric key of
a per-axis section takes one number (all axes) or a list of n numbers (axis
``a`` takes entry ``a``). The sections in :attr:`World.shared_sections
<bilateral.scenarios.worlds.World.shared_sections>` are shared by all axes
(``sim``; the network channels, because one packet per tick carries every axis)
and take one number only. List-valued keys (waypoint times, current steps) are
shared by all axes too.

Because the axes are independent, the simulator runs axis ``a`` of batch element
``b`` as batch column ``b n + a`` of the one-axis loop
(:func:`bilateral.sim.simulate.simulate`): a run with n axes equals, axis by
axis, n one-axis runs of :func:`axis_scenarios`, bit for bit. A coupled
multi-joint device will need the columns of one element to see each other; they
are adjacent for that reason.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from ..errors import ConfigError


def _per_axis_fields(sc) -> list[tuple[str, str, tuple]]:
    """``(section, field, values)`` of every key given as a per-axis list."""
    out = []
    for section, obj in sc.sections.items():
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if isinstance(value, tuple) and not isinstance(f.default, tuple):
                out.append((section, f.name, value))
    return out


def check_axes(sc) -> tuple[tuple[str, str, tuple], ...]:
    """Refuse per-axis lists of the wrong length, or in a section shared by all axes.

    Returns the per-axis lists (kept by the scenario, so that a batch of a
    thousand one-axis copies does not look for them again).
    """
    n = sc.sim.axes
    if n > 1 and sc.sim.axis != 0:
        raise ConfigError("sim.axis", f"{sc.sim.axis} with sim.axes = {n} (the axes are 0..{n - 1})",
                          "0 when sim.axes > 1")
    for section, name, values in _per_axis_fields(sc):
        key = f"{section}.{name}"
        if section in sc.spec.shared_sections:
            raise ConfigError(key, f"is shared by all axes, got a list {list(values)}", "one number")
        if len(values) != n:
            raise ConfigError(key, f"{len(values)} values for sim.axes = {n}",
                              f"one number or a list of {n}")
    return tuple(_per_axis_fields(sc))


def axis_scenarios(sc) -> list:
    """The n one-axis scenarios of a scenario with ``sim.axes = n`` (``[sc]`` if n = 1).

    Axis ``a`` takes entry ``a`` of every per-axis list and has ``sim.axes = 1``,
    ``sim.axis = a`` (which seeds its random intent:
    :func:`bilateral.plants.operator.intent_seed`). Running these as a batch of
    one-axis runs is what a run with n axes is.
    """
    lists = sc.__dict__.get("_axis_lists")
    if lists is None:
        lists = _per_axis_fields(sc)
    n = sc.sim.axes
    if n == 1 and not lists:
        return [sc]
    out = []
    for a in range(n):
        changes: dict[str, Any] = {f"{section}.{name}": values[a] for section, name, values in lists}
        changes.update({"sim.axes": 1, "sim.axis": a})
        out.append(sc.with_changes(changes))
    return out
