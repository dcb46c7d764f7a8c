"""Exact discrete-time stability of the network loop as it runs (sampling, filters, DOBs).

The continuous model of :mod:`bilateral.analysis.stability` assumes an ideal DOB
and exact velocities. The loop that runs has a 1 kHz sample, the pseudo-derivative
velocity filter, the DOB low-pass with its one-sample current delay, the physics
integrated over sub-steps, and delays of a whole number of samples. This module
linearises *the very kernels of the sample loop* (``device_sense``,
``device_actuate``, ``network_master_step``, ``slave_acceleration``,
``motor_substep``) around rest, in the order of :mod:`bilateral.worlds.network`,
for the linear part of the plants (true mass, force constant and viscous friction;
Coulomb friction, stiction, encoder quantisation and saturation are left out):

* slave side: state ``s`` (true position and velocity, device state), input the
  received current, output the sent ``(x_s, v_s)``:
  ``s[k+1] = A_s s[k] + B_s i_rx[k]``, ``y[k] = C_s s[k]``;
* master side: state ``m`` (network-DOB and device state), input the received
  ``(x_d, v_d)``, output the sent current: ``m[k+1] = A_m m[k] + B_m y_d[k]``,
  ``i_c[k] = C_m m[k] + D_m y_d[k]``.

With ``N = N_c + N_m`` samples of round trip the loop closes as
``1 - L0(z) z^-N = 0``, ``L0 = H_m(z) G_s(z)``. Exact tests:

* every ``N`` (delay-independent): ``A_s``, ``A_m`` Schur and ``|L0(e^jθ)| < 1`` for all θ;
* otherwise the smallest destabilising round trip is the smallest
  ``N* = (arg L0(e^jθ) mod 2π) / θ`` over the frequencies where ``|L0| = 1``
  (if the loop is stable at ``N = 0``); ``N* T`` is the delay margin.

:func:`closed_loop_matrix` builds the full loop for a given ``N`` (ring buffers as
shift registers) so that its spectral radius checks the above directly.
"""

from __future__ import annotations

import math

import numpy as np

from .. import devices
from ..controllers import network_position as npos
from ..controllers.network_position import network_master_step, slave_acceleration
from ..devices import device_actuate, device_sense
from ..layout import span
from ..plants.motor import motor_substep

N_SLAVE = 2 + devices.N_STATE        # true x, v and the device rows
N_MASTER = npos.N_STATE             # the network DOB and controller rows


def _linear_scenario(scenario):
    """The scenario with the nonlinear parts removed (friction, quantisation, limits)."""
    return scenario.with_changes({
        "slave.coulomb_n": 0.0, "slave.static_n": 0.0, "slave.gravity_n": 0.0, "slave.max_force_n": 1e9,
        "master.coulomb_n": 0.0, "master.static_n": 0.0, "master.gravity_n": 0.0, "master.max_force_n": 1e9,
        "encoder.resolution_m": 0.0, "estimators.known_coulomb_n": 0.0, "estimators.known_gravity_n": 0.0,
        "environment.enabled": False})


def _parameters(scenario) -> np.ndarray:
    from ..worlds.network import _param_column

    return _param_column(_linear_scenario(scenario))[:, None].copy()


def _slave_step(P, state, i_rx, period, n_sub):
    from ..worlds import network as eng

    S = np.zeros((eng.N_S, 1))
    S[eng.X_S, 0], S[eng.V_S, 0] = state[0], state[1]
    dev_p, dev_s, motor = eng.DEV_S_P, eng.DEV_S_S, eng.MOTOR_S_P
    S[span(dev_s), 0] = state[2:]
    x_enc, v_hat, _d, _f = device_sense(P, dev_p.start, S, dev_s.start, 0, S[eng.X_S, 0], S[eng.V_S, 0])
    a_s = slave_acceleration(P, eng.CTRL_P.start, 0, i_rx, x_enc, v_hat)
    current = device_actuate(P, dev_p.start, S, dev_s.start, 0, a_s)
    x, v = S[eng.X_S, 0], S[eng.V_S, 0]
    dt = period / n_sub
    for _ in range(n_sub):
        x, v, _acc = motor_substep(P[motor.inv_mass, 0], P[motor.k, 0], P[motor.viscous, 0],
                                   0.0, 0.0, P[motor.stick_v, 0], 0.0, current, 0.0, x, v, dt)
    new = np.concatenate([[x, v], S[span(dev_s), 0]])
    return new, np.array([x_enc, v_hat])


