"""Model-following compensation with a discrete sliding-mode controller (thesis §3.1.4, eqs 70-76).

A DOB leaves the residual ``δτ = (s/g) Q_g τ_dis`` (eq 69): the filtered
derivative of the disturbance. Environment contact makes ``τ_dis`` rise fast
and with one sign, so the slave lags its reference in proportion to the speed
of the motion (Fig 3.6). The compensation runs a *virtual* slave: the nominal
plant ``M_n x_v'' = K_n i_v`` with no environment (no disturbance at all),
"identical to the actual slave system" and "fed with the same input": it runs
the slave's own control law on its own state with the same received command,
so it produces the ideal, environment-free trajectory. A sliding-mode
controller on the virtual-minus-actual error pushes the actual slave onto it::

    ξ = [Δx, Δv] = [x_v - x, v_v - v]                              (eq 70)
    σ = α Δx + β Δv                                                (eq 71)
    σ' + λ σ + μ sgn σ = 0                                         (eq 72)
    u[k] = u[k-1] + (GB)^-1 [(σ[k] - σ[k-1])/T + λ σ[k] + μ sgn σ[k]],  GB = β K_n/M_n
                                                                    (eq 75, corrected: E17)

and the slave's total current is ``i = i_ref + τ̂/K_n + u``. The DOB is fed this
total current (``device_actuate`` stores what was applied), so it does not
mistake ``u`` for a disturbance and cancel it.

Why the ``(σ[k] - σ[k-1])/T`` term (E17): the printed recursion
``u[k] = u[k-1] + (GB)^-1 (λσ + μ sgn σ)`` makes ``u`` the *integral* of σ. On
the double-integrator error this gives the characteristic polynomial
``s³ + (λ/T) s + λα/(βT)`` with no ``s²`` term, which has roots in the right
half plane. The derivation (73)-(74) asks for ``u = u_eq + (GB)^-1(λσ + μ sgnσ)``
with ``u_eq ≈ u[k-1] + σ'/(GB)``, which is the corrected form. On the sliding
manifold σ = 0 the position error decays at ``α/β`` (time constant ``β/α``).

**The equivalent-control lag T_c.** Summed, the corrected recursion is
``b u = (σ + λ Σ T σ) / (β T)``: a velocity feedback of gain ``1/T`` (1000 1/s at
1 kHz) on the error. On the ideal error plant it is exactly eq 72; on a real
slave it goes through the DOB, whose slower velocity filter (cut-off ``g_v``)
makes the DOB-compensated motor a lightly damped resonance near ``sqrt(g g_v)``,
and that loop is unstable. ``equivalent_control_time_s = T_c`` scales the step
by ``T/T_c`` (``u`` follows the E17 target through a first-order lag): the error
dynamics become ``β T_c s³ + β s² + (α + βλ) s + αλ = 0``, which keeps the roots
``-λ`` and ``-α/β`` of the design while ``1/T_c`` is well above them and adds one
at about ``-1/T_c``. ``T_c = T`` is E17 exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..devices import EstimatorParams
from ..filters import pseudo_derivative_coefficients, pseudo_derivative_step
from ..layout import declare
from ..parameters import Params, param

# parameter rows
PARAMS = declare("model-following compensation", "period", "b", "alpha", "beta", "lambda_", "mu",
                 "vel_pole", "vel_gain", "exact_vel", "enabled", "rate")
(P_PERIOD, P_B, P_ALPHA, P_BETA, P_LAMBDA, P_MU, P_VEL_POLE, P_VEL_GAIN, P_EXACT_VEL, P_ENABLED,
 P_RATE) = PARAMS.offsets
N_PARAMS = PARAMS.size

# state rows: virtual plant (position, velocity), the position error and its velocity
# estimate, sliding variable, applied compensation, and the reference of the last sample
STATE = declare("model-following compensation state", "x_v", "v_v", "dx", "dv_hat", "sigma", "u",
                "a_ref")
S_X_V, S_V_V, S_DX, S_DV_HAT, S_SIGMA, S_U, S_A_REF = STATE.offsets
N_STATE = STATE.size
ERROR_VELOCITY_SOURCES = ("difference", "pseudo_derivative", "exact")


@dataclass(frozen=True)
class ModelFollowingParams(Params):
    """Model-following compensation of the slave (virtual nominal plant + discrete SMC)."""

    enabled: bool = param(True, doc="apply the compensation u (the virtual plant and σ run either way)",
                          source="thesis §3.1.4")
    position_weight_1_per_s: float = param(
        5.0, lo=0.0, lo_open=True, hi=1e4, unit="1/s",
        doc="α of σ = α Δx + β Δv; on σ = 0 the position error decays at α/β",
        source="thesis §3.1.5: [α β] = [5 1]")
    velocity_weight: float = param(1.0, lo=0.0, lo_open=True, hi=1e4, unit="1",
                                   doc="β of σ = α Δx + β Δv", source="thesis §3.1.5: [α β] = [5 1]")
    decay_rate_1_per_s: float = param(10.0, lo=0.0, lo_open=True, hi=1e4, unit="1/s",
                                      doc="λ: exponential rate of σ (eq 72)",
                                      source="thesis §3.1.5: λ = 10")
    switching_gain_m_s2: float = param(0.001, lo=0.0, hi=1e3, unit="m/s^2",
                                       doc="μ: sign-term gain of eq 72 (small against chattering)",
                                       source="thesis §3.1.5: μ = 0.001")
    error_velocity: str = param(
        "difference", choices=ERROR_VELOCITY_SOURCES,
        doc="Δv from Δx = x_v - x_enc: 'difference' (Δx[k] - Δx[k-1])/T, 'pseudo_derivative' "
            "(Tustin, error_velocity_cutoff_rad_s), or 'exact' v_v - v (ideal sensor, analysis)",
        source="chosen: the thesis does not say; the plain difference has the least lag, and "
               "the device's 200 rad/s filter destabilises this loop (docs/force-delay.md)")
    error_velocity_cutoff_rad_s: float = param(
        1000.0, lo=0.0, lo_open=True, hi=1e6, unit="rad/s",
        doc="cut-off of the pseudo-derivative of Δx (error_velocity = 'pseudo_derivative')",
        source="assumption")
    equivalent_control_time_s: float = param(
        0.01, lo=0.0, hi=10.0, unit="s",
        doc="T_c: the recursion's step is scaled by T/T_c (a first-order lag of time constant "
            "T_c on the equivalent control); T_c <= T is the E17 recursion itself",
        source="chosen: with T_c = T the recursion is a 1/T = 1000 1/s velocity loop, unstable "
               "through the slave's DOB and velocity filter (network presets, 500 rad/s: unstable "
               "at 1-1.5 ms, stable from 2 ms; slower filters need more); 10 ms keeps a margin "
               "(docs/force-delay.md)")


def pack_model_following(params: ModelFollowingParams, estimators: EstimatorParams,
                         period_s: float) -> np.ndarray:
    """Kernel coefficients, shape ``(N_PARAMS,)``."""
    p = np.zeros(N_PARAMS)
    p[P_PERIOD] = period_s
    p[P_B] = estimators.nominal_force_constant_n_per_a / estimators.nominal_mass_kg
    p[P_ALPHA] = params.position_weight_1_per_s
    p[P_BETA] = params.velocity_weight
    p[P_LAMBDA] = params.decay_rate_1_per_s
    p[P_MU] = params.switching_gain_m_s2
    if params.error_velocity == "difference":
        pole, gain = 0.0, 1.0 / period_s          # v[k] = (x[k] - x[k-1]) / T
    else:
        pole, gain = pseudo_derivative_coefficients(params.error_velocity_cutoff_rad_s, period_s,
                                                    "tustin")
    p[P_VEL_POLE], p[P_VEL_GAIN] = pole, gain
    p[P_EXACT_VEL] = 1.0 if params.error_velocity == "exact" else 0.0
    p[P_ENABLED] = 1.0 if params.enabled else 0.0
    p[P_RATE] = period_s / max(params.equivalent_control_time_s, period_s)
    return p


def initial_model_following_state(initial_position_m: np.ndarray) -> np.ndarray:
    """State at rest with the virtual plant on the actual one, shape ``(N_STATE, B)``."""
    x0 = np.atleast_1d(np.asarray(initial_position_m, dtype=float))
    S = np.zeros((N_STATE, x0.shape[0]))
    S[S_X_V] = x0
    return S


@njit(inline="always", cache=True)
def model_following_update(P, p0, S, s0, b, x, v):
    """Advance the virtual plant and compute the compensation current of this sample.

    Parameters
    ----------
    P, S : ndarray, shape (n_params, B), (n_state, B)
        Parameter and state arrays holding this block at rows ``p0``, ``s0``
        onwards; column ``b`` is read and updated.
    p0, s0, b : int
        First parameter row, first state row, batch element.
    x, v : float
        The actual slave's encoder position (m) and velocity estimate (m/s) at
        this sample (from ``device_sense``).

    Returns
    -------
    u, sigma, dx : float
        Compensation current ``u[k]`` (A; 0 when disabled), sliding variable
        ``σ[k]`` (m/s) and position error ``Δx[k] = x_v - x`` (m).

    Notes
    -----
    The virtual plant is updated exactly (ZOH) with the acceleration the caller
    computed for it at the last sample (the slave's law on the virtual state,
    :func:`model_following_commit`)::

        x_v[k] = x_v[k-1] + T v_v[k-1] + T²/2 a[k-1],   v_v[k] = v_v[k-1] + T a[k-1]

    then ``Δx[k] = x_v[k] - x[k]``, ``Δv[k]`` its difference ``(Δx[k] - Δx[k-1])/T``
    (or pseudo-derivative, or ``v_v - v``), ``σ[k] = α Δx[k] + β Δv[k]`` and the
    corrected recursion (E17) with the lag ``T_c``::

        u[k] = u[k-1] + (T/T_c) [(σ[k] - σ[k-1])/T + λσ[k] + μ sgnσ[k]] / (β b)

    with ``b = K_n/M_n`` (``T/T_c`` is 1 for ``T_c <= T``). ``u[k-1]`` is the
    compensation actually applied (after the drive limit; see
    :func:`model_following_commit`), which keeps the recursion from winding up
    when the current saturates.

    References
    ----------
    Thesis eqs 70-76, Fig 3.7; errata E17.
    """
    period = P[p0 + P_PERIOD, b]
    a_prev = S[s0 + S_A_REF, b]
    v_v_prev = S[s0 + S_V_V, b]
    x_v = S[s0 + S_X_V, b] + period * v_v_prev + 0.5 * period * period * a_prev
    v_v = v_v_prev + period * a_prev
    dx = x_v - x
    dv_pd = pseudo_derivative_step(P[p0 + P_VEL_POLE, b], P[p0 + P_VEL_GAIN, b], S[s0 + S_DV_HAT, b],
                                   dx, S[s0 + S_DX, b])
    dv = (v_v - v) if P[p0 + P_EXACT_VEL, b] > 0.5 else dv_pd
    sigma = P[p0 + P_ALPHA, b] * dx + P[p0 + P_BETA, b] * dv
    sign = 1.0 if sigma > 0.0 else (-1.0 if sigma < 0.0 else 0.0)
    step = ((sigma - S[s0 + S_SIGMA, b]) / period + P[p0 + P_LAMBDA, b] * sigma
            + P[p0 + P_MU, b] * sign) / (P[p0 + P_BETA, b] * P[p0 + P_B, b])
    u = (S[s0 + S_U, b] + P[p0 + P_RATE, b] * step) * P[p0 + P_ENABLED, b]
    S[s0 + S_X_V, b] = x_v
    S[s0 + S_V_V, b] = v_v
    S[s0 + S_DX, b] = dx
    S[s0 + S_DV_HAT, b] = dv_pd
    S[s0 + S_SIGMA, b] = sigma
    return u, sigma, dx


@njit(inline="always", cache=True)
def model_following_commit(S, s0, b, a_virtual, u_applied):
    """Store the virtual plant's acceleration for the coming sample and the compensation applied.

    ``a_virtual`` (m/s²) is the slave's control law evaluated on the virtual
    state ``S[s0 + S_X_V], S[s0 + S_V_V]`` with the same input as the actual
    slave; it is held over the coming sample (ZOH). ``u_applied`` (A) is the
    compensation that reached the motor after the drive limit.
    """
    S[s0 + S_A_REF, b] = a_virtual
    S[s0 + S_U, b] = u_applied


class ModelFollowing:
    """The model-following compensation of one slave, stepped one sample at a time.

    Parameters
    ----------
    params : ModelFollowingParams
    estimators : EstimatorParams
        The slave device's nominal parameters and velocity estimation.
    period_s : float
    initial_position_m : float

    Examples
    --------
    >>> from bilateral.devices import EstimatorParams
    >>> mf = ModelFollowing(ModelFollowingParams(), EstimatorParams(), 1e-3)
    >>> u, sigma, dx = mf.update(0.0, 0.0)
    >>> mf.commit(0.0, u)
    """

    def __init__(self, params: ModelFollowingParams, estimators: EstimatorParams, period_s: float,
                 initial_position_m: float = 0.0) -> None:
        self.params = pack_model_following(params, estimators, period_s)[:, None]
        self.state = initial_model_following_state(np.array([initial_position_m]))

    def update(self, x: float, v: float) -> tuple[float, float, float]:
        """``(u, σ, Δx)`` of this sample (see :func:`model_following_update`)."""
        return model_following_update(self.params, 0, self.state, 0, 0, x, v)

    @property
    def virtual_state(self) -> tuple[float, float]:
        """Virtual position (m) and velocity (m/s) at this sample (after :meth:`update`)."""
        return float(self.state[S_X_V, 0]), float(self.state[S_V_V, 0])

    def commit(self, a_virtual: float, u_applied: float) -> None:
        """Store the virtual acceleration and applied compensation (see :func:`model_following_commit`)."""
        model_following_commit(self.state, 0, 0, a_virtual, u_applied)
