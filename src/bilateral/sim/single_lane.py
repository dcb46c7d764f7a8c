"""The physics phase of a single run, with each device's state carried in registers.

:func:`bilateral.sim.phases.physics_phase` reads and writes every device's position,
velocity and force sum in the chunk's state array at every sub-step: in a batched
chunk that is one vector load and store per row, and the lane loop vectorises. In a
single run (one lane) the same stores and loads put a store-to-load forwarding delay
(about 5 cycles) on the sub-step's serial chain, because LLVM does not keep the rows
in registers across the sub-step loop (it cannot prove that the rows of ``s`` differ:
their stride is a run-time value). Here the rows are read once before the sub-steps and
written once after them, with the same operations in the same order in between, so a
single run gives the same bits as the lane loop (the golden test), only sooner.

Only devices of one joint whose load is a built-in :class:`~bilateral.sim.phases.Hand`, a
built-in :class:`~bilateral.sim.phases.Wall` (no plug-in laws) or ``None`` take this form
(the bilateral, network and teleop worlds); :func:`single_lane_physics` returns None for any
other roster, and the world keeps its lane-loop phase.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import reduce

from numba import njit

from ._shared import hand_master_substep, motor_substep_rows, wall_slave_substep
from .phases import Hand, Wall


def _carried(rows, load) -> tuple | None:
    """``(x_row, v_row, f_sum_row, sub)`` of a one-joint device, ``sub(p, s, i, j, dt, x, v, f)
    -> (x, v, f)`` its sub-step on carried values (``f``: the load's force sum, ``f_sum_row``
    -1 if none), or None where this form does not apply (a plug-in law, several joints, a
    plant block)."""
    if hasattr(load, "substep") or isinstance(load, tuple) or len(rows.joints) != 1:
        return None
    joint = rows.joints[0]
    motor_p0, x, v, i_row = joint.motor.start, joint.x, joint.v, joint.dev_s.i_prev
    if isinstance(load, Hand):
        if load.laws:
            return None
        oper_p0, x_int, v_int, f_sum = load.oper_p0, load.x_int, load.v_int, load.f_sum

        @njit(inline="always")
        def step(p, s, i, j, dt, xs, vs, fs):
            vi = s[v_int, i]
            xn, vn, fo = hand_master_substep(p, motor_p0, oper_p0, i, s[i_row, i],
                                             s[x_int, i] + vi * (j * dt), vi, xs, vs, dt)
            return xn, vn, fs + fo
    elif isinstance(load, Wall):
        if load.laws:  # its laws are selected in every body (phases._wall_plugin_substep)
            return None
        wall_p0, f_sum = load.wall_p0, load.f_sum

        @njit(inline="always")
        def step(p, s, i, j, dt, xs, vs, fs):
            xn, vn, fe = wall_slave_substep(p, motor_p0, wall_p0, i, s[i_row, i], xs, vs, dt)
            return xn, vn, fs + fe
    elif load is None:
        f_sum = -1

        @njit(inline="always")
        def step(p, s, i, j, dt, xs, vs, fs):
            xn, vn, _acc = motor_substep_rows(p, motor_p0, i, s[i_row, i], 0.0, xs, vs, dt)
            return xn, vn, fs
    else:
        return None
    return x, v, f_sum, step


def _pair(first: tuple, second: tuple) -> tuple:
    """``(load, step, store)`` of two devices' carried states, as one (a nested pair)."""
    load_a, step_a, store_a = first
    load_b, step_b, store_b = second

    @njit(inline="always")
    def load(s, i):
        return load_a(s, i), load_b(s, i)

    @njit(inline="always")
    def step(p, s, i, j, dt, st):
        return step_a(p, s, i, j, dt, st[0]), step_b(p, s, i, j, dt, st[1])

    @njit(inline="always")
    def store(s, i, st):
        store_a(s, i, st[0])
        store_b(s, i, st[1])

    return load, step, store


def _device(x: int, v: int, f_sum: int, sub: Callable) -> tuple:
    """``(load, step, store)`` of one device: its position, velocity and force sum."""
    if f_sum < 0:  # no force sum (a free actuator): carry a zero, store nothing
        @njit(inline="always")
        def load(s, i):
            return s[x, i], s[v, i], 0.0

        @njit(inline="always")
        def store(s, i, st):
            s[x, i] = st[0]
            s[v, i] = st[1]
    else:
        @njit(inline="always")
        def load(s, i):
            return s[x, i], s[v, i], s[f_sum, i]

        @njit(inline="always")
        def store(s, i, st):
            s[x, i] = st[0]
            s[v, i] = st[1]
            s[f_sum, i] = st[2]

    @njit(inline="always")
    def step(p, s, i, j, dt, st):
        return sub(p, s, i, j, dt, st[0], st[1], st[2])

    return load, step, store


def single_lane_physics(devs: Sequence, loads: Sequence) -> Callable | None:
    """``physics(p, s, lanes, n_sub, dt, rows)`` of a single run (``lanes == 1``), or None.

    The linear body of :func:`~bilateral.sim.phases.physics_phase` (``contact_models=False``)
    with every device's rows read before the sub-steps and written after them; the same
    operations in the same order per device, so the same bits. None where some device is
    not of this form (:func:`_carried`): the world then runs its lane-loop phase.
    """
    if len(loads) != len(devs) or not devs:
        return None
    parts = [_carried(d, load) for d, load in zip(devs, loads, strict=True)]
    if any(part is None for part in parts):
        return None
    load, step, store = reduce(_pair, [_device(*part) for part in parts])

    @njit(inline="always")
    def physics(p, s, lanes, n_sub, dt, rows):
        st = load(s, 0)
        for j in range(n_sub):
            st = step(p, s, 0, j, dt, st)
        store(s, 0, st)

    return physics