def _master_step(P, state, y_d):
    from ..worlds import network as eng

    S = np.zeros((eng.N_S, 1))
    S[span(eng.CTRL_S), 0] = state
    # the master itself rests at the origin (it does not depend on the slave)
    i_c, _x, _v = network_master_step(P, eng.CTRL_P.start, S, eng.CTRL_S.start, 0, 0.0, 0.0,
                                      y_d[0], y_d[1])
    return S[span(eng.CTRL_S), 0].copy(), i_c


def _jacobian(step, n_state, n_in):
    """``A, B, C, D`` of a linear one-sample map by unit perturbations (exact for a linear map)."""
    x0 = np.zeros(n_state)
    u0 = np.zeros(n_in)
    f0, y0 = step(x0, u0)
    y0 = np.atleast_1d(y0)
    A = np.zeros((n_state, n_state))
    C = np.zeros((y0.size, n_state))
    for j in range(n_state):
        e = np.zeros(n_state)
        e[j] = 1.0
        f, y = step(e, u0)
        A[:, j] = f - f0
        C[:, j] = np.atleast_1d(y) - y0
    B = np.zeros((n_state, n_in))
    D = np.zeros((y0.size, n_in))
    for j in range(n_in):
        e = np.zeros(n_in)
        e[j] = 1.0
        f, y = step(x0, e)
        B[:, j] = f - f0
        D[:, j] = np.atleast_1d(y) - y0
    return A, B, C, D


def side_models(scenario) -> dict[str, tuple[np.ndarray, ...]]:
    """``{"slave": (A_s, B_s, C_s, D_s), "master": (A_m, B_m, C_m, D_m)}`` of the running loop."""
    P = _parameters(scenario)
    period, n_sub = scenario.sim.period_s, scenario.sim.substeps
    slave = _jacobian(lambda s, u: _slave_step(P, s, u[0], period, n_sub), N_SLAVE, 1)
    master = _jacobian(lambda m, u: _master_step(P, m, u), N_MASTER, 2)
    return {"slave": slave, "master": master}


def _frequency_response(a, b, c, d, z, block: int = 4096):
    """``C (zI - A)^-1 B + D`` for each ``z`` (vectorised in blocks), shape (len(z), p, m)."""
    n = a.shape[0]
    out = np.empty((z.size, c.shape[0], b.shape[1]), dtype=complex)
    for lo in range(0, z.size, block):
        zz = z[lo:lo + block]
        mats = zz[:, None, None] * np.eye(n) - a
        x = np.linalg.solve(mats, np.broadcast_to(b.astype(complex), (zz.size, *b.shape)))
        out[lo:lo + block] = c @ x + d
    return out


def loop_gain(models: dict, theta: np.ndarray) -> np.ndarray:
    """``L0(e^jθ) = H_m G_s`` on the unit circle, shape like ``theta``."""
    z = np.exp(1j * np.ravel(np.asarray(theta, dtype=float)))
    g_s = _frequency_response(*models["slave"], z)       # (n, 2, 1)
    h_m = _frequency_response(*models["master"], z)      # (n, 1, 2)
    return (h_m @ g_s)[:, 0, 0].reshape(np.shape(theta))


