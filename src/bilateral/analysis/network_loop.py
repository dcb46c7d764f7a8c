"""Exact discrete-time stability of the network world's loop from its compiled sample.

:mod:`bilateral.analysis.discrete_loop` linearises the built-in kernels of the network world
by name (``network_master_step``, ``slave_acceleration``, ...). A plug-in controller, wall or
hand (``controller.law``, ``environment.model``, ``operator.model``; :mod:`bilateral.plugins`)
is inlined into a *variant* of the world's module (:mod:`bilateral.plugins.network_world`), so
its loop is linearised here as :mod:`bilateral.analysis.teleop_loop` does the teleop world's:
the compiled sample (``_one_lane``, or ``_one_lane_linear`` for linear walls: the entry the
simulator runs the scenario with) of the module that runs it (sensing, the master's step, the
slave's step, the physics with the hand and the wall, in the engine's order) is run
for one sample on the linear part of the plants (no Coulomb friction or stiction, no
quantisation, no drive limit, the stick band gone; the hand's intent at rest; the SMC's relay
``μ sgn σ`` and the stiffness adaptation held, as in the two-port) with the received payloads
as inputs, and its Jacobians give (central differences; exact for an affine map)

    S[k+1] = A S[k] + B rx[k],   tx[k] = C S[k] + D rx[k]

with ``rx = (x_d, v_d, f_d; i_rx)``: the measurement the master receives and the current the
slave receives, ``tx`` the same payloads sent. The slave's measurement is sent after sensing,
before anything is received (no direct term), so with ``N = N_c + N_m`` samples of round trip
the loop closes as ``1 - z^-N L(z) = 0``, ``L = G_cm G_mc`` (master: received measurement ->
sent current; slave: received current -> sent measurement), the scalar loop gain of
``discrete_loop`` (its ``L0``). The exact tests are the same:

* every ``N`` (delay-independent): ``A`` Schur (neutral modes at ``z = 1`` aside) and
  ``|L(e^jθ)| < 1`` for all θ;
* otherwise the smallest destabilising ``N* = (arg L mod 2π) / θ`` over the frequencies where
  ``|L| = 1`` (0 if the loop is unstable without delay); ``N* T`` is the delay margin.

The operating points: **free motion** (the wall off, and the master's wall of eq 79 out of
reach, 1 m ahead) and **in contact** (the wall 1 cm behind the rest point, so the slave is
1 cm deep throughout: its force law, built-in, measured table or plug-in, is linearised at that
penetration). Unlike ``discrete_loop`` the master is in the loop with its own dynamics (the
hand or the reference drive, the force loop of §3.2 when ``force.feedback`` is on): where it
does not depend on the slave (an unpowered handle, a reference) it is a cascade and changes no
margin, only the open-loop radius.
"""

from __future__ import annotations

import math

import numpy as np

from ..network.channel import PLAN_DTYPE
from ..worlds import network as eng
from .local_wall import CONTACT_DEPTH_M
from .teleop_loop import _radius
from .teleop_loop import closed_loop_matrix as _closed_loop_matrix

# the payloads: measurement (slave -> master: x, v, F̂), control (master -> slave: i_c)
MEAS_RING = (eng.RING_X_S, eng.RING_V_S, eng.RING_F_S)
CTRL_RING = (eng.RING_I_C,)
N_MEAS, N_CTRL = len(MEAS_RING), len(CTRL_RING)
# state rows that are not state of the linear loop: receivers' bookkeeping (reset each
# sample), the intent (at rest) and the sub-step sums (cleared before the physics)
_NOT_STATE = {eng.MEAS_SEQ, eng.CTRL_SEQ, eng.AGE_MEAS, eng.AGE_CTRL, eng.X_INT, eng.V_INT,
              eng.F_OP_SUM, eng.F_ENV_SUM}


def state_rows(world) -> np.ndarray:
    """The rows of ``world``'s state that are state of the loop (a variant appends bands)."""
    return np.array([r for r in range(world.N_S) if r not in _NOT_STATE])


