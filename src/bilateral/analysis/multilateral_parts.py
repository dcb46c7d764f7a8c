"""The multilateral world's loop as blocks and links, from its own kernels (the builder).

One block per device (the Jacobian of one sample of the world's kernels in the engine's
order) and three links per ordered pair of devices; the rosters with a held object are
:mod:`bilateral.analysis.multilateral_held`'s, whose
:func:`~bilateral.analysis.multilateral_held.roster_parts` takes either and is registered in
:data:`bilateral.analysis.loop_parts.WORLDS` for :mod:`bilateral.analysis.two_port`. Like
the other builders (:mod:`bilateral.analysis.two_port_worlds`) it imports only
:mod:`~bilateral.analysis.loop_parts` of the analysis base, so ``two_port`` can import it;
the margin, the n-port and the reports are in :mod:`bilateral.analysis.multilateral_loop`.
"""

from __future__ import annotations

import math

from ..controllers.multilateral import modal_acceleration
from ..devices import device_actuate
from ..sim._shared import hand_master_substep, wall_slave_substep
from .loop_parts import Link, LoopParts, roster_ports
from .two_port_worlds import _physics, _sense, block_from_step

# where the loaded loop's walls stand: far behind every slave, so that each is in contact
# over every perturbation and its spring-damper is affine (the loaded operating point)
WALL_BEHIND_M = -0.01


def linear_scenario(scenario, loaded: bool = False):
    """The scenario's linear part (module doc): every device, operator and environment section.

    ``loaded``: the hands hold still (intent ``hold`` at 0, their spring, damper and mass on
    the masters) and every enabled wall is in contact (moved behind the slave, at
    :data:`WALL_BEHIND_M`); otherwise the hands' mass is left to the operators (the ports).
    """
    k, p = scenario.devices.masters, scenario.devices.slaves
    changes = {"encoder.resolution_m": 0.0, "estimators.known_coulomb_n": 0.0,
               "estimators.known_gravity_n": 0.0, "sim.runaway_position_m": 1e6,
               "sim.runaway_velocity_m_s": 1e6}
    for name in [f"master.{i}" for i in range(1, k + 1)] + [f"slave.{j}" for j in range(1, p + 1)]:
        # the stick band too: below it a motor with no drive stays put and drops its viscous term
        changes.update({f"{name}.coulomb_n": 0.0, f"{name}.static_n": 0.0, f"{name}.gravity_n": 0.0,
                        f"{name}.max_force_n": 1e9, f"{name}.initial_position_m": 0.0,
                        f"{name}.stick_velocity_m_s": 1e-12})
    for i in range(1, k + 1):
        if loaded:
            changes.update({f"operator.{i}.intent": "hold", f"operator.{i}.offset_m": 0.0})
        else:
            changes[f"operator.{i}.hand_mass_kg"] = 0.0
    if loaded:
        for j in range(1, p + 1):
            changes[f"environment.{j}.position_m"] = WALL_BEHIND_M
    return scenario.with_changes(changes)


def link_samples(channel, period_s: float) -> int:
    """Samples of delay of the links in the linear model: ``ceil(mean delay / T)``."""
    return max(0, math.ceil(channel.mean_delay_s / period_s - 1e-6))


