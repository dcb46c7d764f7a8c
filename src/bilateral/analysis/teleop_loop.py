"""Exact discrete-time stability of the teleop world's loop as built, for each linear scheme.

As :mod:`bilateral.analysis.discrete_loop` does for the network world, the loop is not
modelled a second time: the compiled sample of :mod:`bilateral.worlds.teleop` itself
(``_one_lane``: sensing, laws, actuation, physics) is run for one sample on the linear
part of the plants (no Coulomb friction or stiction, no quantisation, no drive limit; the
hand holding still, its intent at rest) with the received packets as inputs, and its
Jacobians give

    S[k+1] = A S[k] + B rx[k],   tx[k] = C S[k] + D rx[k]

with ``rx = (rx_b, rx_f)`` the payloads received by the master (from the slave) and by
the slave, ``tx`` those sent (positions, velocities, accelerations, forces, wave
variables; the energies of the passivity observers are left out: they feed back only
under ``tdpa``, which is nonlinear). The wall is either absent (free motion) or in
contact throughout (its spring-damper, linear while the slave stays in it).

The two sides meet only through the channels, so with ``N = N_f + N_b`` samples of
round trip the loop closes as ``det(I - z^-N L(z)) = 0``, ``L = G_fb G_bf`` (master:
rx_b -> tx_f; slave: rx_f -> tx_b). Exact tests, as in ``discrete_loop`` with the
eigenvalues ``lambda_i`` of ``L`` for the scalar loop gain:

* every ``N`` (delay-independent): ``A`` stable and ``max_i |lambda_i(e^jθ)| < 1`` for all θ
  (a root could cross the unit circle only where ``e^-jNθ lambda_i = 1``);
* otherwise the smallest destabilising round trip ``N* = (arg lambda_i mod 2π) / θ`` over the
  frequencies where ``|lambda_i| = 1``; ``N* T`` is the delay margin.

Modes at exactly ``z = 1`` that no input excites or no output sees (the wave scheme's
position drift in free motion: nothing restores a common offset of ``x_sd`` and ``x_s``)
are reported as neutral and left out of the spectral radii. :func:`closed_loop_matrix`
closes the loop at given delays (delay lines as shift registers) for a direct check.
"""

from __future__ import annotations

import math

import numpy as np

from ..controllers.teleop.params import scheme_record
from ..controllers.teleop.predictors import NAMES as PREDICTOR_NAMES
from ..network.channel import PLAN_DTYPE
from ..worlds import teleop as eng

# the payload rows of each direction that the linear schemes use (x, v, a, f, wave; not E_in)
N_PAY = 5
# state rows that are not state of the linear loop: receivers' bookkeeping (reset each
# sample), per-sample values overwritten before use, the passivity observers' energies
_NOT_STATE = {eng.SEQ_B, eng.SEQ_F, eng.AGE_B, eng.AGE_F, eng.X_INT, eng.V_INT, eng.F_OP_SUM,
              eng.F_ENV_SUM, eng.EI_M, eng.EO_M, eng.W_M, eng.ALPHA_M, eng.EI_S, eng.EO_S, eng.W_S,
              eng.ALPHA_S, eng.EB, eng.EF, *range(eng.PRED_S.start, eng.PRED_S.stop)}
# (the predictors' band: read only by smith, cdob and mmt, whose loop has a third channel,
# the master's delay line: analysis/predictor_loop.py)
STATE_ROWS = np.array([r for r in range(eng.N_S) if r not in _NOT_STATE])
NEUTRAL_TOL = 1e-6


def linear_scenario(scenario, contact: bool):
    """The scenario's linear part: no friction nonlinearity, quantisation or limits, hand at rest.

    The plant's stick band goes too (a motor below its stick velocity with no drive stays put,
    even without stiction, and drops its viscous term): the perturbations are far above 1e-12 m/s.
    """
    changes = {f"{dev}.{k}": v for dev in ("master", "slave") for k, v in (
        ("coulomb_n", 0.0), ("static_n", 0.0), ("gravity_n", 0.0), ("max_force_n", 1e9),
        ("initial_position_m", 0.0), ("stick_velocity_m_s", 1e-12))}
    changes.update({"encoder.resolution_m": 0.0, "estimators.known_coulomb_n": 0.0,
                    "estimators.known_gravity_n": 0.0, "operator.intent": "hold",
                    "operator.offset_m": 0.0, "environment.enabled": contact,
                    "sim.runaway_position_m": 1e6, "sim.runaway_velocity_m_s": 1e6})
    if contact:
        # always in contact near the rest point: the wall's force is affine there
        changes["environment.position_m"] = -0.01
    return scenario.with_changes(changes)


