"""The multilateral world in real time: one process per device of the scenario's roster.

The roster is the scenario's shape (``devices.masters = k``, ``devices.slaves = p``:
``master.1 .. master.k``, ``slave.1 .. slave.p``), so the sides are a function of the
scenario (:func:`rt_sides`, read by the registry's
:class:`~bilateral.scenarios.worlds.RealtimeForm`), built once per shape from the
simulator's own rows and kernels (:class:`~bilateral.worlds.multilateral.Shape`):

* device ``d`` sends its ``(x_enc, v_hat, f_hat)`` (the rows the simulator's
  ``channel_send`` reads) to every other peer;
* it receives every other device ``j``'s payload into its view of ``j`` (the rows the
  simulator's ``channel_receive`` writes): its primary peer is ``slave.1`` for a master
  and ``master.1`` for a slave, every other link is used as well (``recv_from``), and
  every link is watched (watchdog, stale data, flags) by :class:`~bilateral.realtime.side.Side`;
* its step is the simulator's phases 2-5 for that device: its own estimates into its own
  view, ``a_d = (Q^-1 a_mode)_d`` on the view (``modal_acceleration``, thesis eq 9 by
  modes), the DOB compensation and saturation (``device_actuate``), the current scaled
  by the real-time ramp;
* its plant is its half of the physics phase: a master's hand
  (``_shared.hand_master_physics``, the hand's mass in the master's inverse mass as the
  simulator packs it) or a slave's environment (``wall_slave_physics``), on rows laid
  out in the two-device order of :func:`bilateral.sim.blocks.physics_rows`; a device whose
  hand or wall has plug-in laws (``operator.i.model``, ``environment.j.model``) steps the
  simulator's own sub-step of that device in the variant of the world built for the
  scenario's plug-ins (:mod:`bilateral.sim.plant_halves`,
  :mod:`bilateral.plugins.multilateral_world`), through an entry compiled per process
  (the shape's rows are built at run time, so it cannot be cached with a file).

With every link delivering each packet in the tick it was sent, each view is the
simulator's and a run is its simulation; a packet used a tick late shifts a device's
motion by at most ``v_max T`` (``tests/test_rt_multilateral.py`` derives its bounds so).

The scenario's ``[channel]`` is every link's emulated channel in real time
(:class:`~bilateral.realtime.config.RealtimeConfig` takes it for both directions), each
link drawing its delays from its own stream of the simulator's seed (:func:`link_stream`),
so each link delivers as the simulator's plan for it does. A link given its own delay
model (``[link.g]``, :func:`~bilateral.worlds.multilateral.link_channel`) is emulated with
that model instead (``run.incoming_schedule``).
"""

from __future__ import annotations

from functools import cache

from numba import njit

from ..controllers.multilateral import modal_acceleration
from ..devices import device_actuate
from ..errors import ConfigError
from ..sim._shared import SideSteps
from ..sim.plant_halves import advance_half, plant_halves
from . import multilateral
from .multilateral import LINK_STREAM, shape_of


def _variant(sc):
    """The world's module for the scenario's plug-in hands and walls (its own without), each
    named plug-in loaded and checked (a broken one refused in one line, before any socket)."""
    from ..plugins.multilateral_world import world_for

    return world_for([sc])


def assemble(scenarios: list) -> dict:
    """The simulator's packing of a batch (``P``, ``S``, ...) for the scenarios' shape, in the
    variant for their plug-ins."""
    return _variant(scenarios[0]).shape_of(scenarios[0]).assemble(scenarios)


def link_stream(sc, sender: str, receiver: str) -> int:
    """The seed stream of link ``sender -> receiver``'s delay draws: the simulator's
    ``(sim.seed, LINK_STREAM + l)`` for the link's place ``l`` in the shape's links."""
    sh = shape_of(sc)
    names = sh.roster.names
    return LINK_STREAM + sh.link_pairs.index((names.index(sender), names.index(receiver)))


def link_channel(sc, sender: str, receiver: str):
    """The delay model emulated on link ``sender -> receiver``: the simulator's
    (:func:`bilateral.worlds.multilateral.link_channel`: its ``[link.g]``, else ``[channel]``)."""
    return multilateral.link_channel(sc, sender, receiver)


def rt_sides(sc) -> dict[str, SideSteps]:
    """``{device name: SideSteps}`` of the scenario's roster (``master.1 .. slave.p``)."""
    if sc.devices.held_object:
        # one object between two slave processes would need a shared plant: not a side's
        raise ConfigError("devices.held_object", "true in real time",
                          "false (the held object couples two slaves; simulation only)")
    return sides_of_shape(sc.devices.masters, sc.devices.slaves, _variant(sc))