def multilateral_parts(scenario, operating_point: str = "rest",
                       delay_samples: int | None = None) -> LoopParts:
    """One block per device and three links per ordered pair (``delay_samples`` each; default
    the scenario's ``[channel]``, :func:`link_samples`).

    ``operating_point``: ``"rest"``, the devices free, each with its port force as an input
    (the n-port); ``"loaded"``, the hands holding still and the enabled walls in contact
    inside the loop (:func:`linear_scenario`), no inputs: the loop whose margin
    :func:`multilateral_margin` gives (free, the common motion is a neutral double pole
    at z = 1 and no margin exists).
    """
    # the variant for the scenario's plug-in hands and walls (the world's own without)
    from ..plugins.multilateral_world import shape_of

    sh = shape_of(scenario)
    if sh.held:
        from ..errors import ConfigError

        # the held object's loop is analysis/multilateral_held.py's (it imports this module)
        raise ConfigError("devices.held_object", "true in the wall rosters' builder",
                          "false (a held object: bilateral.analysis.multilateral_held.roster_parts)")
    loaded = operating_point == "loaded"
    lin = linear_scenario(scenario, loaded)
    P = sh.param_column(lin)[:, None].copy()
    period, n_sub, n = lin.sim.period_s, lin.sim.substeps, sh.n
    tags = [d.tag for d in sh.roster.devices]
    ports = roster_ports(sh.roster)
    blocks = []
    for d, rows in enumerate(sh.devs):
        others = [j for j in range(n) if j != d]
        inputs = tuple(f"{q}_{tags[j]}@{tags[d]}" for j in others for q in ("x", "v", "f"))
        inputs += () if loaded else (ports[d].force,)
        outputs = (f"x_{tags[d]}_enc", f"v_{tags[d]}_hat", f"f_{tags[d]}_hat", f"x_{tags[d]}", f"v_{tags[d]}")
        physics = _loaded_physics(sh, P, d, period, n_sub) if loaded else _port_physics(
            rows, P, ports[d].sign, period, n_sub)
        blocks.append(block_from_step(tags[d], _device_step(sh, P, d, others, physics),
                                      [rows.x, rows.v, *range(rows.dev_s.start, rows.dev_s.stop)],
                                      sh.n_s, inputs, outputs))
    n_link = link_samples(scenario.channel, period) if delay_samples is None else delay_samples
    links = tuple(Link(f"{q}_{tags[j]}{suffix}", f"{q}_{tags[j]}@{tags[d]}", n_link)
                  for j, d in sh.link_pairs for q, suffix in (("x", "_enc"), ("v", "_hat"), ("f", "_hat")))
    return LoopParts(tuple(blocks), links, period, (f"every link {n_link} samples", operating_point),
                     ports=() if loaded else ports)


def _port_physics(rows, P, sign, period, n_sub):
    def physics(S, i, u):
        _physics(P, S, rows.motor.start, rows.x, rows.v, i, sign * u[-1], period, n_sub)

    return physics


def _loaded_physics(sh, P, d, period, n_sub):
    """The world's own sub-steps of device ``d`` under its hand (held at 0) or its wall."""
    if sh.plugins.plugins:  # the variant's own sub-steps, plug-in laws selected (plugins/)
        from ..plugins.multilateral_world import loaded_physics

        return loaded_physics(sh, P, d, period, n_sub)
    rows, dt = sh.devs[d], period / n_sub
    motor0 = rows.motor.start
    if d < sh.masters:
        oper0 = sh.oper_p[d].start

        def physics(S, i, u):
            x, v = S[rows.x, 0], S[rows.v, 0]
            for _ in range(n_sub):
                x, v, _f = hand_master_substep(P, motor0, oper0, 0, i, 0.0, 0.0, x, v, dt)
            S[rows.x, 0], S[rows.v, 0] = x, v
    else:
        wall0 = sh.wall_p[d - sh.masters].start

        def physics(S, i, u):
            x, v = S[rows.x, 0], S[rows.v, 0]
            for _ in range(n_sub):
                x, v, _f = wall_slave_substep(P, motor0, wall0, 0, i, x, v, dt)
            S[rows.x, 0], S[rows.v, 0] = x, v

    return physics


def _device_step(sh, P, d, others, physics):
    rows, view = sh.devs[d], sh.view[d]
    dev_p0, ds, n = rows.dev_p.start, rows.dev_s, sh.n

    def step(S, u):
        _sense(P, S, dev_p0, ds.start, S[rows.x, 0], S[rows.v, 0])
        y = [S[ds.x_prev, 0], S[ds.v_prev, 0], S[ds.f_hat, 0], S[rows.x, 0], S[rows.v, 0]]
        S[view.x + d, 0], S[view.v + d, 0], S[view.f + d, 0] = y[0], y[1], y[2]
        for m, j in enumerate(others):
            S[view.x + j, 0], S[view.v + j, 0], S[view.f + j, 0] = u[3 * m], u[3 * m + 1], u[3 * m + 2]
        a = modal_acceleration(P, sh.ctrl_p.start, S, view.start, n, d, 0)
        physics(S, device_actuate(P, dev_p0, S, ds.start, 0, a), u)
        return y

    return step