def closed_loop_matrix(models: dict, n_control: int, n_measurement: int) -> np.ndarray:
    """The whole loop for fixed delays (samples), delay lines as shift registers."""
    a_s, b_s, c_s, _d_s = models["slave"]
    a_m, b_m, c_m, d_m = models["master"]
    ns, nm = a_s.shape[0], a_m.shape[0]
    # the slave's outputs wait n_measurement samples (2 per sample), the current n_control
    nq, nc = 2 * n_measurement, n_control
    n = ns + nm + nq + nc
    M = np.zeros((n, n))
    i_s, i_m, i_q, i_c = 0, ns, ns + nm, ns + nm + nq
    # y_d[k]: y_s[k - N_m] (the oldest register), or y_s[k] itself if N_m = 0
    y_d = np.zeros((2, n))
    if n_measurement == 0:
        y_d[:, i_s:i_s + ns] = c_s
    else:
        y_d[:, i_q + nq - 2:i_q + nq] = np.eye(2)
    # i_c[k] = C_m m + D_m y_d
    ic = np.zeros((1, n))
    ic[:, i_m:i_m + nm] = c_m
    ic += d_m @ y_d
    # i_rx[k] = i_c[k - N_c]
    if n_control == 0:
        irx = ic
    else:
        irx = np.zeros((1, n))
        irx[0, i_c + nc - 1] = 1.0
    M[i_s:i_s + ns, i_s:i_s + ns] = a_s
    M[i_s:i_s + ns] += b_s @ irx
    M[i_m:i_m + nm, i_m:i_m + nm] = a_m
    M[i_m:i_m + nm] += b_m @ y_d
    if nq:
        M[i_q:i_q + 2, i_s:i_s + ns] = c_s                    # newest register: y_s[k]
        M[i_q + 2:i_q + nq, i_q:i_q + nq - 2] = np.eye(nq - 2)
    if nc:
        M[i_c:i_c + 1] = ic
        M[i_c + 1:i_c + nc, i_c:i_c + nc - 1] = np.eye(nc - 1)
    return M


def spectral_radius(M: np.ndarray) -> float:
    return float(np.abs(np.linalg.eigvals(M)).max())


def discrete_margin(scenario, n_grid: int = 20001) -> dict:
    """Exact discrete delay margin of the running loop (see the module docstring).

    Returns
    -------
    dict
        ``slave_schur``, ``master_schur`` (bool) and their spectral radii,
        ``stable_without_delay``, ``sup_loop_gain``, ``delay_independent``,
        ``margin_samples`` (real; ``inf`` if delay-independent, 0 if unstable at
        N = 0), ``margin_s`` (``margin_samples * T``), ``crossing_rad_s``.
    """
    models = side_models(scenario)
    period = scenario.sim.period_s
    rho_s = spectral_radius(models["slave"][0])
    rho_m = spectral_radius(models["master"][0])
    rho0 = spectral_radius(closed_loop_matrix(models, 0, 0))
    theta = np.linspace(1e-6, np.pi, n_grid)
    gain = loop_gain(models, theta)
    mag = np.abs(gain)
    sup = float(mag.max())
    stable0 = rho0 < 1.0
    independent = bool(rho_s < 1 and rho_m < 1 and sup < 1 and stable0)
    margin = math.inf
    crossings = []
    if not stable0:
        margin = 0.0
    elif not independent:
        idx = np.flatnonzero(np.diff(np.sign(mag - 1.0)) != 0)
        for i in idx:
            # refine the crossing |L0| = 1 by bisection between neighbouring grid points
            lo, hi = theta[i], theta[i + 1]
            f_lo = abs(loop_gain(models, np.array([lo]))[0]) - 1.0
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                f_mid = abs(loop_gain(models, np.array([mid]))[0]) - 1.0
                if (f_mid > 0) == (f_lo > 0):
                    lo, f_lo = mid, f_mid
                else:
                    hi = mid
            th = 0.5 * (lo + hi)
            n_star = (np.angle(loop_gain(models, np.array([th]))[0]) % (2 * np.pi)) / th
            crossings.append(th / period)
            margin = min(margin, float(n_star))
    return {"slave_schur": rho_s < 1, "slave_spectral_radius": rho_s,
            "master_schur": rho_m < 1, "master_spectral_radius": rho_m,
            "stable_without_delay": stable0, "sup_loop_gain": sup,
            "delay_independent": independent, "margin_samples": margin,
            "margin_s": margin * period, "crossing_rad_s": crossings}