def _one_sample(scenario, port_forces: bool = False):
    """``step(state, rx) -> (state', tx)``: one sample of the compiled loop, one element.

    With ``port_forces`` the step is ``step(state, rx, f_h, f_e)``: the two-port's held
    external forces (:mod:`bilateral.analysis.two_port`), ``+f_h`` on the master and ``-f_e``
    on the slave through the plants' constant-force term (their gravity row, 0 in the
    linear scenario), and the true forces the ideal sensors read next sample set to them.
    """
    from ..plugins.teleop_world import world_for

    # the world's module, or its variant compiled with the scenario's plug-in scheme (the same
    # state layout: a variant only appends parameter bands)
    world = world_for([scenario])
    P = world._param_column(scenario)[:, None].copy()
    S0 = world.initial_state(P, [scenario])
    S0[eng.AGE_B] = S0[eng.AGE_F] = 0.0
    sim = scenario.sim
    plan = np.array([[-1, 0]], dtype=PLAN_DTYPE)  # the type of the simulator's plans: the same compiled loop
    intent = np.zeros((1, 2))
    rows = eng.RECORD_ROWS
    cfg = (sim.period_s, sim.substeps, 1, 1e12, 1e12, 1, 2)

    def step(state, rx, f_h=0.0, f_e=0.0):
        if port_forces:
            # the motor's drive is K i + f_ext - gravity: gravity -f_h pushes the master with f_h
            P[eng.MOTOR_M_P.gravity, 0] = -f_h
            P[eng.MOTOR_S_P.gravity, 0] = f_e
        S = S0.copy()
        S[STATE_ROWS, 0] = state
        ring = np.zeros((eng.N_RING, 2, 1))
        ring[eng.RB0:eng.RB0 + N_PAY, 0, 0] = rx[:N_PAY]
        ring[eng.RF0:eng.RF0 + N_PAY, 0, 0] = rx[N_PAY:]
        status = (np.empty((rows.size, 2, 1)), rows, np.zeros(1, dtype=np.int64),
                  np.full(1, -1, dtype=np.int64), np.zeros(1), np.full(1, -1, dtype=np.int64))
        world._one_lane(P, S, (ring, plan, plan.copy(), intent, intent.copy(), np.zeros(1, dtype=np.int64)),
                      cfg, status, 0, 1)
        tx = np.concatenate([ring[eng.RB0:eng.RB0 + N_PAY, 1, 0], ring[eng.RF0:eng.RF0 + N_PAY, 1, 0]])
        if port_forces:
            # the sample means of the true forces (no hand, no wall: only the port forces)
            S[eng.F_OP_PREV, 0], S[eng.F_ENV_PREV, 0] = f_h, f_e
        return S[STATE_ROWS, 0].copy(), tx

    return step


def _drop_untouched(A, B, C, D):
    """Without the rows the sample leaves as they are and nothing reads (the functional
    observer's when it is off): they would be neutral modes at z = 1 of no consequence."""
    n = A.shape[0]
    eye = np.eye(n)
    keep = [j for j in range(n) if not (np.array_equal(A[j], eye[j]) and np.array_equal(A[:, j], eye[:, j])
                                        and not B[j].any() and not C[:, j].any())]
    return A[np.ix_(keep, keep)], B[keep], C[:, keep], D


def loop_model(scenario, contact: bool, h: float = 1e-4):
    """``A, B, C, D`` of one sample (central differences of the compiled map; affine: exact)."""
    step = _one_sample(linear_scenario(scenario, contact))
    n, m = STATE_ROWS.size, 2 * N_PAY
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


def _response(A, B, C, D, z):
    n = A.shape[0]
    out = np.empty((z.size, C.shape[0], B.shape[1]), dtype=complex)
    for i, zz in enumerate(z):
        out[i] = C @ np.linalg.solve(zz * np.eye(n) - A, B.astype(complex)) + D
    return out


def loop_eigenvalues(model, theta):
    """Eigenvalues of ``L(e^jθ) = G_fb G_bf``, sorted by magnitude (descending), (len(θ), N_PAY)."""
    A, B, C, D = model
    G = _response(A, B, C, D, np.exp(1j * theta))
    g_fb = G[:, N_PAY:, :N_PAY]        # rx_b -> tx_f (the master)
    g_bf = G[:, :N_PAY, N_PAY:]        # rx_f -> tx_b (the slave)
    lam = np.linalg.eigvals(g_fb @ g_bf)
    order = np.argsort(-np.abs(lam), axis=1)
    return np.take_along_axis(lam, order, axis=1)