def linear_scenario(scenario, contact: bool):
    """The scenario's linear part at the operating point (module docstring)."""
    changes = {f"{dev}.{k}": v for dev in ("master", "slave") for k, v in (
        ("coulomb_n", 0.0), ("static_n", 0.0), ("gravity_n", 0.0), ("max_force_n", 1e9),
        ("initial_position_m", 0.0), ("stick_velocity_m_s", 1e-12))}
    changes.update({"encoder.resolution_m": 0.0, "estimators.known_coulomb_n": 0.0,
                    "estimators.known_gravity_n": 0.0, "operator.intent": "hold",
                    "operator.offset_m": 0.0, "environment.enabled": contact,
                    "controller.assumed_slave_initial_position_m": 0.0,
                    "compensation.switching_gain_m_s2": 0.0, "adaptation.gain_1_per_m2_s": 0.0,
                    "sim.runaway_position_m": 1e6, "sim.runaway_velocity_m_s": 1e6,
                    # in contact 1 cm deep (affine there for a linear wall); free: out of reach
                    "environment.position_m": -CONTACT_DEPTH_M if contact else 1.0})
    return scenario.with_changes(changes)


def _one_sample(scenario):
    """``step(state, rx) -> (state', tx)``: one sample of the compiled loop, one element."""
    from ..plugins.network_world import world_for

    world = world_for([scenario])
    # the single-run entry the simulator runs this scenario with (the loop of linear walls, or
    # the one with the contact models: a table or a plug-in wall), so its compile is shared
    one_lane = world.loop_for([scenario]).one_lane_tasks
    rows = state_rows(world)
    P = world._param_column(scenario)[:, None].copy()
    S0 = world.assemble_network([scenario])["S"]
    S0[[eng.AGE_MEAS, eng.AGE_CTRL]] = 0.0
    sim = scenario.sim
    # sample k = 1 receives packet 0 (the inputs, ring slot 0) and sends packet 1 (slot 1)
    plan = np.array([[-1, 0]], dtype=PLAN_DTYPE)
    intent = np.zeros((1, 2))
    rec = world.RECORD_ROWS
    cfg = (sim.period_s, sim.substeps, 1, 1e12, 1e12, 1, 2)

    def step(state, rx):
        S = S0.copy()
        S[rows, 0] = state
        ring = np.zeros((eng.N_RING, 2, 1))
        ring[list(MEAS_RING), 0, 0] = rx[:N_MEAS]
        ring[list(CTRL_RING), 0, 0] = rx[N_MEAS:]
        status = (np.empty((rec.size, 2, 1)), rec, np.zeros(1, dtype=np.int64),
                  np.full(1, -1, dtype=np.int64), np.zeros(1), np.full(1, -1, dtype=np.int64))
        one_lane(P, S, (ring, plan, plan.copy(), intent, intent.copy(),
                        np.zeros(1, dtype=np.int64)), cfg, status, 0, 1)
        tx = np.concatenate([ring[list(MEAS_RING), 1, 0], ring[list(CTRL_RING), 1, 0]])
        return S[rows, 0].copy(), tx

    return step, rows.size


def loop_model(scenario, contact: bool, h: float = 1e-4):
    """``A, B, C, D`` of one sample (central differences of the compiled map; affine: exact)."""
    from .teleop_loop import _drop_untouched

    step, n = _one_sample(linear_scenario(scenario, contact))
    m = N_MEAS + N_CTRL
    x0, u0 = np.zeros(n), np.zeros(m)
    A, C = np.zeros((n, n)), np.zeros((m, n))
    B, D = np.zeros((n, m)), np.zeros((m, m))
    for j in range(n + m):
        e = np.zeros(n + m)
        e[j] = h
        fp, yp = step(x0 + e[:n], u0 + e[n:])
        fm, ym = step(x0 - e[:n], u0 - e[n:])
        col_f, col_y = (fp - fm) / (2 * h), (yp - ym) / (2 * h)
        if j < n:
            A[:, j], C[:, j] = col_f, col_y
        else:
            B[:, j - n], D[:, j - n] = col_f, col_y
    return _drop_untouched(A, B, C, D)


def loop_gain(model, theta) -> np.ndarray:
    """``L(e^jθ) = G_cm G_mc``, the scalar loop gain on the unit circle, shape like ``theta``."""
    from .discrete_loop import _frequency_response

    theta = np.atleast_1d(np.asarray(theta, dtype=float))
    G = _frequency_response(*model, np.exp(1j * theta))
    g_cm = G[:, N_MEAS:, :N_MEAS]      # received measurement -> sent current (the master)
    g_mc = G[:, :N_MEAS, N_MEAS:]      # received current -> sent measurement (the slave)
    return (g_cm @ g_mc)[:, 0, 0]


