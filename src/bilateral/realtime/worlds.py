"""The worlds with a two-process form, and one side's arrays in its world's own row layout.

A real-time side runs its world's steps (:class:`bilateral.sim._shared.SideSteps`,
``RT_SIDES`` of the world's module in :mod:`bilateral.worlds`) on the world's parameter and state
arrays, assembled by the world's own simulator assembly for the scenario's
one-axis scenarios: ``P (N_P, n)``, ``S (N_S, n)``, one column per axis, the
layout of a vector chunk of width n. So the parameters, the initial state and
every kernel are the simulation's; this module only finds them, in the world's
registry entry (:attr:`bilateral.scenarios.worlds.World.realtime`): no world is
named here, and a world that defines ``RT_SIDES`` runs in real time.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import devices as dev
from ..errors import ConfigError
from ..scenarios.worlds import WORLDS, RealtimeForm

# worlds with a two-process form (their world modules define RT_SIDES)
RT_WORLDS = tuple(name for name, world in WORLDS.items() if world.realtime is not None)


def realtime_form(world: str) -> RealtimeForm:
    """The real-time form of ``world`` (ConfigError, key ``world``, if it has none)."""
    entry = WORLDS.get(world)
    if entry is None or entry.realtime is None:
        raise ConfigError("world", f"no real-time form for world {world!r}", ", ".join(RT_WORLDS))
    return entry.realtime


def world_sides(world) -> dict:
    """``{device name: SideSteps}``: the peers of a world, or of a scenario's roster.

    ``world``: a scenario (its world's sides for its roster: a multilateral scenario's
    ``master.1 .. slave.p``), or a world's name where its sides are fixed (``master``,
    ``slave``); the name of a world whose roster is the scenario's is refused (ConfigError).
    """
    if not isinstance(world, str):
        return dict(realtime_form(world.world).sides_for(world))
    form = realtime_form(world)
    if form.shaped:
        raise ConfigError("world", f"the devices of world {world!r} follow the scenario's roster",
                          "a scenario of that world")
    return dict(form.sides)


def world_arrays(scenario) -> tuple[np.ndarray, np.ndarray]:
    """``(P, S)`` of the scenario's world, one column per axis (the simulator's assembly).

    Column ``a`` is axis ``a``'s one-axis scenario (:meth:`Scenario.axis_scenarios`),
    exactly as the simulator packs element 0 of a run with n axes.
    """
    arrays = realtime_form(scenario.world).assemble(scenario.axis_scenarios())
    return np.ascontiguousarray(arrays["P"]), np.ascontiguousarray(arrays["S"])


def signal_rows(world: str, names) -> tuple[int, ...]:
    """The state rows the world records its signals ``names`` from."""
    return realtime_form(world).signal_rows(names)


# what each world's payload carries, by sender: the kind of each value, in send-row order
# ('position' m or rad, 'velocity' per s, 'force' N or N m of a DOB estimate, 'current' A)
PAYLOAD_KINDS = {
    ("bilateral", "master"): ("position", "velocity", "force"),
    ("bilateral", "slave"): ("position", "velocity", "force"),
    ("network", "master"): ("current",),
    ("network", "slave"): ("position", "velocity", "force"),
    # every device of the multilateral world sends (x_enc, v_hat, f_hat), by its role
    ("multilateral", "master"): ("position", "velocity", "force"),
    ("multilateral", "slave"): ("position", "velocity", "force"),
}


def payload_bounds(scenario, sender: str, per_axis: int) -> np.ndarray:
    """The largest magnitude each value of ``sender``'s DATA payload can physically have.

    Shape ``(per_axis * axes,)``, axis ``a`` at ``a per_axis ..``; slots a world does not use
    are 0 (the sender leaves them 0). Derived from the scenario's devices, per axis:

    * a position is within the simulator's runaway limit ``sim.runaway_position_m`` (a run
      beyond it is a runaway, not a motion), a velocity within ``sim.runaway_velocity_m_s``;
    * a DOB force estimate is the drive's force ``K_n i`` less the nominal inertia times the
      pseudo-derivative's acceleration, which for a velocity within the runaway limit is at
      most ``2 g v_run`` (``g`` its cut-off): ``max_force_n + m_n 2 g v_run``;
    * a current command of the network world's position loop is
      ``K_Pc dx + K_Dc dv`` with both errors within twice the runaway limits.

    Values beyond these come from a broken or hostile peer (1e30 with a valid MAC), never
    from a device: the receiver drops them (``rx_bad_value``) and names ``bad_value``.
    """
    own = realtime_form(scenario.world).payload_bounds
    if own is not None:  # the world's own bounds (the arm's task-space state)
        return own(scenario, sender, per_axis)
    # a device of a role with several (``master.2``) sends what its role sends, and its own
    # scenario section (``[master.2]``) gives its drive's force
    role = sender.partition(".")[0]
    kinds = PAYLOAD_KINDS.get((scenario.world, sender)) or PAYLOAD_KINDS.get((scenario.world, role))
    out = np.zeros(per_axis * scenario.sim.axes)
    if kinds is None:
        out[:] = np.inf  # a world without a table: the finite check only
        return out
    x_run, v_run = scenario.sim.runaway_position_m, scenario.sim.runaway_velocity_m_s
    for a, sc in enumerate(scenario.axis_scenarios()):
        motor = sc.sections[sender] if sender in sc.sections else (
            sc.master if role == "master" else sc.slave)
        est = sc.estimators
        bound = {"position": x_run, "velocity": v_run,
                 "force": motor.max_force_n + est.nominal_mass_kg * 2.0 * est.velocity_cutoff_rad_s
                 * v_run}
        if "current" in kinds:
            c = sc.controller
            gains = (getattr(c, "position_gain_a_per_m", math.inf),
                     getattr(c, "velocity_gain_a_s_per_m", math.inf))
            bound["current"] = 2.0 * (abs(gains[0]) * x_run + abs(gains[1]) * v_run)
        for j, kind in enumerate(kinds):
            out[a * per_axis + j] = bound[kind]
    return out


# -- the compiled glue of a side's tick: the device kernels on n columns, rows <-> payload --

@njit(cache=True)
def rows_from_values(s, rows, values, per_axis):
    """``s[rows[j], a] = values[a per_axis + j]``: a payload into the world's receive rows."""
    for j in range(rows.shape[0]):
        for a in range(s.shape[1]):
            s[rows[j], a] = values[a * per_axis + j]