def _radius(eigs) -> tuple[float, int]:
    """Spectral radius without the neutral modes at z = 1, and their number."""
    neutral = np.abs(eigs - 1.0) < NEUTRAL_TOL
    rest = np.abs(eigs[~neutral])
    return (float(rest.max()) if rest.size else 0.0), int(neutral.sum())


def closed_loop_matrix(model, n_f: int, n_b: int, widths: tuple[int, int] = (N_PAY, N_PAY)) -> np.ndarray:
    """The whole loop for fixed delays (samples >= 0), the delay lines as shift registers.

    ``model``'s inputs and outputs are the backward payload then the forward one, of
    ``widths = (p_b, p_f)`` rows (the teleop world's: both ``N_PAY``; the network world's:
    the measurement and the control, :mod:`.network_loop`).
    """
    A, B, C, D = model
    n, (pb, pf) = A.shape[0], widths
    nb, nf = pb * n_b, pf * n_f
    size = n + nb + nf
    i_b, i_f = n, n + nb
    # rx_b[k] = tx_b[k - n_b] (the oldest register), or tx_b[k] = C_b S (no direct term)
    rx_b = np.zeros((pb, size))
    if n_b == 0:
        rx_b[:, :n] = C[:pb]
    else:
        rx_b[:, i_b + nb - pb:i_b + nb] = np.eye(pb)
    tx_f = np.zeros((pf, size))
    tx_f[:, :n] = C[pb:]
    tx_f += D[pb:, :pb] @ rx_b
    rx_f = tx_f if n_f == 0 else np.zeros((pf, size))
    if n_f:
        rx_f[:, i_f + nf - pf:i_f + nf] = np.eye(pf)
    M = np.zeros((size, size))
    M[:n, :n] = A
    M[:n] += B[:, :pb] @ rx_b + B[:, pb:] @ rx_f
    if nb:
        M[i_b:i_b + pb, :n] = C[:pb]
        M[i_b + pb:i_b + nb, i_b:i_b + nb - pb] = np.eye(nb - pb)
    if nf:
        M[i_f:i_f + pf] = tx_f
        M[i_f + pf:i_f + nf, i_f:i_f + nf - pf] = np.eye(nf - pf)
    return M


def teleop_margin(scenario, contact: bool, n_grid: int = 4001) -> dict:
    """Delay-independence, the exact margin and the check at the scenario's worst-case delays."""
    if not scheme_record(scenario.controller.scheme).linear:
        raise ValueError(f"{scenario.controller.scheme} is nonlinear: no exact margin")
    if scenario.controller.scheme in PREDICTOR_NAMES:
        raise ValueError(f"{scenario.controller.scheme}'s loop has the master's delay line as a third "
                         "channel: analysis/predictor_loop.py")
    model = loop_model(scenario, contact)
    period = scenario.sim.period_s
    rho_open, neutral = _radius(np.linalg.eigvals(model[0]))
    theta = np.linspace(1e-4, np.pi, n_grid)
    lam = loop_eigenvalues(model, theta)
    mag = np.abs(lam)
    sup = float(mag.max())
    independent = bool(rho_open < 1 and sup < 1)
    margin = math.inf
    if not independent:
        for i in range(lam.shape[1]):
            for j in np.flatnonzero(np.diff(np.sign(mag[:, i] - 1.0)) != 0):
                lo, hi = theta[j], theta[j + 1]
                f_lo = abs(loop_eigenvalues(model, np.array([lo]))[0, i]) - 1.0
                for _ in range(30):
                    mid = 0.5 * (lo + hi)
                    f_mid = abs(loop_eigenvalues(model, np.array([mid]))[0, i]) - 1.0
                    lo, f_lo, hi = (mid, f_mid, hi) if (f_mid > 0) == (f_lo > 0) else (lo, f_lo, mid)
                th = 0.5 * (lo + hi)
                arg = np.angle(loop_eigenvalues(model, np.array([th]))[0, i]) % (2 * np.pi)
                margin = min(margin, float(arg / th))
        if rho_open >= 1:
            margin = 0.0
    # the worst-case delays (a channel with no variable part has none, whatever variable_s says)
    n_f = int(math.ceil(scenario.control_channel.max_delay_s / period - 1e-9))
    n_b = int(math.ceil(scenario.measurement_channel.max_delay_s / period - 1e-9))
    rho_0, _ = _radius(np.linalg.eigvals(closed_loop_matrix(model, 0, 0)))
    rho_at, _ = _radius(np.linalg.eigvals(closed_loop_matrix(model, n_f, n_b)))
    return {"contact": contact, "open_loop_spectral_radius": rho_open, "neutral_modes": neutral,
            "sup_loop_eigenvalue": sup, "delay_independent": independent,
            "margin_samples": margin, "margin_s": margin * period,
            "stable_without_delay": rho_0 < 1, "round_trip_s": (n_f + n_b) * period,
            "spectral_radius_at_delay": rho_at, "stable_at_delay": rho_at < 1}


