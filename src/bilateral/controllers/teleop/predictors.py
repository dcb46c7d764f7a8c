"""Predictive delay compensation on the master: Smith predictor, CDOB, model-mediated teleoperation.

Three schemes beside the thesis's network DOB (issue 25, item 4), each on the
position-position coupling of :mod:`.pp` (the slave's law is ``pp``'s: it tracks
the master's position as received, ``D_f`` late). They differ in what the master
feels. With ``x_m, v_m`` the master's own measurement, ``x_rx, v_rx`` the slave's as
received (``D_b`` late) and ``x̂, v̂`` a local model of the slave loop driven by the
master's own, undelayed ``x_m, v_m`` (:func:`predictor_step`)::

    smith: x_fb = x̂[k] + (x_rx[k] - x̂[k - N̂])                       (Smith 1957)
    cdob:  x_fb = x_rx[k] + c[k],  c[k] = a c[k-1] + (1 - a)(x̂[k] - x_rx[k])
                                                   (Natori et al. 2010, output form)
    both:  f_m = K_p (x_fb - x_m) + K_d (v_fb - v_m) - B_m v_m        (v alike)
    mmt:   f_m = -F̂(x_m, v_m) - B_m v_m,  F̂ = K̂ p + D̂ v_m if p = x_m - x_w > 0
           and F̂ > 0, else 0; (K̂, D̂) by least squares from the slave's (x, v, f_e)
                                                   (Mitra & Niemeyer 2008)

``N̂`` is the assumed round trip in samples (``controller.predictor_delay_scale``
times the channels' constant delays), ``a = exp(-g_c T)`` the CDOB's low-pass.

The model of the slave loop: the slave's nominal mass ``M_n`` with its known viscous
friction ``B̂`` under the ``pp`` slave force ``f̂ = K_p (x_m - x̂) + K_d (v_m - v̂) -
B_s v̂`` held over the sample, advanced as the simulator's physics advances a
frictionless motor (``n`` symplectic-Euler sub-steps of ``dt = T/n``, composed into
one exact linear map ``(x̂, v̂) <- Φ (x̂, v̂) + Γ f̂``, :func:`model_map`). With an
exact model (``M_n``, ``B̂``, ``K_n`` true, no Coulomb friction, ideal sensing) and
``N̂ = D_f + D_b``: ``x_s[k] = x̂[k - D_f]``, so ``x_rx[k] = x̂[k - N̂]`` and the
Smith predictor's master sees ``x_fb = x̂[k]``, the delay-free loop's slave
(``tests/test_predictors.py``).

Where each loses (``docs/predictors.md``): the Smith predictor needs the model and
the delay; its correction carries every mismatch (the contact) ``D`` late, plus a
second, ``N̂``-late copy when ``N̂ != D``. The CDOB needs no delay (``N̂`` is unused),
but below its cut-off it replaces the slave's measured position by the model's: the
contact's steady position error is not felt (a rigid wall reads as free space at
low frequency). MMT's master loop contains no delay at all (with a frozen model the
loop is stable for every delay), but the operator feels the estimate: nothing before
the first contact has been estimated, the estimate's error after, and never the
slave's dynamics or a drift between master and slave.

References
----------
O. J. M. Smith, "Closer control of loops with dead time", Chem. Eng. Prog. 53(5), 1957;
K. Natori, T. Tsuji, K. Ohnishi, A. Hace, K. Jezernik, "Time-delay compensation by
communication disturbance observer for bilateral teleoperation under time-varying delay",
IEEE TIE 57(3), 1050-1062, 2010; K. Natori, K. Ohnishi, IEEE TIE 55(5), 2008 (the CDOB's
design); P. Mitra, G. Niemeyer, "Model-mediated telemanipulation", IJRR 27(2), 253-262,
2008; L. Ljung, System Identification, 2nd ed. 1999, §11.2 (the RLS of
:mod:`bilateral.controllers.environment_estimation`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ...layout import declare
from ..environment_estimation import rls2_step
from .pp import pp_master_force, pp_slave, pp_slave_force
from .scheme import (
    P_CDOB_POLE,
    P_DAMP_M,
    P_DAMP_S,
    P_KD,
    P_KP,
    P_MMT_MU,
    P_MMT_POLE,
    P_MMT_WALL,
    P_MODEL_GV,
    P_MODEL_GX,
    P_MODEL_VV,
    P_MODEL_XV,
    P_PRED_DELAY,
    Scheme,
)

# the master's rows (the world's "predictor" band; the master laws' ``st``): the slave model
# (x_hat, v_hat: at k + 1 once advanced), its output at k and N̂ samples back (filled by
# predictor_step each sample), its initial position (what the line holds before N̂ samples
# have passed), the CDOB's filtered corrections, the sequence number of the slave's packet
# held now and of the last one the MMT estimator used, the estimator (K̂, D̂, its covariance,
# its low-passed regressors)
STATE = declare("predictor state", "x_hat", "v_hat", "x_now", "v_now", "x_del", "v_del", "x_hat0",
                "c_x", "c_v", "seq_now", "seq_seen", "k_hat", "d_hat", "p11", "p12", "p22", "f_p",
                "f_v")
(S_X_HAT, S_V_HAT, S_X_NOW, S_V_NOW, S_X_DEL, S_V_DEL, S_X_HAT0, S_C_X, S_C_V, S_SEQ_NOW,
 S_SEQ_SEEN, S_K_HAT, S_D_HAT, S_P11, S_P12, S_P22, S_F_P, S_F_V) = STATE.offsets
# the rows of the estimator (MMT's model; frozen, not state, in the linear analysis)
ESTIMATOR_ROWS = (S_K_HAT, S_D_HAT, S_P11, S_P12, S_P22, S_F_P, S_F_V, S_SEQ_SEEN)
# what the delay line carries per sample: x̂, v̂
N_LINE = 2


def model_map(mass_kg: float, viscous_n_s_per_m: float, period_s: float,
              substeps: int) -> tuple[float, float, float, float]:
    """``(Φ_xv, Φ_vv, Γ_x, Γ_v)`` of one sample of the model, ``Φ_xx = 1``, ``Φ_vx = 0``.

    Notes
    -----
    A sub-step of the simulator's motor (``plants/motor.py: motor_substep``, no Coulomb
    friction, outside the stick band) is ``v' = a v + c f``, ``x' = x + dt v'`` with
    ``a = 1 - dt B/M``, ``c = dt/M``; the sample is the product of ``n`` of them.
    """
    dt = period_s / substeps
    a, c = 1.0 - dt * viscous_n_s_per_m / mass_kg, dt / mass_kg
    step = np.array([[1.0, dt * a, dt * c], [0.0, a, c], [0.0, 0.0, 1.0]])
    total = np.linalg.matrix_power(step, substeps)
    return float(total[0, 1]), float(total[1, 1]), float(total[0, 2]), float(total[1, 2])


@njit(inline="always", cache=True)
def predictor_step(r, row0, k, p, c, s, st, i, x_m, v_m, seq, x_rx, v_rx, f_rx):
    """The model of the slave loop over sample ``k``, its output ``N̂`` samples back, and MMT's
    wall model on the slave's newest packet.

    Once per element and sample, before the master's law (every law of the world runs
    for every element, so the models must not be advanced inside one: two laws, MMT's and
    the coupled structure's, read the same wall model):

    1. ``x_now, v_now = x̂[k], v̂[k]``; written to slot ``k mod L`` of the ring rows
       ``row0, row0 + 1`` (the world sizes the ring so that ``L > N̂``);
    2. ``x_del, v_del`` = slot ``(k - N̂) mod L``: ``x̂[k - N̂]`` (the model's initial
       position, at rest, while ``k < N̂``);
    3. ``f̂ = K_p (x_m - x̂) + K_d (v_m - v̂) - B_s v̂`` (the ``pp`` slave law on the master's
       undelayed ``x_m, v_m``), then ``x̂ <- x̂ + Φ_xv v̂ + Γ_x f̂``, ``v̂ <- Φ_vv v̂ + Γ_v f̂``
       (:func:`model_map`);
    4. ``seq_now``: the sequence number of the slave's packet held now (MMT's newness);
    5. the wall model ``(K̂, D̂)`` updated by that packet ``(x_rx, v_rx, f_rx)`` if it is new
       (:func:`mmt_estimate`).
    """
    x_hat, v_hat = s[st + S_X_HAT, i], s[st + S_V_HAT, i]
    s[st + S_X_NOW, i], s[st + S_V_NOW, i] = x_hat, v_hat
    length = r.shape[1]
    slot = k % length
    r[row0, slot, i] = x_hat
    r[row0 + 1, slot, i] = v_hat
    back = k - int(p[c + P_PRED_DELAY, i])
    old = back % length
    ready = back >= 0
    s[st + S_X_DEL, i] = r[row0, old, i] if ready else s[st + S_X_HAT0, i]
    s[st + S_V_DEL, i] = r[row0 + 1, old, i] if ready else 0.0
    f_hat = pp_slave_force(p[c + P_KP, i], p[c + P_KD, i], p[c + P_DAMP_S, i], x_hat, v_hat, x_m, v_m)
    s[st + S_X_HAT, i] = x_hat + p[c + P_MODEL_XV, i] * v_hat + p[c + P_MODEL_GX, i] * f_hat
    s[st + S_V_HAT, i] = p[c + P_MODEL_VV, i] * v_hat + p[c + P_MODEL_GV, i] * f_hat
    s[st + S_SEQ_NOW, i] = seq
    mmt_estimate(p, c, s, i, st, x_rx, v_rx, f_rx)


@njit(inline="always", cache=True)
def mmt_estimate(p, c, s, i, st, x_rx, v_rx, f_rx):
    """MMT's wall model updated by RLS on the slave's packet held now, once per packet.

    A newly arrived packet ``(x_s, v_s, f_e)`` (its sequence number ``seq_now`` not yet
    seen), in contact (``p = x_s - x_w > 0``), updates ``θ = (K̂, D̂)`` on
    ``f_e = K p + D ṗ`` with the regressors low-passed as the slave's RFOB low-passes
    ``f_e`` (``environment_estimation``'s ``'rls'``); an old packet changes nothing.
    """
    wall = p[c + P_MMT_WALL, i]
    new = s[st + S_SEQ_NOW, i] != s[st + S_SEQ_SEEN, i]
    s[st + S_SEQ_SEEN, i] = s[st + S_SEQ_NOW, i]
    depth_rx = x_rx - wall
    touching = depth_rx > 0.0
    pole = p[c + P_MMT_POLE, i]
    f_p = pole * s[st + S_F_P, i] + (1.0 - pole) * (depth_rx if touching else 0.0)
    f_v = pole * s[st + S_F_V, i] + (1.0 - pole) * (v_rx if touching else 0.0)
    s[st + S_F_P, i] = f_p if new else s[st + S_F_P, i]
    s[st + S_F_V, i] = f_v if new else s[st + S_F_V, i]
    k_hat, d_hat, p11, p12, p22 = rls2_step(s[st + S_K_HAT, i], s[st + S_D_HAT, i], s[st + S_P11, i],
                                            s[st + S_P12, i], s[st + S_P22, i], f_p, f_v, f_rx,
                                            p[c + P_MMT_MU, i], new & touching)
    s[st + S_K_HAT, i], s[st + S_D_HAT, i] = k_hat, d_hat
    s[st + S_P11, i], s[st + S_P12, i], s[st + S_P22, i] = p11, p12, p22


@njit(inline="always", cache=True)
def smith_master(p, c, s, i, st, x, v, f_own, x_rx, v_rx, a_rx, f_rx, w_rx, friction_rx):
    """The Smith predictor's master: ``pp``'s force on ``x̂[k] + (x_rx - x̂[k - N̂])``."""
    x_fb = s[st + S_X_NOW, i] + (x_rx - s[st + S_X_DEL, i])
    v_fb = s[st + S_V_NOW, i] + (v_rx - s[st + S_V_DEL, i])
    return pp_master_force(p[c + P_KP, i], p[c + P_KD, i], p[c + P_DAMP_M, i], x, v, x_fb, v_fb), 0.0


@njit(inline="always", cache=True)
def cdob_master(p, c, s, i, st, x, v, f_own, x_rx, v_rx, a_rx, f_rx, w_rx, friction_rx):
    """The CDOB's master: ``pp``'s force on ``x_rx + LPF(x̂ - x_rx)`` (no delay model)."""
    a = p[c + P_CDOB_POLE, i]
    c_x = a * s[st + S_C_X, i] + (1.0 - a) * (s[st + S_X_NOW, i] - x_rx)
    c_v = a * s[st + S_C_V, i] + (1.0 - a) * (s[st + S_V_NOW, i] - v_rx)
    s[st + S_C_X, i] = c_x
    s[st + S_C_V, i] = c_v
    return pp_master_force(p[c + P_KP, i], p[c + P_KD, i], p[c + P_DAMP_M, i], x, v, x_rx + c_x,
                           v_rx + c_v), 0.0


@njit(inline="always", cache=True)
def mmt_master(p, c, s, i, st, x, v, f_own, x_rx, v_rx, a_rx, f_rx, w_rx, friction_rx):
    """MMT's master: the local wall model's force at its own ``x_m, v_m``, push only.

    ``f_m = -F̂ - B_m v_m``, ``F̂ = K̂ (x_m - x_w) + D̂ v_m`` inside the model's wall where
    positive, else 0; ``(K̂, D̂)`` as :func:`mmt_estimate` left them this sample (in
    :func:`predictor_step`, before the laws).
    """
    wall = p[c + P_MMT_WALL, i]
    k_hat, d_hat = s[st + S_K_HAT, i], s[st + S_D_HAT, i]
    depth = x - wall
    inside = depth > 0.0
    f_model = k_hat * (depth if inside else 0.0) + d_hat * v
    f_model = f_model if inside & (f_model > 0.0) else 0.0
    return -f_model - p[c + P_DAMP_M, i] * v, 0.0


@njit(inline="always", cache=True)
def coupled_master(p, c, s, i, st, x, v, f_own, x_rx, v_rx, a_rx, f_rx, w_rx, friction_rx):
    """The coupled structure's master: MMT's (:func:`mmt_master`), and ``K̂`` sent as its wave."""
    f, _ = mmt_master(p, c, s, i, st, x, v, f_own, x_rx, v_rx, a_rx, f_rx, w_rx, friction_rx)
    return f, s[st + S_K_HAT, i]


@njit(inline="always", cache=True)
def coupled_slave(p, c, s, i, st, x, v, f_own, x_rx, v_rx, a_rx, f_rx, w_rx, friction_rx):
    """The coupled structure's slave: ``pp``'s tracking plus the model's contact force.

    ``f_s = K_p (x_m,d - x_s) + K_d (v_m,d - v_s) - B_s v_s + K̂_d max(0, x_s - x_w)``, with
    ``K̂_d`` the master's estimate as received (its wave row, unfiltered): the slave pushes
    what the model says the wall pushes back, so in contact it tracks the master as in free
    motion, and the wall's force is the one the master renders.
    """
    f = pp_slave_force(p[c + P_KP, i], p[c + P_KD, i], p[c + P_DAMP_S, i], x, v, x_rx, v_rx)
    depth = x - p[c + P_MMT_WALL, i]
    return f + w_rx * (depth if depth > 0.0 else 0.0), 0.0


_PP_FIELDS = ("position_gain_n_per_m", "velocity_gain_n_s_per_m", "master_damping_n_s_per_m",
              "slave_damping_n_s_per_m")
_PP_LABELS = (("position_gain_n_per_m", "K_p"), ("velocity_gain_n_s_per_m", "K_d"),
              ("master_damping_n_s_per_m", "B_m"), ("slave_damping_n_s_per_m", "B_s"))

# the schemes' records (collected in params.RECORDS)
SMITH = Scheme(
    name="smith", title="Smith predictor on position-position", linear=True,
    fields=(*_PP_FIELDS, "predictor_delay_scale"),
    gain_labels=(*_PP_LABELS, ("predictor_delay_scale", "assumed delay / true")),
    master=smith_master, slave=pp_slave)
CDOB = Scheme(
    name="cdob", title="communication disturbance observer on position-position", linear=True,
    fields=(*_PP_FIELDS, "cdob_cutoff_rad_s"),
    gain_labels=(*_PP_LABELS, ("cdob_cutoff_rad_s", "g_c")),
    master=cdob_master, slave=pp_slave)
MMT = Scheme(
    name="mmt", title="model-mediated teleoperation (RLS wall model)", linear=True,
    fields=(*_PP_FIELDS, "mmt_forgetting", "mmt_initial_stiffness_n_per_m",
            "mmt_initial_damping_n_s_per_m", "mmt_prior_std_stiffness_n_per_m",
            "mmt_prior_std_damping_n_s_per_m"),
    gain_labels=(("position_gain_n_per_m", "K_p"), ("velocity_gain_n_s_per_m", "K_d"),
                 ("master_damping_n_s_per_m", "B_m"), ("mmt_forgetting", "mu"),
                 ("mmt_initial_stiffness_n_per_m", "K(0)")),
    master=mmt_master, slave=pp_slave)
COUPLED = Scheme(
    name="coupled", title="one estimated wall in the master's force and the slave's compensation",
    linear=True, fields=MMT.fields, gain_labels=MMT.gain_labels,
    master=coupled_master, slave=coupled_slave)
SCHEMES = (SMITH, CDOB, MMT, COUPLED)
NAMES = tuple(r.name for r in SCHEMES)


def initial_state(S: np.ndarray, st: int, x_slave_m: np.ndarray, controllers) -> None:
    """The predictors' rows of ``S`` at rest: the model at the slave's initial position, the
    wall model at its prior (``controllers``: each element's ``TeleopParams``)."""
    S[st + S_X_HAT] = S[st + S_X_HAT0] = S[st + S_X_NOW] = S[st + S_X_DEL] = x_slave_m
    S[st + S_SEQ_NOW] = S[st + S_SEQ_SEEN] = -1.0
    S[st + S_K_HAT] = [c.mmt_initial_stiffness_n_per_m for c in controllers]
    S[st + S_D_HAT] = [c.mmt_initial_damping_n_s_per_m for c in controllers]
    S[st + S_P11] = [c.mmt_prior_std_stiffness_n_per_m ** 2 for c in controllers]
    S[st + S_P22] = [c.mmt_prior_std_damping_n_s_per_m ** 2 for c in controllers]
