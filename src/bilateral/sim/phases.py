"""The phases every device of a roster goes through, built per world: sensing and physics.

Given the rows :meth:`bilateral.sim.roster.Roster.place` returned:

* :func:`sense_phase` builds the sensing phase of all devices and joints, and
  :func:`uses_functional_observer` whether a chunk needs the functional observer;
* :func:`physics_phase` builds the physics phase from each device's load (the
  operator's hand, :class:`Hand`; a wall, :class:`Wall`; nothing; per joint; or a
  plant block over its joints, :mod:`bilateral.plants.coupled`).

Why the phases are built, not looped: each device's rows must be compile-time
constants in the compiled sample, so that its lane loops vectorise
(``bench/simd_report.py``). The builders unroll the roster in Python: each device
becomes a small inlined function whose rows are constants (a closure's free
variables, which numba reads as constants and inlines as it does globals), and the
phase calls them in roster order. For one master and one slave the built phases are
the two-device phases they replace, operation for operation (the golden test). The
rows are read by attribute (``rows.joints[j].dev_p``, ...), so this module needs
nothing of the roster but its placed rows.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import reduce

from numba import njit

from ..devices import device_functional_observer, device_sense_estimates
from ..devices import uses_functional_observer as _device_uses_fobs
from ..plants.environment import MODEL_LINEAR, contact_force, table_spring, wall_force
from ..plants.operator import hand_force
from ._shared import (
    O_DAMPING,
    O_MASS,
    O_STIFFNESS,
    W_DAMPING,
    W_EXPONENT,
    W_HC_DAMPING,
    W_HC_STIFFNESS,
    W_LAYER,
    W_MODEL,
    W_POSITION,
    W_STIFFNESS,
    W_SUBSTRATE,
    W_TABLE_INTERCEPT,
    W_TABLE_SLOPE,
    W_TABLE_START,
    contact_slave_substep,
    hand_master_substep,
    motor_substep_rows,
    nonlinear_contact,
    table_contact,
    table_slave_substep,
    wall_slave_substep,
)


def _chain_column(first: Callable, second: Callable) -> Callable:
    """``first(p, s, i)`` then ``second(p, s, i)`` (inlined; numba's inliner takes no ``*args``)."""

    @njit(inline="always")
    def both(p, s, i):
        first(p, s, i)
        second(p, s, i)

    return both


def _chain_lanes(first: Callable, second: Callable) -> Callable:
    """``first(p, s, lanes)`` then ``second(p, s, lanes)`` (inlined)."""

    @njit(inline="always")
    def both(p, s, lanes):
        first(p, s, lanes)
        second(p, s, lanes)

    return both


def _chain_substep(first: Callable, second: Callable) -> Callable:
    """``first(p, s, i, j, dt)`` then ``second(p, s, i, j, dt)`` (inlined)."""

    @njit(inline="always")
    def both(p, s, i, j, dt):
        first(p, s, i, j, dt)
        second(p, s, i, j, dt)

    return both


def _either(first: Callable, second: Callable) -> Callable:
    """``first(p, i) | second(p, i)`` (inlined; ``|``, not ``or``: it vectorises)."""

    @njit(inline="always")
    def either(p, i):
        return first(p, i) | second(p, i)

    return either


def _joints(devs: Sequence) -> list:
    return [joint for d in devs for joint in d.joints]


def _fobs_one(rows) -> Callable:
    dev_p0, dev_s0, x, _v = rows.sense_rows

    @njit(inline="always")
    def one(p, s, i):
        device_functional_observer(p, dev_p0, s, dev_s0, i, s[x, i])

    return one


def _estimates_one(rows) -> Callable:
    dev_p0, dev_s0, x, v = rows.sense_rows

    @njit(inline="always")
    def one(p, s, lanes):
        for i in range(lanes):
            device_sense_estimates(p, dev_p0, s, dev_s0, i, s[x, i], s[v, i])

    return one


def evenly_spaced(joints: Sequence) -> tuple[tuple[int, ...], tuple[int, ...]] | None:
    """``(first, step)`` of the joints' ``sense_rows`` if joint ``m``'s are ``first + m step``, else None.

    :meth:`bilateral.sim.roster.Roster.place` adds one band per joint in roster order, so
    the joints of a whole roster are evenly spaced (``dev_p``, ``dev_s`` by their band's
    size, ``x`` and ``v`` by 2); a world that places its bands otherwise gets None.
    """
    rows = [j.sense_rows for j in joints]
    if len(rows) < 2:
        return None
    first = rows[0]
    step = tuple(b - a for a, b in zip(rows[0], rows[1], strict=True))
    for m, r in enumerate(rows):
        if r != tuple(f + m * d for f, d in zip(first, step, strict=True)):
            return None
    return first, step


def _fobs_looped(count: int, first: tuple, step: tuple) -> Callable:
    """The functional observer of ``count`` evenly spaced joints on column ``i``: one body, a loop."""
    dp0, ds0, x0, _v0 = first
    dp_step, ds_step, x_step, _v_step = step

    @njit(inline="always")
    def fobs(p, s, i):
        for m in range(count):
            device_functional_observer(p, dp0 + m * dp_step, s, ds0 + m * ds_step, i,
                                       s[x0 + m * x_step, i])

    return fobs


def _estimates_looped(count: int, first: tuple, step: tuple) -> Callable:
    """Encoder, velocity, DOB and RFOB of ``count`` evenly spaced joints: a run-time loop over the
    joints, one lane loop inside (the rows are loop-invariant in it, so it vectorises)."""
    dp0, ds0, x0, v0 = first
    dp_step, ds_step, x_step, v_step = step

    @njit(inline="always")
    def estimates(p, s, lanes):
        for m in range(count):
            dp, ds, x, v = dp0 + m * dp_step, ds0 + m * ds_step, x0 + m * x_step, v0 + m * v_step
            for i in range(lanes):
                device_sense_estimates(p, dp, s, ds, i, s[x, i], s[v, i])

    return estimates


def sense_phase(devs: Sequence, looped: bool = False, fobs: bool = True) -> Callable:
    """The sensing phase of ``devs``: ``sense(p, s, lanes, with_fobs)``.

    The functional observer first (when ``with_fobs``; every device in one lane loop),
    then one lane loop per device and joint (encoder, velocity, DOB, RFOB): smaller
    loop bodies vectorise better, and each joint reads only its own rows, so their
    order changes no result.

    ``looped``: where the joints' rows are evenly spaced (:func:`evenly_spaced`), the joints
    are a run-time loop around one inlined copy of each device kernel, not one copy per
    joint: the same operations on every element in the same order (so the same bits), and
    numba types and lowers each kernel once (the cold compile of a world with many joints:
    ``bench/compile_times.py``). ``fobs = False``: a world none of whose devices can select
    the functional observer leaves its body out (``with_fobs`` is then ignored).
    """
    joints = _joints(devs)
    spaced = evenly_spaced(joints) if looped else None
    if spaced is not None:
        estimates = _estimates_looped(len(joints), *spaced)
    else:
        estimates = reduce(_chain_lanes, [_estimates_one(j) for j in joints])
    if not fobs:
        @njit(inline="always")
        def sense_only(p, s, lanes, with_fobs):
            estimates(p, s, lanes)

        return sense_only

    if spaced is not None:
        fobs_body = _fobs_looped(len(joints), *spaced)
    else:
        fobs_body = reduce(_chain_column, [_fobs_one(j) for j in joints])

    @njit(inline="always")
    def sense(p, s, lanes, with_fobs):
        if with_fobs:
            for i in range(lanes):
                fobs_body(p, s, i)
        estimates(p, s, lanes)

    return sense


def uses_functional_observer(devs: Sequence) -> Callable:
    """``used(p, lanes)``: whether some lane of a chunk selects the functional observer on a device.

    The observer then runs for the whole chunk; its outputs are unused otherwise, and
    it costs about 7 % of the loop.
    """
    any_device = reduce(_either, [_device_fobs(j.dev_p.start) for j in _joints(devs)])

    @njit(inline="always")
    def used(p, lanes):
        out = False
        for i in range(lanes):
            out |= any_device(p, i)
        return out

    return used


def _device_fobs(dev_p0: int) -> Callable:
    @njit(inline="always")
    def one(p, i):
        return _device_uses_fobs(p, dev_p0, i)

    return one


@dataclass(frozen=True)
class Hand:
    """The operator's hand on a device: its band, the intent rows and the force sum's row.

    ``laws``: plug-in operator models (``plugins/network_building.py``), each
    ``(code_row, code, law, c)``: an element whose row ``code_row`` holds ``code`` feels
    ``law(p, c, i, x_int, v_int, x, v)`` in place of the built-in spring-damper.
    """

    oper_p0: int
    x_int: int
    v_int: int
    f_sum: int
    laws: tuple = ()


@dataclass(frozen=True)
class Wall:
    """A one-sided wall on a device: its band and the force sum's row.

    ``laws``: plug-in environment laws, each ``(code_row, code, law, c)``: an element whose
    ``code_row`` (the wall's model row) holds ``code`` meets ``law(p, c, i, penetration,
    velocity)``, kept push-only as the built-in models, in every body of the physics
    (:func:`physics_phase`).
    """

    wall_p0: int
    f_sum: int
    laws: tuple = ()


def _substep_one(rows, load, name: str, contact: bool | str) -> Callable:
    """One physics sub-step of one joint's actuator under its load, on column ``i`` (inlined).

    ``contact``: a :class:`Wall` runs the environment of each element's model
    (``contact_slave_substep``; ``"table"``: with the measured curves,
    ``table_slave_substep``), else the linear wall (``wall_slave_substep``); a wall with
    plug-in laws selects among them in every body (the linear one: the linear wall's force
    or a law's, :func:`_wall_plugin_substep`).
    """
    motor_p0, x, v, i_row = rows.motor.start, rows.x, rows.v, rows.dev_s.i_prev
    if isinstance(load, Hand) and load.laws:
        return _hand_plugin_substep(motor_p0, x, v, i_row, load)
    if isinstance(load, Wall) and load.laws:
        return _wall_plugin_substep(motor_p0, x, v, i_row, load,
                                    "table" if contact == "table" else bool(contact))
    if isinstance(load, Hand):
        oper_p0, x_int, v_int, f_sum = load.oper_p0, load.x_int, load.v_int, load.f_sum

        @njit(inline="always")
        def sub(p, s, i, j, dt):
            # the intent moves on at its velocity within the sample
            vi = s[v_int, i]
            xn, vn, fo = hand_master_substep(p, motor_p0, oper_p0, i, s[i_row, i],
                                             s[x_int, i] + vi * (j * dt), vi, s[x, i], s[v, i], dt)
            s[f_sum, i] += fo
            s[x, i] = xn
            s[v, i] = vn
    elif isinstance(load, Wall):
        wall_p0, f_sum = load.wall_p0, load.f_sum
        wall_substep = ((table_slave_substep if contact == "table" else contact_slave_substep)
                        if contact else wall_slave_substep)

        @njit(inline="always")
        def sub(p, s, i, j, dt):
            xn, vn, fe = wall_substep(p, motor_p0, wall_p0, i, s[i_row, i], s[x, i], s[v, i], dt)
            s[f_sum, i] += fe
            s[x, i] = xn
            s[v, i] = vn
    elif load is None:
        @njit(inline="always")
        def sub(p, s, i, j, dt):
            xn, vn, _acc = motor_substep_rows(p, motor_p0, i, s[i_row, i], 0.0, s[x, i], s[v, i], dt)
            s[x, i] = xn
            s[v, i] = vn
    else:
        raise ValueError(f"device {name}: load {load!r}; allowed: Hand, Wall, None or a plant block")
    return sub


def _select_hand(chosen: Callable, one: tuple) -> Callable:
    """``chosen``, then the plug-in hand ``one`` for the elements whose code selects it (inlined)."""
    code_row, code, law, c = one

    @njit(inline="always")
    def select(p, i, f, x_int, v_int, x, v):
        g = law(p, c, i, x_int, v_int, x, v)
        f = chosen(p, i, f, x_int, v_int, x, v)
        return g if p[code_row, i] == code else f

    return select


def _select_wall(chosen: Callable, one: tuple) -> Callable:
    """``chosen``, then the plug-in environment ``one`` for the elements whose code selects it,
    push-only as the built-in models (:func:`~bilateral.plants.environment.contact_force`)."""
    code_row, code, law, c = one

    @njit(inline="always")
    def select(p, i, f, depth, rate, x, v):
        g = law(p, c, i, depth, rate)
        g = g if (depth > 0.0) & (g > 0.0) else 0.0
        f = chosen(p, i, f, depth, rate, x, v)
        return g if p[code_row, i] == code else f

    return select


@njit(inline="always")
def _builtin(p, i, f, a, b, x, v):
    return f


def _hand_plugin_substep(motor_p0: int, x: int, v: int, i_row: int, load: Hand) -> Callable:
    """The hand's sub-step with plug-in operator models: ``hand_master_substep`` with the
    spring-damper force selected among the laws' (the same operations for a built-in hand)."""
    oper_p0, x_int, v_int, f_sum = load.oper_p0, load.x_int, load.v_int, load.f_sum
    select = reduce(_select_hand, load.laws, _builtin)

    @njit(inline="always")
    def sub(p, s, i, j, dt):
        vi = s[v_int, i]
        xi = s[x_int, i] + vi * (j * dt)
        x0, v0 = s[x, i], s[v, i]
        f = hand_force(p[oper_p0 + O_STIFFNESS, i], p[oper_p0 + O_DAMPING, i], xi, vi, x0, v0)
        f = select(p, i, f, xi, vi, x0, v0)
        xn, vn, acc = motor_substep_rows(p, motor_p0, i, s[i_row, i], f, x0, v0, dt)
        s[f_sum, i] += f - p[oper_p0 + O_MASS, i] * acc
        s[x, i] = xn
        s[v, i] = vn

    return sub


def _wall_plugin_substep(motor_p0: int, x: int, v: int, i_row: int, load: Wall,
                         models: bool | str = True) -> Callable:
    """The wall's sub-step with plug-in environment laws: the built-in force selected among
    the laws' at the penetration ``x - x_w`` and velocity.

    ``models``: the built-in force of each element's model (``contact_slave_substep``'s
    :func:`~bilateral.plants.environment.contact_force`; ``"table"``:
    ``table_slave_substep``'s, the measured curves' force included), or (``False``) the
    linear wall's (``wall_slave_substep``'s
    :func:`~bilateral.plants.environment.wall_force`, the same bits as ``contact_force`` for a
    linear wall). The linear body serves the chunks whose lanes are all linear walls or
    plug-ins (:func:`physics_phase`): a plug-in law is then evaluated without the
    Hunt-Crossley power function of every lane, and the chunk stays vectorised.
    """
    w0, f_sum = load.wall_p0, load.f_sum
    select = reduce(_select_wall, load.laws, _builtin)
    if models == "table":
        @njit(inline="always")
        def curve_at(p, i, x0):
            return table_spring(p, w0 + W_TABLE_START, w0 + W_TABLE_SLOPE, w0 + W_TABLE_INTERCEPT,
                                i, x0 - p[w0 + W_POSITION, i])
    else:
        @njit(inline="always")
        def curve_at(p, i, x0):
            return 0.0

    if models:
        @njit(inline="always")
        def builtin_force(p, i, x0, v0):
            return contact_force(p[w0 + W_POSITION, i], p[w0 + W_STIFFNESS, i], p[w0 + W_DAMPING, i],
                                 p[w0 + W_MODEL, i], p[w0 + W_EXPONENT, i], p[w0 + W_HC_STIFFNESS, i],
                                 p[w0 + W_HC_DAMPING, i], p[w0 + W_LAYER, i], p[w0 + W_SUBSTRATE, i],
                                 curve_at(p, i, x0), x0, v0)
    else:
        @njit(inline="always")
        def builtin_force(p, i, x0, v0):
            return wall_force(p[w0 + W_POSITION, i], p[w0 + W_STIFFNESS, i], p[w0 + W_DAMPING, i],
                              x0, v0)

    @njit(inline="always")
    def sub(p, s, i, j, dt):
        x0, v0 = s[x, i], s[v, i]
        f = builtin_force(p, i, x0, v0)
        f = select(p, i, f, x0 - p[w0 + W_POSITION, i], v0, x0, v0)
        xn, vn, _acc = motor_substep_rows(p, motor_p0, i, s[i_row, i], -f, x0, v0, dt)
        s[f_sum, i] += f
        s[x, i] = xn
        s[v, i] = vn

    return sub


def _device_substep(rows, load, contact: bool | str) -> Callable:
    """One physics sub-step of a whole device, on column ``i``.

    ``load`` is a plant block over the device's joints (an object with
    ``substep(rows) -> sub(p, s, i, j, dt)``, which may couple them), or what acts on
    each joint's own actuator: one :class:`Hand` / :class:`Wall` / ``None`` for a
    one-joint device, ``None`` (all free) or a tuple of one per joint otherwise
    (independent joints: a constant diagonal inertia).
    """
    name = rows.device.name
    if hasattr(load, "substep"):
        return load.substep(rows)
    per_joint = load if isinstance(load, tuple) else (load,) * len(rows.joints)
    if len(per_joint) != len(rows.joints):
        raise ValueError(f"device {name}: {len(per_joint)} joint loads for {len(rows.joints)} joints")
    return reduce(_chain_substep, [_substep_one(jr, jl, name, contact)
                                   for jr, jl in zip(rows.joints, per_joint, strict=True)])


def _walls(loads: Sequence) -> list:
    """Every :class:`Wall` among the loads (per device, per joint)."""
    flat = [x for load in loads for x in (load if isinstance(load, tuple) else (load,))]
    return [x for x in flat if isinstance(x, Wall)]


def physics_phase(devs: Sequence, loads: Sequence, contact_models: bool = True,
                  curves: bool = True) -> Callable:
    """The physics phase: ``physics(p, s, lanes, n_sub, dt, rows)``, currents held over the sample.

    ``loads[d]`` is what acts on device ``d``: a :class:`Hand`, a :class:`Wall` or
    ``None``, a tuple of those per joint, or a plant block over its joints
    (:func:`_device_substep`). Every device in one lane loop per sub-step (that
    vectorises best); each reads only its own rows and its load's. ``rows`` is unused (the rows are the
    phase's constants); it keeps the signature of :mod:`bilateral.sim.sample`'s physics.

    With a :class:`Wall` among the loads the phase has two bodies: a chunk with a
    non-linear environment (``environment.model``) on some lane runs every element's
    model (:func:`~bilateral.plants.environment.contact_force`), any other the linear
    wall alone, which needs no power function. ``contact_models=False`` builds the
    linear body alone: the phase of a world's loop for batches whose walls are all
    linear (:attr:`bilateral.sim.loop.LoopSpec.variant`), which compiles without the
    models (the same bits: a chunk of linear walls runs that body either way). A chunk
    with a 'table' wall (a measured curve) on some lane runs a third body, the models with
    the curves' segment scan (:func:`~bilateral.sim._shared.table_slave_substep`): that
    scan keeps the lane loop from vectorising, so the other chunks do not run it;
    ``curves=False`` leaves that body out (a world that refuses 'table' walls). A wall's
    plug-in laws (:attr:`Wall.laws`) count as linear here: every body selects them, and a
    lane with one runs the linear body unless a built-in non-linear model shares its chunk.
    """
    if len(loads) != len(devs):
        raise ValueError(f"{len(devs)} devices, {len(loads)} loads")
    pairs = list(zip(devs, loads, strict=True))
    body = reduce(_chain_substep, [_device_substep(d, load, False) for d, load in pairs])
    walls = _walls(loads)
    if not walls or not contact_models:
        @njit(inline="always")
        def physics(p, s, lanes, n_sub, dt, rows):
            for j in range(n_sub):
                for i in range(lanes):
                    body(p, s, i, j, dt)

        return physics

    # a chunk with a non-linear environment on some lane runs the contact models (a power
    # function per sub-step, scalar calls in the vector loop); the others the linear wall alone,
    # whose machine code and bits are those before the models existed
    contact_body = reduce(_chain_substep, [_device_substep(d, load, True) for d, load in pairs])
    nonlinear = reduce(_either_lanes, [_wall_nonlinear(w) for w in walls])
    if not curves:
        @njit(inline="always")
        def physics(p, s, lanes, n_sub, dt, rows):
            if nonlinear(p, lanes):
                for j in range(n_sub):
                    for i in range(lanes):
                        contact_body(p, s, i, j, dt)
            else:
                for j in range(n_sub):
                    for i in range(lanes):
                        body(p, s, i, j, dt)

        return physics

    table_body = reduce(_chain_substep, [_device_substep(d, load, "table") for d, load in pairs])
    tabled = reduce(_either_lanes, [_wall_tabled(w.wall_p0) for w in walls])

    @njit(inline="always")
    def physics(p, s, lanes, n_sub, dt, rows):
        if tabled(p, lanes):
            for j in range(n_sub):
                for i in range(lanes):
                    table_body(p, s, i, j, dt)
        elif nonlinear(p, lanes):
            for j in range(n_sub):
                for i in range(lanes):
                    contact_body(p, s, i, j, dt)
        else:
            for j in range(n_sub):
                for i in range(lanes):
                    body(p, s, i, j, dt)

    return physics


def _wall_nonlinear(wall: Wall) -> Callable:
    """``one(p, lanes)``: whether some lane of a chunk has a built-in non-linear environment.

    A lane whose model row holds a plug-in law's code is not one: the linear body selects
    its law (:func:`_wall_plugin_substep`), so a chunk of linear walls and plug-ins runs
    no power function. Without laws: :func:`~bilateral.sim._shared.nonlinear_contact`.
    """
    wall_p0 = wall.wall_p0
    if not wall.laws:
        @njit(inline="always")
        def one(p, lanes):
            return nonlinear_contact(p, wall_p0, lanes)

        return one

    builtin = reduce(_both, [_law_not_selected(code_row, code) for code_row, code, _law, _c in wall.laws])

    @njit(inline="always")
    def one_with_laws(p, lanes):
        out = False
        for i in range(lanes):
            out |= (p[wall_p0 + W_MODEL, i] != MODEL_LINEAR) & builtin(p, i)
        return out

    return one_with_laws


def _law_not_selected(code_row: int, code: float) -> Callable:
    @njit(inline="always")
    def one(p, i):
        return p[code_row, i] != code

    return one


def _both(first: Callable, second: Callable) -> Callable:
    """``first(p, i) & second(p, i)`` (inlined; ``&``, not ``and``: it vectorises)."""

    @njit(inline="always")
    def both(p, i):
        return first(p, i) & second(p, i)

    return both


def _wall_tabled(wall_p0: int) -> Callable:
    @njit(inline="always")
    def one(p, lanes):
        return table_contact(p, wall_p0, lanes)

    return one


def _either_lanes(first: Callable, second: Callable) -> Callable:
    """``first(p, lanes) | second(p, lanes)`` (inlined)."""

    @njit(inline="always")
    def either(p, lanes):
        return first(p, lanes) | second(p, lanes)

    return either