@njit(cache=True)
def values_from_rows(values, s, rows, per_axis):
    """``values[a per_axis + j] = s[rows[j], a]``: the world's send rows as a payload."""
    for j in range(rows.shape[0]):
        for a in range(s.shape[1]):
            values[a * per_axis + j] = s[rows[j], a]


# -- a side's device as channels: one per axis column (one device band), or one per joint --
# (channel c is band ch_p0[c] / ch_s0[c] on column ch_col[c]; for the axes of one band these
# are the device kernels column by column, as the per-axis calls they replace were, so the
# numbers are theirs)

@njit(cache=True)
def receive_and_sense_channels(p, ch_p0, s, ch_s0, ch_col, x_enc, v_true, recv_rows, remote,
                               has_remote, fresh_row, fresh, per_axis):
    """The peer's newest payload into the receive rows, then the device's estimators on every
    channel (one call a tick); whether every estimate is finite."""
    if has_remote:
        rows_from_values(s, recv_rows, remote, per_axis)
    if fresh_row >= 0:
        for a in range(s.shape[1]):
            s[fresh_row, a] = 1.0 if fresh else 0.0
    ok = True
    for c in range(x_enc.shape[0]):
        x, v, d_hat, f_hat = dev.device_sense(p, ch_p0[c], s, ch_s0[c], ch_col[c], x_enc[c], v_true[c])
        ok &= math.isfinite(x) & math.isfinite(v) & math.isfinite(d_hat) & math.isfinite(f_hat)
    return ok


@njit(cache=True)
def apply_and_pack_channels(s, i_rows, ch_col, current, values, send_rows, per_axis):
    """Zero non-finite currents, let the DOB see the current applied (channel ``c``'s into
    ``s[i_rows[c], ch_col[c]]``), fill the payload; whether every current was finite."""
    ok = True
    for c in range(current.shape[0]):
        if not math.isfinite(current[c]):
            current[c] = 0.0
            ok = False
        s[i_rows[c], ch_col[c]] = current[c]
    values_from_rows(values, s, send_rows, per_axis)
    return ok


@njit(cache=True)
def actuate_channels(p, ch_p0, s, ch_s0, ch_col, a_ref, gain, out):
    """``out[c]``: channel ``c``'s DOB-compensated, saturated current for ``a_ref[c]``, times ``gain``."""
    for c in range(out.shape[0]):
        out[c] = dev.device_actuate(p, ch_p0[c], s, ch_s0[c], ch_col[c], a_ref[c]) * gain


@njit(cache=True)
def gather(out, s, rows, cols):
    """``out[c] = s[rows[c], cols[c]]``."""
    for c in range(out.shape[0]):
        out[c] = s[rows[c], cols[c]]


@njit(cache=True)
def scatter(s, rows, cols, values):
    """``s[rows[c], cols[c]] = values[c]``."""
    for c in range(values.shape[0]):
        s[rows[c], cols[c]] = values[c]


@njit(cache=True)
def write_profile(s, rows, profile, k):
    """Sample ``k`` of a world's profiles into its rows, on every column (``k`` past the end: the last)."""
    j = min(k, profile.shape[1] - 1)
    for r in range(rows.shape[0]):
        for a in range(s.shape[1]):
            s[rows[r], a] = profile[r, j]
