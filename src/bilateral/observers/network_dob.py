"""Network disturbance observer: the master's on-time estimate of the delayed slave (thesis §3.1.2).

The master receives the slave's position and velocity ``D_m`` late and sends its
current ``D_c`` late. Treating the effect of the delay as a *network disturbance*
acting on a nominal model of the slave (eq 56)::

    tau_nw(t) = K_n u(t) - M_n v_d'(t),         v_d(t) = v_s(t - D_m)

where ``u`` is the current the model is driven with (the control current plus
the convergence terms on the estimator, eq 63), the observer estimates it through
``Q = g/(s+g)`` like a DOB, integrates it through the nominal inertia into the
velocity that builds up during the delay (eq 57) and adds it to the *delayed
velocity* (eq 58, corrected: errata E13)::

    dv = (1/M_n) ∫ tau_nw_hat,   v_hat = v_d + dv,   x_hat = x_d + ∫ dv

In transfer-function form ``V_hat = (1 - Q) V_d + Q b U / s`` with ``b = K_n/M_n``:
a communication-disturbance-observer (Smith-predictor-like) structure. Because
the model is driven by the current *before* it crosses the control channel, the
estimate predicts the slave's response ``D_c`` ahead: ``x_hat(t) -> x_s(t + D_c)``
(errata E14), not ``x_s(t)`` as the thesis's text says.
"""

from __future__ import annotations

from numba import njit


@njit(inline="always", cache=True)
def network_dob_update(pole, nominal_force_constant, nominal_mass, period_s, tau_prev, dv_prev,
                       dx_prev, model_current_prev, v_delayed, v_delayed_prev):
    """One sample of the network disturbance observer.

    Parameters
    ----------
    pole : float
        ``a = exp(-g T)`` of the observer low-pass (cut-off ``g``, rad/s).
    nominal_force_constant, nominal_mass : float
        ``K_n`` (N/A) and ``M_n`` (kg) of the slave model.
    period_s : float
        Sample period ``T``, s.
    tau_prev, dv_prev, dx_prev : float
        Previous network-disturbance estimate (N), velocity correction (m/s) and
        position correction (m).
    model_current_prev : float
        ``u[k-1]``: control current plus the estimator's convergence terms of the
        previous sample, A.
    v_delayed, v_delayed_prev : float
        Delayed slave velocity held by the receiver now and one sample ago, m/s.

    Returns
    -------
    tau_nw_hat, dv, dx : float
        ``v_hat = v_delayed + dv`` and ``x_hat = x_delayed + dx``.

    Notes
    -----
    ::

        tau[k] = a tau[k-1] + (1 - a) (K_n u[k-1] - M_n (v_d[k] - v_d[k-1]) / T)
        dv[k]  = dv[k-1] + (T / M_n) tau[k]
        dx[k]  = dx[k-1] + (T / 2) (dv[k] + dv[k-1])

    The low-pass is the exact ZOH map, as in the DOB; the position correction is
    the trapezoidal integral of the velocity correction.

    References
    ----------
    Thesis eqs 56-58; errata E12 (eq 57 integrates the *estimated* network
    disturbance), E13 (eq 58 adds ``dv`` to the delayed velocity, not position),
    E14 (the estimate leads the slave by ``D_c``).
    """
    d_raw = (nominal_force_constant * model_current_prev
             - nominal_mass * (v_delayed - v_delayed_prev) / period_s)
    tau = pole * tau_prev + (1.0 - pole) * d_raw
    dv = dv_prev + (period_s / nominal_mass) * tau
    dx = dx_prev + 0.5 * period_s * (dv + dv_prev)
    return tau, dv, dx