def closed_loop_matrix(model, n_c: int, n_m: int) -> np.ndarray:
    """The whole loop for fixed delays (samples >= 0): the teleop world's construction
    (:func:`.teleop_loop.closed_loop_matrix`) with the measurement and control widths."""
    return _closed_loop_matrix(model, n_c, n_m, (N_MEAS, N_CTRL))


def network_margin(scenario, contact: bool, n_grid: int = 4001) -> dict:
    """Delay-independence, the exact margin and the check at the scenario's worst-case delays.

    Returns
    -------
    dict
        ``contact``, ``open_loop_spectral_radius``, ``neutral_modes``, ``sup_loop_gain``,
        ``stable_without_delay``, ``delay_independent``, ``margin_samples`` (``inf`` if
        delay-independent, 0 if unstable without delay), ``margin_s``, ``crossing_rad_s``
        (the frequencies where ``|L| = 1``).
    """
    # (the grid finds the crossings, each then refined by bisection to 2^-40 of a step: the
    # margin does not depend on it, sup |L| is the grid's largest value; teleop_loop's 4001)
    model = loop_model(scenario, contact)
    period = scenario.sim.period_s
    rho_open, neutral = _radius(np.linalg.eigvals(model[0]))
    rho_0, _ = _radius(np.linalg.eigvals(closed_loop_matrix(model, 0, 0)))
    theta = np.linspace(1e-6, np.pi, n_grid)
    mag = np.abs(loop_gain(model, theta))
    sup = float(mag.max())
    stable0 = rho_0 < 1.0
    independent = bool(rho_open < 1 and sup < 1 and stable0)
    margin, crossings = math.inf, []
    if not stable0:
        margin = 0.0
    elif not independent:
        for j in np.flatnonzero(np.diff(np.sign(mag - 1.0)) != 0):
            # the crossing |L| = 1, refined by bisection between neighbouring grid points
            lo, hi = theta[j], theta[j + 1]
            f_lo = abs(loop_gain(model, lo)[0]) - 1.0
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                f_mid = abs(loop_gain(model, mid)[0]) - 1.0
                lo, f_lo, hi = (mid, f_mid, hi) if (f_mid > 0) == (f_lo > 0) else (lo, f_lo, mid)
            th = 0.5 * (lo + hi)
            crossings.append(th / period)
            margin = min(margin, float((np.angle(loop_gain(model, th)[0]) % (2 * np.pi)) / th))
    # (the closed loop at the worst-case delays is not formed: at 520 ms it is a matrix of
    # some 2000 rows, and the margin against the round trip is the same verdict, exactly)
    return {"contact": contact, "open_loop_spectral_radius": rho_open, "neutral_modes": neutral,
            "sup_loop_gain": sup, "stable_without_delay": stable0,
            "delay_independent": independent, "margin_samples": margin,
            "margin_s": margin * period, "crossing_rad_s": crossings}


def compiled_verdict(scenario, contact: bool):
    """The :class:`~bilateral.analysis.stability.Verdict` of :func:`network_margin`."""
    from .delay_verdict import Verdict

    r = network_margin(scenario, contact)
    where = "in contact with the wall, 1 cm deep" if contact else "in free motion"
    neutral = f", {r['neutral_modes']} neutral mode(s) at z = 1" if r["neutral_modes"] else ""
    delay = scenario.control_channel.max_delay_s + scenario.measurement_channel.max_delay_s
    margin = math.inf if r["delay_independent"] else r["margin_s"]
    return Verdict(
        f"compiled_loop_{'contact' if contact else 'free'}",
        f"the loop as compiled (the scenario's own controller, hand and wall, plug-ins included), "
        f"linearised {where} (exact discrete)", delay, bool(margin > delay),
        r["delay_independent"], margin, {k: v for k, v in r.items() if k != "margin_s"},
        head=f"stable without delay {r['stable_without_delay']}, sup|L| = {r['sup_loop_gain']:.3g}, "
             f"open-loop radius {r['open_loop_spectral_radius']:.4g}{neutral}")
