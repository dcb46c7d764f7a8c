"""Each device's half of a two-device world's physics phase: the plant its real-time side steps.

A real-time run splits the simulator's physics phase in two: the master's simulated device
steps the hand on the master, the slave's the slave against the wall, each on its own copy
of the world's rows (:class:`bilateral.sim._shared.SideSteps` ``plant``,
:class:`bilateral.realtime.devices.SimulatedDevice`). For the built-in hand and wall these
halves are :func:`~bilateral.sim._shared.hand_master_physics` and
:func:`~bilateral.sim._shared.wall_slave_physics` (compiled once, cached). Where the world's
loads carry plug-in laws (:class:`bilateral.sim.phases.Hand` / ``Wall`` ``laws``: a variant of
the world built for an environment law or an operator model, ``plugins/network_building.py``)
the half is the simulator's own sub-step of that one device
(:func:`bilateral.sim.phases.physics_phase`'s, with the same per-element selection of the
law), so the side's plant is the simulation's to the bit: each device of the phase reads only
its own rows and its load's, so stepping one device alone changes no operation of it. A wall's
half has one body, the sub-step of every model with the measured curves' scan (``"table"``),
as the shared ``wall_slave_physics`` has: on one column per axis the chunk bodies the
simulator picks among save nothing, and for a wall that is not a 'table' the scan's force is
0, so every model's bits are those of the body the simulation ran.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from numba import njit

from ._shared import hand_master_physics, wall_slave_physics
from .phases import Hand, Wall, _device_substep


def plant_halves(devs: Sequence, loads: Sequence, curves: bool = True) -> tuple[Callable, ...]:
    """Each device's half of the physics phase ``physics_phase(devs, loads, curves=curves)``, in order.

    Parameters
    ----------
    devs : sequence of placed device rows
        The world's devices (:meth:`bilateral.sim.roster.Roster.place`), master first.
    loads : sequence of Hand, Wall
        Their loads, as given to :func:`~bilateral.sim.phases.physics_phase`.
    curves : bool
        Whether the world's phase has the measured curves' body: a plugged wall's half is then
        the body with their scan, else the contact models' body (a world that refuses 'table'
        walls, ``physics_phase(..., curves=False)``: the multilateral world's).

    Returns
    -------
    tuple of numba functions
        ``plant(p, s, lanes, n_sub, dt, rows)`` per device: the shared half of a load without
        plug-in laws (``rows``: the world's :func:`~bilateral.sim.blocks.physics_rows`), else
        the device's own sub-step over the sample (its rows are constants; ``rows`` unused).
    """
    if len(devs) != len(loads):
        raise ValueError(f"{len(devs)} devices, {len(loads)} loads")
    out = []
    for dev, load in zip(devs, loads, strict=True):
        if isinstance(load, Hand) and not load.laws:
            out.append(hand_master_physics)
        elif isinstance(load, Wall) and not load.laws:
            out.append(wall_slave_physics)
        elif isinstance(load, Hand | Wall):
            body = ("table" if curves else True) if isinstance(load, Wall) else False
            out.append(_half(_device_substep(dev, load, body)))
        else:
            raise ValueError(f"device {dev.device.name}: load {load!r}; a real-time half needs a "
                             "Hand or a Wall")
    return tuple(out)


def _half(body: Callable) -> Callable:
    """``body(p, s, i, j, dt)`` over the sample's sub-steps and the columns, currents held."""

    @njit(inline="always")
    def plant(p, s, lanes, n_sub, dt, rows):
        for j in range(n_sub):
            for i in range(lanes):
                body(p, s, i, j, dt)

    return plant


# -- the ticks of a simulated device: one compiled call steps its half over k0 .. k1 - 1 --

@njit(inline="always", cache=True)
def tick_inputs(master, s, rows, intent_x, intent_v, k, current):
    """Tick ``k``'s inputs of a plant half, as the simulator's sample sets them before its
    physics: the intent at the tick's start, the force sum zeroed, the currents held."""
    _, _, _, _, _x_m, _v_m, _x_s, _v_s, i_m, i_s, x_int, v_int, f_op, f_env = rows
    j = min(k, intent_x.shape[1] - 1)
    f_row = f_op if master else f_env
    i_row = i_m if master else i_s
    for a in range(s.shape[1]):
        s[x_int, a] = intent_x[a, j]
        s[v_int, a] = intent_v[a, j]
        s[f_row, a] = 0.0
        s[i_row, a] = current[a]


@njit(inline="always", cache=True)
def tick_force(master, s, rows, n_sub, f_ext):
    """The external force's sample mean over the tick just stepped (the hand's on the master,
    the wall's on the slave), N, into ``f_ext``."""
    f_row = rows[12] if master else rows[13]
    for a in range(s.shape[1]):
        f_ext[a] = s[f_row, a] / n_sub


@njit(inline="always", cache=True)
def advance_half(plant, master, p, s, rows, n_sub, dt, intent_x, intent_v, k0, k1, current, f_ext):
    """Ticks ``k0 .. k1 - 1`` of the half ``plant`` (the master's: ``master``), currents held.

    A world calls it from its own ``@njit(cache=True)`` entry per side with that side's half
    (:func:`plant_halves`) as the first argument: numba compiles it in as a constant, and the
    entry is cached with the world's file (a variant's with its own copy,
    ``plugins/teleop_world.py``), which a function built at run time could not be; one entry
    per side, so that each side's process compiles its own half only.
    """
    lanes = s.shape[1]
    for k in range(k0, k1):
        tick_inputs(master, s, rows, intent_x, intent_v, k, current)
        plant(p, s, lanes, n_sub, dt, rows)
        tick_force(master, s, rows, n_sub, f_ext)