def teleop_verdicts(scenario) -> list:
    """``bilateral stability`` for a teleop scenario: free motion and contact, or tdpa's observers."""
    from ..sim.simulate import simulate
    from .delay_verdict import Verdict

    scheme = scenario.controller.scheme
    if scheme in PREDICTOR_NAMES:
        raise ValueError(f"{scheme}: analysis/predictor_loop.py: predictor_verdicts")
    if scheme == "tdpa":
        traj = simulate(scenario)
        po_m, po_s = float(np.nanmin(traj["po_master_j"])), float(np.nanmin(traj["po_slave_j"]))
        return [Verdict("tdpa_observers", "tdpa is nonlinear (its passivity controllers switch): no "
                        "delay margin; the passivity observers of a simulated run instead",
                        sum(c.max_delay_s for c in (scenario.control_channel,
                                                    scenario.measurement_channel)),
                        None, None, None,
                        {"po_min_master_j": po_m, "po_min_slave_j": po_s},
                        head=f"observed energy min {po_m:.3g} J (master side), {po_s:.3g} J (slave "
                             f"side), controller {'on' if scenario.controller.tdpa_controller else 'off'}")]
    out = []
    for contact in (False, True):
        r = teleop_margin(scenario, contact)
        where = "in contact with the wall" if contact else "in free motion"
        neutral = f", {r['neutral_modes']} neutral mode(s) at z = 1" if r["neutral_modes"] else ""
        out.append(Verdict(
            f"{scheme}_{'contact' if contact else 'free'}",
            f"the {scheme} loop as built, linearised {where} (compiled kernels, exact discrete)",
            r["round_trip_s"], bool(r["stable_at_delay"]), r["delay_independent"],
            r["margin_s"], r,
            head=f"sup |eig L| = {r['sup_loop_eigenvalue']:.6g}, open-loop radius "
                 f"{r['open_loop_spectral_radius']:.4g}{neutral}; closed-loop radius at the "
                 f"worst-case round trip {r['spectral_radius_at_delay']:.6g}"))
    return out


def scheme_gains_text(controller) -> str:
    """``K_p = 800 N/m, K_d = 20 N s/m, ...``: the gains of the section's scheme, as its record
    labels them (``Scheme.gain_labels``), each with its field's unit."""
    import dataclasses

    units = {f.name: f.metadata.get("unit", "") for f in dataclasses.fields(controller)}
    parts = []
    for field, label in scheme_record(controller.scheme).gain_labels:
        unit = f" {units[field]}" if units[field] else ""
        parts.append(f"{label} = {getattr(controller, field):g}{unit}")
    return ", ".join(parts)


def plugin_gains_text(scenario) -> str:
    """:func:`scheme_gains_text` of a plug-in scheme: its ``gain_labels``, read from its section."""
    import dataclasses

    from ..plugins.registry import is_reference, plugin

    if not is_reference(scenario.controller.scheme):
        return scheme_gains_text(scenario.controller)
    pl = plugin(scenario.controller.scheme)
    section = scenario.sections.get(pl.name) or pl.params()
    units = {f.name: f.metadata.get("unit", "") for f in dataclasses.fields(section)}
    return ", ".join(f"{label} = {getattr(section, field):g}" + (f" {units[field]}" if units[field] else "")
                     for field, label in pl.gain_labels)


def print_teleop_stability(scenario, as_json: bool, verdicts: list | None = None) -> int:
    """What ``bilateral stability`` prints for a teleop scenario (``verdicts``: default
    :func:`teleop_verdicts`; the predictors' from :mod:`.predictor_loop`)."""
    import json

    verdicts = teleop_verdicts(scenario) if verdicts is None else verdicts
    if as_json:
        print(json.dumps({"scenario": scenario.name, "world": scenario.world,
                          "scheme": scenario.controller.scheme,
                          "tests": [v.to_json() for v in verdicts]}, indent=2))
        return 0
    from ..plugins.kinds import references

    c = scenario.controller
    # a plug-in wall or hand is in the linearised loop: say which
    plugged = "".join(f"; {key} {ref}" for key, ref in references(scenario))
    print(f"{scenario.name}: scheme {c.scheme}, {plugin_gains_text(scenario)}{plugged}; worst-case delays "
          f"{scenario.control_channel.max_delay_s:g} s forward, "
          f"{scenario.measurement_channel.max_delay_s:g} s back")
    for v in verdicts:
        print(f"  {v.test:<21} {v.model}")
        print(f"  {'':<21} {v.summary()}")
    return 0
