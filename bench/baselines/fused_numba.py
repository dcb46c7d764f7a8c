"""The bilateral loop hand-fused into single numba functions: the practical speed limit.

Everything the engine spreads over small inlined kernels (devices, observers,
controller, motor, wall, hand) is written out by hand in one loop body, every
parameter is a local scalar and every state a local variable, so the compiler
keeps the whole loop in registers. Same sample order and same expressions (in
the same operation order) as the engine, hence bit-for-bit the same result.

Three entry points:

* :func:`run_single` — one run, serial.
* :func:`run_batch_elements` — a batch, ``prange`` over elements, each element
  the serial loop above (scalar code, state in registers).
* :func:`run_batch_inner` — a batch, ``prange`` over chunks of elements, the
  batch innermost in every phase (the compiler vectorises across elements).

Parameters travel as one flat array ``P`` of shape ``(N_FLAT, B)`` whose rows
are given by the ``F_*`` constants (built by :func:`pack`); recorded signals go
to ``out`` of shape ``(len(SIGNALS), T_rec, B)``, in the engine's signal order.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .common import LoopConstants, initial_device_state

# -- flat parameter layout (one row per scalar) -------------------------------------------------
(F_PERIOD, F_NSUB, F_X0_M, F_X0_S, F_XLIM, F_VLIM,
 F_MM_INV, F_MM_K, F_MM_B, F_MM_FC, F_MM_FS, F_MM_VST, F_MM_G,
 F_MS_INV, F_MS_K, F_MS_B, F_MS_FC, F_MS_FS, F_MS_VST, F_MS_G,
 F_KN, F_MN, F_VPOLE, F_VGAIN, F_EXACT, F_DPOLE, F_RPOLE, F_KB, F_KFC, F_KCV, F_KG, F_RES,
 F_IMAX_M, F_IMAX_S,
 F_K1, F_K2, F_K3, F_ALPHA, F_BETA,
 F_HM, F_HK, F_HD, F_WX, F_WK, F_WD, F_XE0_M, F_XE0_S) = range(47)
N_FLAT = 47

# the engine's recorded signals, same order (out[r] holds SIGNALS[r])
SIGNALS = (
    "x_m", "x_s", "v_m", "v_s",
    "x_m_enc", "x_s_enc", "v_m_hat", "v_s_hat",
    "f_m_hat", "f_s_hat", "d_m_hat", "d_s_hat",
    "i_m", "i_s", "a_m_ref", "a_s_ref",
    "f_op", "f_env", "x_int",
)


def pack(c: LoopConstants) -> np.ndarray:
    """Flat parameter column of shape ``(N_FLAT,)``.

    Both devices share the estimator settings (the engine packs identical
    estimators for master and slave); only their current limits differ.
    """
    if c.dev_m._replace(max_current=0.0) != c.dev_s._replace(max_current=0.0):
        raise ValueError("the fused loop assumes identical estimators on master and slave")
    d = c.dev_m
    p = np.zeros(N_FLAT)
    p[F_PERIOD], p[F_NSUB], p[F_X0_M], p[F_X0_S] = c.period, c.n_sub, c.x0_m, c.x0_s
    p[F_XLIM], p[F_VLIM] = c.x_limit, c.v_limit
    p[F_MM_INV:F_MM_G + 1] = c.master
    p[F_MS_INV:F_MS_G + 1] = c.slave
    p[F_KN], p[F_MN], p[F_VPOLE], p[F_VGAIN], p[F_EXACT] = d.kn, d.mn, d.vel_pole, d.vel_gain, \
        d.exact_velocity
    p[F_DPOLE], p[F_RPOLE], p[F_KB], p[F_KFC], p[F_KCV], p[F_KG], p[F_RES] = (
        d.dob_pole, d.rfob_pole, d.known_viscous, d.known_coulomb, d.coulomb_velocity,
        d.known_gravity, d.resolution)
    p[F_IMAX_M], p[F_IMAX_S] = c.dev_m.max_current, c.dev_s.max_current
    p[F_K1:F_BETA + 1] = c.ctrl
    p[F_HM], p[F_HK], p[F_HD] = c.hand_mass, c.hand_stiffness, c.hand_damping
    p[F_WX], p[F_WK], p[F_WD] = c.wall_position, c.wall_stiffness, c.wall_damping
    p[F_XE0_M] = initial_device_state(c.x0_m, d.resolution)[0]
    p[F_XE0_S] = initial_device_state(c.x0_s, d.resolution)[0]
    return p


def pack_batch(c: LoopConstants, batch: int) -> np.ndarray:
    """``(N_FLAT, batch)`` copies of one column (every element of the benchmark batch is equal)."""
    return np.ascontiguousarray(np.repeat(pack(c)[:, None], batch, axis=1))


@njit(inline="always", cache=True)
def _run_element(P, b, intent_x, intent_v, row, n, record_every, out):
    """The whole horizon of batch element ``b``; returns the failing sample or -1."""
    # -- every parameter as a local scalar
    period = P[F_PERIOD, b]
    n_sub = int(P[F_NSUB, b])
    dt = period / n_sub
    x_lim = P[F_XLIM, b]
    v_lim = P[F_VLIM, b]
    mm_inv, mm_k, mm_b = P[F_MM_INV, b], P[F_MM_K, b], P[F_MM_B, b]
    mm_fc, mm_fs, mm_vst, mm_g = P[F_MM_FC, b], P[F_MM_FS, b], P[F_MM_VST, b], P[F_MM_G, b]
    ms_inv, ms_k, ms_b = P[F_MS_INV, b], P[F_MS_K, b], P[F_MS_B, b]
    ms_fc, ms_fs, ms_vst, ms_g = P[F_MS_FC, b], P[F_MS_FS, b], P[F_MS_VST, b], P[F_MS_G, b]
    kn, mn, vpole, vgain = P[F_KN, b], P[F_MN, b], P[F_VPOLE, b], P[F_VGAIN, b]
    exact = P[F_EXACT, b] > 0.5
    dpole, rpole = P[F_DPOLE, b], P[F_RPOLE, b]
    kb, kfc, kcv, kg, res = P[F_KB, b], P[F_KFC, b], P[F_KCV, b], P[F_KG, b], P[F_RES, b]
    imax_m, imax_s = P[F_IMAX_M, b], P[F_IMAX_S, b]
    k1, k2, k3, alpha, beta = P[F_K1, b], P[F_K2, b], P[F_K3, b], P[F_ALPHA, b], P[F_BETA, b]
    hm, hk, hd = P[F_HM, b], P[F_HK, b], P[F_HD, b]
    wx, wk, wd = P[F_WX, b], P[F_WK, b], P[F_WD, b]
    # -- state as local variables
    x_m = P[F_X0_M, b]
    x_s = P[F_X0_S, b]
    v_m = 0.0
    v_s = 0.0
    xp_m = P[F_XE0_M, b]
    xp_s = P[F_XE0_S, b]
    vpd_m = vpd_s = vp_m = vp_s = 0.0
    tau_m = tau_s = f_m = f_s = i_m = i_s = 0.0
    for k in range(n):
        x_int0 = intent_x[row, k]
        v_int = intent_v[row, k]
        # -- master sensing: encoder, pseudo-derivative, DOB, RFOB
        xe_m = res * math.floor(x_m / res + 0.5) if res > 0.0 else x_m
        vpd_m = vpole * vpd_m + vgain * (xe_m - xp_m)
        vh_m = v_m if exact else vpd_m
        d_raw = kn * i_m - mn * (vh_m - vp_m) / period
        tau_m = dpole * tau_m + (1.0 - dpole) * d_raw
        known = kb * vh_m + kfc * min(max(vh_m / kcv, -1.0), 1.0)
        f_raw = kn * i_m - mn * (vh_m - vp_m) / period - (known + kg)
        f_m = rpole * f_m + (1.0 - rpole) * f_raw
        xp_m = xe_m
        vp_m = vh_m
        # -- slave sensing
        xe_s = res * math.floor(x_s / res + 0.5) if res > 0.0 else x_s
        vpd_s = vpole * vpd_s + vgain * (xe_s - xp_s)
        vh_s = v_s if exact else vpd_s
        d_raw = kn * i_s - mn * (vh_s - vp_s) / period
        tau_s = dpole * tau_s + (1.0 - dpole) * d_raw
        known = kb * vh_s + kfc * min(max(vh_s / kcv, -1.0), 1.0)
        f_raw = kn * i_s - mn * (vh_s - vp_s) / period - (known + kg)
        f_s = rpole * f_s + (1.0 - rpole) * f_raw
        xp_s = xe_s
        vp_s = vh_s
        # -- controller (Table 2.1, eq 22)
        a_dif = k1 * (xe_m - alpha * xe_s) + k2 * (vh_m - alpha * vh_s)
        a_com = k3 * (f_m + beta * f_s)
        total = alpha + beta
        a_m = (beta * a_dif + alpha * a_com) / total
        a_s = (a_com - a_dif) / total
        # -- actuation: DOB compensation, saturation
        i_m = min(max((mn * a_m + tau_m) / kn, -imax_m), imax_m)
        i_s = min(max((mn * a_s + tau_s) / kn, -imax_s), imax_s)
        # -- record the signals at t_k
        rec = k % record_every == 0
        kr = k // record_every
        if rec:
            out[0, kr, b] = x_m
            out[1, kr, b] = x_s
            out[2, kr, b] = v_m
            out[3, kr, b] = v_s
            out[4, kr, b] = xe_m
            out[5, kr, b] = xe_s
            out[6, kr, b] = vh_m
            out[7, kr, b] = vh_s
            out[8, kr, b] = f_m
            out[9, kr, b] = f_s
            out[10, kr, b] = tau_m
            out[11, kr, b] = tau_s
            out[12, kr, b] = i_m
            out[13, kr, b] = i_s
            out[14, kr, b] = a_m
            out[15, kr, b] = a_s
            out[18, kr, b] = x_int0
        # -- physics: n_sub semi-implicit Euler sub-steps, currents held
        f_op_sum = 0.0
        f_env_sum = 0.0
        for j in range(n_sub):
            # hand + master
            f_spring = hk * (x_int0 + v_int * (j * dt) - x_m) + hd * (v_int - v_m)
            drive = mm_k * i_m + f_spring - mm_g
            slow = abs(v_m) < mm_vst
            stuck = slow & (abs(drive) <= mm_fs)
            sign = 1.0 if (drive if slow else v_m) > 0.0 else -1.0
            kin = (abs(drive) if abs(drive) < mm_fc else mm_fc) if slow else mm_fc
            acc = (drive - (kin * sign + (0.0 if slow else mm_b * v_m))) * mm_inv
            acc = 0.0 if stuck else acc
            nv = v_m + acc * dt
            nv = 0.0 if (stuck | ((nv * v_m < 0.0) & (abs(drive) <= mm_fc))) else nv
            x_m = x_m + nv * dt
            v_m = nv
            f_op_sum += f_spring - hm * acc
            # wall + slave
            pen = x_s - wx
            f_env = wk * pen + wd * v_s
            f_env = f_env if (pen > 0.0) & (f_env > 0.0) else 0.0
            drive = ms_k * i_s + -f_env - ms_g
            slow = abs(v_s) < ms_vst
            stuck = slow & (abs(drive) <= ms_fs)
            sign = 1.0 if (drive if slow else v_s) > 0.0 else -1.0
            kin = (abs(drive) if abs(drive) < ms_fc else ms_fc) if slow else ms_fc
            acc = (drive - (kin * sign + (0.0 if slow else ms_b * v_s))) * ms_inv
            acc = 0.0 if stuck else acc
            nv = v_s + acc * dt
            nv = 0.0 if (stuck | ((nv * v_s < 0.0) & (abs(drive) <= ms_fc))) else nv
            x_s = x_s + nv * dt
            v_s = nv
            f_env_sum += f_env
        if rec:
            out[16, kr, b] = f_op_sum / n_sub
            out[17, kr, b] = f_env_sum / n_sub
        # -- health: runaway of a true state or a non-finite estimate
        if not ((abs(x_m) <= x_lim) & (abs(x_s) <= x_lim) & (abs(v_m) <= v_lim)
                & (abs(v_s) <= v_lim) & math.isfinite(tau_m + tau_s + f_m + f_s)):
            return k
    return -1


@njit(cache=True)
def run_single(P, intent_x, intent_v, record_every, out):
    """One run (column 0 of ``P``); returns the failing sample or -1."""
    return _run_element(P, 0, intent_x, intent_v, 0, intent_x.shape[1], record_every, out)


@njit(parallel=True, cache=True)
def run_batch_elements(P, intent_x, intent_v, intent_row, record_every, out, fail_step):
    """A batch, one element per ``prange`` iteration (scalar code, state in registers)."""
    n = intent_x.shape[1]
    for b in prange(P.shape[1]):
        fail_step[b] = _run_element(P, b, intent_x, intent_v, intent_row[b], n, record_every, out)


# -- batch innermost ------------------------------------------------------------------------------
# Width of one chunk, a compile-time constant so that every row of the chunk's flat
# arrays sits at a constant offset from one base pointer. Why: with 2-D arrays
# (row stride known only at run time) LLVM needs a run-time overlap check for every
# pair of rows it loads and stores, gives up above its check budget and emits scalar
# code; with constant offsets it proves the rows disjoint and vectorises (measured
# here: about 3x faster physics).
W = 32

# rows of a chunk's flat state array ``s`` (row r of element i is s[r * W + i])
(R_XM, R_VM, R_XS, R_VS, R_XPM, R_XPS, R_VPDM, R_VPDS, R_VPM, R_VPS,
 R_TAUM, R_TAUS, R_FM, R_FS, R_IM, R_IS, R_AM, R_AS, R_FOP, R_FENV, R_XINT, R_VINT) = range(22)
N_ROWS = 22


@njit(parallel=True, cache=True)
def run_batch_inner(P, intent_x, intent_v, intent_row, record_every, out, fail_step):
    """A batch, batch innermost in every phase so the compiler vectorises across elements.

    Each ``prange`` iteration owns a chunk of ``W`` elements, with private flat
    copies of its parameters (``p``) and state (``s``); a last, partial chunk is
    padded with copies of its last element, whose results are not stored.
    Branches are written as selects so the loop bodies are straight-line code.
    """
    batch = P.shape[1]
    n = intent_x.shape[1]
    n_chunks = (batch + W - 1) // W
    for c in prange(n_chunks):
        lo = c * W
        w = min(batch, lo + W) - lo
        p = np.empty(N_FLAT * W)
        s = np.zeros(N_ROWS * W)
        for r in range(N_FLAT):
            for i in range(W):
                p[r * W + i] = P[r, lo + min(i, w - 1)]
        for i in range(W):
            s[R_XM * W + i] = p[F_X0_M * W + i]
            s[R_XS * W + i] = p[F_X0_S * W + i]
            s[R_XPM * W + i] = p[F_XE0_M * W + i]
            s[R_XPS * W + i] = p[F_XE0_S * W + i]
        for i in range(w):
            fail_step[lo + i] = -1
        # structural (equal across the batch, as in the engine): hoisted out of the loops
        n_sub = int(P[F_NSUB, lo])
        dt = P[F_PERIOD, lo] / n_sub
        for k in range(n):
            for i in range(W):
                row = intent_row[lo + min(i, w - 1)]
                s[R_XINT * W + i] = intent_x[row, k]
                s[R_VINT * W + i] = intent_v[row, k]
            # -- sensing, control, actuation (min/max written as selects: they vectorise)
            for i in range(W):
                period = p[F_PERIOD * W + i]
                kn = p[F_KN * W + i]
                mn = p[F_MN * W + i]
                res = p[F_RES * W + i]
                exact = p[F_EXACT * W + i] > 0.5
                vpole = p[F_VPOLE * W + i]
                vgain = p[F_VGAIN * W + i]
                dpole = p[F_DPOLE * W + i]
                rpole = p[F_RPOLE * W + i]
                kb = p[F_KB * W + i]
                kfc = p[F_KFC * W + i]
                kcv = p[F_KCV * W + i]
                kg = p[F_KG * W + i]
                # master
                x = s[R_XM * W + i]
                xe_m = res * math.floor(x / res + 0.5) if res > 0.0 else x
                vpd = vpole * s[R_VPDM * W + i] + vgain * (xe_m - s[R_XPM * W + i])
                vh_m = s[R_VM * W + i] if exact else vpd
                dv = vh_m - s[R_VPM * W + i]
                i_prev = s[R_IM * W + i]
                tau_m = dpole * s[R_TAUM * W + i] + (1.0 - dpole) * (kn * i_prev - mn * dv / period)
                ratio = vh_m / kcv
                ratio = -1.0 if ratio < -1.0 else ratio
                ratio = 1.0 if ratio > 1.0 else ratio
                known = kb * vh_m + kfc * ratio
                f_m = rpole * s[R_FM * W + i] + (1.0 - rpole) * (
                    kn * i_prev - mn * dv / period - (known + kg))
                s[R_XPM * W + i] = xe_m
                s[R_VPDM * W + i] = vpd
                s[R_VPM * W + i] = vh_m
                s[R_TAUM * W + i] = tau_m
                s[R_FM * W + i] = f_m
                # slave
                x = s[R_XS * W + i]
                xe_s = res * math.floor(x / res + 0.5) if res > 0.0 else x
                vpd = vpole * s[R_VPDS * W + i] + vgain * (xe_s - s[R_XPS * W + i])
                vh_s = s[R_VS * W + i] if exact else vpd
                dv = vh_s - s[R_VPS * W + i]
                i_prev = s[R_IS * W + i]
                tau_s = dpole * s[R_TAUS * W + i] + (1.0 - dpole) * (kn * i_prev - mn * dv / period)
                ratio = vh_s / kcv
                ratio = -1.0 if ratio < -1.0 else ratio
                ratio = 1.0 if ratio > 1.0 else ratio
                known = kb * vh_s + kfc * ratio
                f_s = rpole * s[R_FS * W + i] + (1.0 - rpole) * (
                    kn * i_prev - mn * dv / period - (known + kg))
                s[R_XPS * W + i] = xe_s
                s[R_VPDS * W + i] = vpd
                s[R_VPS * W + i] = vh_s
                s[R_TAUS * W + i] = tau_s
                s[R_FS * W + i] = f_s
                # controller, actuation
                alpha = p[F_ALPHA * W + i]
                beta = p[F_BETA * W + i]
                a_dif = p[F_K1 * W + i] * (xe_m - alpha * xe_s) + p[F_K2 * W + i] * (
                    vh_m - alpha * vh_s)
                a_com = p[F_K3 * W + i] * (f_m + beta * f_s)
                total = alpha + beta
                a_m = (beta * a_dif + alpha * a_com) / total
                a_s = (a_com - a_dif) / total
                imax = p[F_IMAX_M * W + i]
                cur = (mn * a_m + tau_m) / kn
                cur = -imax if cur < -imax else cur
                s[R_IM * W + i] = imax if cur > imax else cur
                imax = p[F_IMAX_S * W + i]
                cur = (mn * a_s + tau_s) / kn
                cur = -imax if cur < -imax else cur
                s[R_IS * W + i] = imax if cur > imax else cur
                s[R_AM * W + i] = a_m
                s[R_AS * W + i] = a_s
                s[R_FOP * W + i] = 0.0
                s[R_FENV * W + i] = 0.0
            # -- record the signals at t_k
            rec = k % record_every == 0
            kr = k // record_every
            if rec:
                for i in range(w):
                    b = lo + i
                    out[0, kr, b] = s[R_XM * W + i]
                    out[1, kr, b] = s[R_XS * W + i]
                    out[2, kr, b] = s[R_VM * W + i]
                    out[3, kr, b] = s[R_VS * W + i]
                    out[4, kr, b] = s[R_XPM * W + i]
                    out[5, kr, b] = s[R_XPS * W + i]
                    out[6, kr, b] = s[R_VPM * W + i]
                    out[7, kr, b] = s[R_VPS * W + i]
                    out[8, kr, b] = s[R_FM * W + i]
                    out[9, kr, b] = s[R_FS * W + i]
                    out[10, kr, b] = s[R_TAUM * W + i]
                    out[11, kr, b] = s[R_TAUS * W + i]
                    out[12, kr, b] = s[R_IM * W + i]
                    out[13, kr, b] = s[R_IS * W + i]
                    out[14, kr, b] = s[R_AM * W + i]
                    out[15, kr, b] = s[R_AS * W + i]
                    out[18, kr, b] = s[R_XINT * W + i]
            # -- physics, currents held
            for j in range(n_sub):
                for i in range(W):
                    x_m = s[R_XM * W + i]
                    v_m = s[R_VM * W + i]
                    v_int = s[R_VINT * W + i]
                    f_spring = p[F_HK * W + i] * (s[R_XINT * W + i] + v_int * (j * dt) - x_m) \
                        + p[F_HD * W + i] * (v_int - v_m)
                    drive = p[F_MM_K * W + i] * s[R_IM * W + i] + f_spring - p[F_MM_G * W + i]
                    slow = abs(v_m) < p[F_MM_VST * W + i]
                    stuck = slow & (abs(drive) <= p[F_MM_FS * W + i])
                    sign = 1.0 if (drive if slow else v_m) > 0.0 else -1.0
                    fc = p[F_MM_FC * W + i]
                    # breaking away, kinetic friction can at most cancel the drive
                    kin = (abs(drive) if abs(drive) < fc else fc) if slow else fc
                    acc = (drive - (kin * sign + (0.0 if slow else p[F_MM_B * W + i] * v_m))) \
                        * p[F_MM_INV * W + i]
                    acc = 0.0 if stuck else acc
                    nv = v_m + acc * dt
                    nv = 0.0 if (stuck | ((nv * v_m < 0.0) & (abs(drive) <= fc))) else nv
                    s[R_XM * W + i] = x_m + nv * dt
                    s[R_VM * W + i] = nv
                    s[R_FOP * W + i] += f_spring - p[F_HM * W + i] * acc
                    x_s = s[R_XS * W + i]
                    v_s = s[R_VS * W + i]
                    pen = x_s - p[F_WX * W + i]
                    f_env = p[F_WK * W + i] * pen + p[F_WD * W + i] * v_s
                    f_env = f_env if (pen > 0.0) & (f_env > 0.0) else 0.0
                    drive = p[F_MS_K * W + i] * s[R_IS * W + i] + -f_env - p[F_MS_G * W + i]
                    slow = abs(v_s) < p[F_MS_VST * W + i]
                    stuck = slow & (abs(drive) <= p[F_MS_FS * W + i])
                    sign = 1.0 if (drive if slow else v_s) > 0.0 else -1.0
                    fc = p[F_MS_FC * W + i]
                    # breaking away, kinetic friction can at most cancel the drive
                    kin = (abs(drive) if abs(drive) < fc else fc) if slow else fc
                    acc = (drive - (kin * sign + (0.0 if slow else p[F_MS_B * W + i] * v_s))) \
                        * p[F_MS_INV * W + i]
                    acc = 0.0 if stuck else acc
                    nv = v_s + acc * dt
                    nv = 0.0 if (stuck | ((nv * v_s < 0.0) & (abs(drive) <= fc))) else nv
                    s[R_XS * W + i] = x_s + nv * dt
                    s[R_VS * W + i] = nv
                    s[R_FENV * W + i] += f_env
            if rec:
                for i in range(w):
                    out[16, kr, lo + i] = s[R_FOP * W + i] / n_sub
                    out[17, kr, lo + i] = s[R_FENV * W + i] / n_sub
            # -- health: the first violation of each element is reported; the chunk
            # carries on (cheaper than stopping, and the other elements are unaffected)
            for i in range(w):
                ok = ((abs(s[R_XM * W + i]) <= p[F_XLIM * W + i])
                      & (abs(s[R_XS * W + i]) <= p[F_XLIM * W + i])
                      & (abs(s[R_VM * W + i]) <= p[F_VLIM * W + i])
                      & (abs(s[R_VS * W + i]) <= p[F_VLIM * W + i])
                      & math.isfinite(s[R_TAUM * W + i] + s[R_TAUS * W + i]
                                      + s[R_FM * W + i] + s[R_FS * W + i]))
                if (not ok) and fail_step[lo + i] < 0:
                    fail_step[lo + i] = k