def _step(sh, d: int):
    """Device ``d``'s sample after sensing and receiving: the simulator's phases 2-5 for it.

    ``step(p, s, lanes, gain)``: its estimates into its own view (as the simulator's send
    phase does), ``a_d = sum_r Q^-1[d, r] a_mode_r`` on its view, then
    ``i_d = gain * device_actuate(a_d)`` (the DOB sees the current applied).
    """
    n, ctrl0, view0, a_row = sh.n, sh.ctrl_p.start, sh.view[d].start, sh.a_ref[d]
    dev_p0, ds = sh.devs[d].dev_p.start, sh.devs[d].dev_s
    x_own, v_own, f_own = view0 + d, view0 + n + d, view0 + 2 * n + d
    x_enc, v_hat, f_hat, i_row, dev_s0 = ds.x_prev, ds.v_prev, ds.f_hat, ds.i_prev, ds.start

    @njit(inline="always")
    def step(p, s, lanes, gain):
        for i in range(lanes):
            s[x_own, i] = s[x_enc, i]
            s[v_own, i] = s[v_hat, i]
            s[f_own, i] = s[f_hat, i]
        for i in range(lanes):
            s[a_row, i] = modal_acceleration(p, ctrl0, s, view0, n, d, i)
        for i in range(lanes):
            s[i_row, i] = device_actuate(p, dev_p0, s, dev_s0, i, s[a_row, i]) * gain

    return step


def _view_rows(sh, d: int, j: int) -> tuple[int, int, int]:
    """The rows of device ``d``'s view of device ``j``: position, velocity, reaction force."""
    x0, n = sh.view[d].x, sh.n
    return (x0 + j, x0 + n + j, x0 + 2 * n + j)


def _physics_rows(sh, d: int) -> tuple[int, ...]:
    """Device ``d``'s plant rows in the order of :func:`bilateral.sim.blocks.physics_rows`.

    Both halves of the tuple name this device (a master reads the master's half, a slave
    the slave's); a slave's intent rows are master 1's, which only its own copy of the
    layout holds (the simulated device writes zeros there: nothing reads them).
    """
    rows = sh.devs[d]
    x, v, i_row, motor = rows.x, rows.v, rows.dev_s.i_prev, rows.motor.start
    if d < sh.masters:
        it, f_sum = sh.intent[d], sh.sums[d]
        return (motor, sh.oper_p[d].start, motor, sh.oper_p[d].start, x, v, x, v, i_row, i_row,
                it.x_int, it.v_int, f_sum, f_sum)
    j = d - sh.masters
    it, f_sum, wall = sh.intent[0], sh.sums[d], sh.wall_p[j].start
    return (motor, wall, motor, wall, x, v, x, v, i_row, i_row, it.x_int, it.v_int, f_sum, f_sum)


def _advance(plant):
    """A plugged half's ticks (``SideSteps.advance``), compiled on the first tick."""

    @njit
    def advance(master, p, s, rows, n_sub, dt, intent_x, intent_v, k0, k1, current, f_ext):
        advance_half(plant, master, p, s, rows, n_sub, dt, intent_x, intent_v, k0, k1, current, f_ext)

    return advance


@cache
def sides_of_shape(masters: int, slaves: int, module=multilateral) -> dict[str, SideSteps]:
    """The real-time sides of the shape ``(masters, slaves)`` of ``module`` (the world's, or a
    variant with plug-in hands and walls), built once per process."""
    sh = module.shape(masters, slaves)
    names = sh.roster.names
    # each device's half: the shared one, or with a plug-in's law its own sub-step (no curves:
    # this world's phase has none)
    plants = plant_halves(sh.devs, sh.loads, curves=False)
    out = {}
    for d, name in enumerate(names):
        rows = sh.devs[d]
        is_master = d < masters
        primary = masters if is_master else 0  # slave.1 for a master, master.1 for a slave
        order = [primary] + [j for j in range(sh.n) if j not in (d, primary)]
        recv_from = tuple((names[j], _view_rows(sh, d, j)) for j in order)
        ds = rows.dev_s
        physics = _physics_rows(sh, d)
        out[name] = SideSteps(
            name, rows.dev_p, ds, _step(sh, d), (ds.x_prev, ds.v_prev, ds.f_hat),
            recv_from[0][1], -1, sh.a_ref[d],
            (sh.intent[d].x_int, sh.intent[d].v_int) if is_master else (), plants[d], physics,
            (rows.x, rows.v, ds.i_prev, physics[12]), recv_from=recv_from, operator=is_master,
            advance=_advance(plants[d]) if sh.loads[d].laws else None)
    return out
