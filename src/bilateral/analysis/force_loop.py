"""The master's local force loop through the environment, under round-trip delay (errata E20).

With the local force controller of §3.2.1 the master is force controlled,
``a_m_ref = -(K_f/M_n)(F̂_m + F_s(t - D_m))``, and the slave follows the master
position ``D_c`` late. Linearised in contact (environment ``F_s = K_e x_e + d_e x_e'``)
and with ideal slave position tracking (``x_s(t) = x_m(t - D_c)``), the loop
operator hand → master → network → slave → environment → network → master has
the characteristic quasi-polynomial::

    p0(s) + p1(s) exp(-s T_rt),   T_rt = D_c + D_m
    p0(s) = (M_n/K_f) s² (s + g_r) + g_r (m s² + d_h s + k_h)
    p1(s) = g_r (d_e s + K_e)

(times ``(s + g_f)`` and ``g_f`` with a low-pass ``g_f`` on the received force)

where ``m = m_h + (M - M_n)`` is the mass the master RFOB sees as external
(hand mass and mass mismatch), ``d_h``, ``k_h`` the hand damping and stiffness,
and ``g_r`` the RFOB cut-off (both forces pass through an RFOB; ``g_r = inf``
drops the filter: ``p0 = (M_n/K_f + m) s² + d_h s + k_h``). The thesis says
closing the force loop only on the master "guarantees stability"; it does not:
the environment closes the loop *through* the round trip. The loop is stable for
every delay only if ``|p1(jω)| < |p0(jω)|`` for all ω (a hand much stiffer than
the environment); otherwise it loses stability at a finite delay margin.

With the estimated force of §3.2.2 the master feels ``K̂ max(0, x̂_s - x_w)``
computed from its own on-time slave estimate, so the loop is delay-free::

    p0(s) + (s + g_r) K̂        (no exponential)

and only the slow adaptation of ``K̂`` uses delayed data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FORCE_SCHEMES = ("delayed", "estimated")


@dataclass(frozen=True)
class QuasiPolynomial:
    """``p0(s) + p1(s) exp(-s delay)``; coefficients highest power first (``numpy.polyval``)."""

    p0: np.ndarray
    p1: np.ndarray
    delay_s: float

    def evaluate(self, s: np.ndarray) -> np.ndarray:
        s = np.asarray(s, dtype=complex)
        return np.polyval(self.p0, s) + np.polyval(self.p1, s) * np.exp(-s * self.delay_s)


def force_loop(nominal_mass_kg: float, force_gain: float, hand_mass_kg: float,
               hand_stiffness_n_per_m: float, hand_damping_n_s_per_m: float,
               environment_stiffness_n_per_m: float, environment_damping_n_s_per_m: float = 0.0,
               round_trip_delay_s: float = 0.0, rfob_cutoff_rad_s: float = math.inf,
               scheme: str = "delayed", stiffness_estimate_n_per_m: float | None = None,
               mass_mismatch_kg: float = 0.0,
               feedback_cutoff_rad_s: float = math.inf) -> QuasiPolynomial:
    """Characteristic quasi-polynomial of the master force loop in contact.

    Parameters
    ----------
    nominal_mass_kg, force_gain : float
        ``M_n`` (kg) and ``K_f`` of ``a_m_ref = -(K_f/M_n) e_F``.
    hand_mass_kg, hand_stiffness_n_per_m, hand_damping_n_s_per_m : float
        Operator hand impedance ``m_h``, ``k_h``, ``d_h``.
    environment_stiffness_n_per_m, environment_damping_n_s_per_m : float
        ``K_e``, ``d_e``.
    round_trip_delay_s : float
        ``T_rt = D_c + D_m`` (ignored for ``scheme='estimated'``).
    rfob_cutoff_rad_s : float
        RFOB cut-off ``g_r`` (``inf``: ideal force measurement).
    scheme : {"delayed", "estimated"}
        Force fed back: the delayed measurement (§3.2.1) or ``K̂ x̂_e`` (§3.2.2).
    stiffness_estimate_n_per_m : float, optional
        ``K̂`` for the estimated scheme (default: ``K_e``, i.e. converged).
    mass_mismatch_kg : float
        ``M - M_n`` of the master.
    feedback_cutoff_rad_s : float
        Low-pass ``g_f/(s + g_f)`` on the received force (``'delayed'`` only;
        ``inf``: none): ``p0`` is multiplied by ``(s + g_f)``, ``p1`` by ``g_f``.

    Returns
    -------
    QuasiPolynomial
        Its roots (``delay_s = 0`` for the estimated scheme: ``p1`` is zero).

    References
    ----------
    Thesis §3.2.1 (eqs 77-78), §3.2.2 (eq 79); errata E20.
    """
    if scheme not in FORCE_SCHEMES:
        raise ValueError(f"scheme {scheme!r} is not one of {FORCE_SCHEMES}")
    apparent = nominal_mass_kg / force_gain
    m_ext = hand_mass_kg + mass_mismatch_kg
    hand = np.array([m_ext, hand_damping_n_s_per_m, hand_stiffness_n_per_m])
    if math.isinf(rfob_cutoff_rad_s):
        p0 = np.polyadd(np.array([apparent, 0.0, 0.0]), hand)
        filt = np.array([1.0])
    else:
        g = rfob_cutoff_rad_s
        p0 = np.polyadd(np.polymul([apparent, 0.0, 0.0], [1.0, g]), g * hand)
        filt = np.array([g])
    if scheme == "delayed":
        p1 = np.polymul(filt, [environment_damping_n_s_per_m, environment_stiffness_n_per_m])
        if not math.isinf(feedback_cutoff_rad_s):
            p0 = np.polymul(p0, [1.0, feedback_cutoff_rad_s])
            p1 = feedback_cutoff_rad_s * p1
        return QuasiPolynomial(np.trim_zeros(p0, "f"), np.trim_zeros(p1, "f") if p1.any() else p1,
                               round_trip_delay_s)
    k_hat = (environment_stiffness_n_per_m if stiffness_estimate_n_per_m is None
             else stiffness_estimate_n_per_m)
    # the estimate is computed on the master, not filtered by the RFOB: (s + g) K̂ after
    # multiplying through by (s + g)
    est = k_hat * (np.array([1.0, rfob_cutoff_rad_s]) if not math.isinf(rfob_cutoff_rad_s)
                   else np.array([1.0]))
    return QuasiPolynomial(np.polyadd(p0, est), np.zeros(1), 0.0)


def crossing_frequencies(qp: QuasiPolynomial) -> np.ndarray:
    """Frequencies ω > 0 (rad/s) where ``|p0(jω)| = |p1(jω)|``: the only places a root can cross."""
    from .delay_margin import crossing_frequencies as crossings

    return crossings(np.asarray(qp.p0, float), np.asarray(qp.p1, float))


def is_hurwitz(p: np.ndarray) -> bool:
    """All roots of the polynomial ``p`` (highest power first) in the open left half plane."""
    from .delay_margin import is_hurwitz_poly

    p = np.trim_zeros(np.asarray(p, dtype=float), "f")
    return True if len(p) <= 1 else bool(is_hurwitz_poly(p)[0])


def delay_margin(qp: QuasiPolynomial) -> float:
    """Smallest delay (s) at which a root of ``p0 + p1 exp(-sτ)`` reaches the imaginary axis.

    ``inf`` when the loop is stable for every delay, ``0`` when it is unstable
    already without delay (:func:`bilateral.analysis.delay_margin.delay_margin`;
    retarded case only, ``deg p1 < deg p0``).
    """
    from .delay_margin import delay_margin as margin

    p0 = np.trim_zeros(np.asarray(qp.p0, float), "f")
    p1 = np.trim_zeros(np.asarray(qp.p1, float), "f") if np.any(qp.p1) else np.zeros(1)
    if len(p1) >= len(p0):
        raise ValueError("neutral or advanced quasi-polynomial: deg p1 must be below deg p0")
    return margin(p0, p1)


def scenario_force_loop(scenario, scheme: str) -> QuasiPolynomial:
    """:func:`force_loop` with the parameters of a network-world scenario (worst-case delays)."""
    from .local_wall import local_wall

    op, est, force = scenario.operator, scenario.estimators, scenario.force
    # a measured table: its local slope 1 cm deep (analysis/local_wall.py)
    k_env, d_env = local_wall(scenario, "the force loop's delay margin")
    return force_loop(
        est.nominal_mass_kg, force.force_gain, op.hand_mass_kg, op.hand_stiffness_n_per_m,
        op.hand_damping_n_s_per_m, k_env, d_env,
        scenario.control_channel.max_delay_s + scenario.measurement_channel.max_delay_s,
        est.rfob_cutoff_rad_s, scheme=scheme,
        mass_mismatch_kg=scenario.master.mass_kg - est.nominal_mass_kg,
        feedback_cutoff_rad_s=force.delayed_force_cutoff_rad_s)
