"""The bilateral loop in plain Python: scalar floats, the ``math`` module, no numpy in the loop.

This is the reference "how would one write it by hand in Python" baseline, and
the per-sample functions here are also what the python-control and bdsim
baselines call inside their update functions, so those measure their
framework's overhead on top of the very same arithmetic.

The order of one sample ``k`` is the engine's (``bilateral.worlds.bilateral``)::

    1. intended motion x_int[k], v_int[k]
    2-3. master, then slave: encoder, velocity, DOB, RFOB
    4. controller (Table 2.1)
    5. actuation: DOB compensation and saturation -> currents
    6. record the signals at t_k
    7. n_sub physics sub-steps of hand + master and slave + wall, currents held
    8. health check

and every expression is written in the engine's operation order, so the result
is bit-for-bit the engine's (IEEE double arithmetic is deterministic for a
fixed sequence of operations).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from .common import (
    ControllerConstants,
    DeviceConstants,
    LoopConstants,
    MotorConstants,
    initial_device_state,
    quantise,
)


class DeviceState:
    """Mutable state of one device (see ``common.DEVICE_STATE_FIELDS``)."""

    __slots__ = ("x_prev", "v_pd", "v_prev", "tau_hat", "f_hat", "i_prev")

    def __init__(self, x_prev: float, v_pd: float, v_prev: float, tau_hat: float,
                 f_hat: float, i_prev: float) -> None:
        self.x_prev = x_prev
        self.v_pd = v_pd
        self.v_prev = v_prev
        self.tau_hat = tau_hat
        self.f_hat = f_hat
        self.i_prev = i_prev

    def as_list(self) -> list[float]:
        return [self.x_prev, self.v_pd, self.v_prev, self.tau_hat, self.f_hat, self.i_prev]


def device_sense(c: DeviceConstants, s: DeviceState, x_true: float,
                 v_true: float) -> tuple[float, float, float, float]:
    """Encoder, velocity, DOB and RFOB at the start of a sample; updates ``s``.

    Returns ``(x_enc, v, tau_hat, f_hat)``.
    """
    x_enc = quantise(x_true, c.resolution)
    v_pd = c.vel_pole * s.v_pd + c.vel_gain * (x_enc - s.x_prev)
    v = v_true if c.exact_velocity > 0.5 else v_pd
    # DOB: the disturbance that explains the last sample, low-passed (exact ZOH map)
    d_raw = c.kn * s.i_prev - c.mn * (v - s.v_prev) / c.period
    tau_hat = c.dob_pole * s.tau_hat + (1.0 - c.dob_pole) * d_raw
    # RFOB: the same with the identified friction and gravity removed
    known = c.known_viscous * v + c.known_coulomb * min(max(v / c.coulomb_velocity, -1.0), 1.0)
    f_raw = c.kn * s.i_prev - c.mn * (v - s.v_prev) / c.period - (known + c.known_gravity)
    f_hat = c.rfob_pole * s.f_hat + (1.0 - c.rfob_pole) * f_raw
    s.x_prev = x_enc
    s.v_pd = v_pd
    s.v_prev = v
    s.tau_hat = tau_hat
    s.f_hat = f_hat
    return x_enc, v, tau_hat, f_hat


def device_actuate(c: DeviceConstants, s: DeviceState, a_ref: float) -> float:
    """Current for an acceleration reference through the DOB, saturated; stored as ``i[k]``."""
    current = (c.mn * a_ref + s.tau_hat) / c.kn
    current = min(max(current, -c.max_current), c.max_current)
    s.i_prev = current
    return current


def bilateral_accelerations(c: ControllerConstants, x_m: float, v_m: float, f_m: float,
                            x_s: float, v_s: float, f_s: float) -> tuple[float, float]:
    """Acceleration references of master and slave (Table 2.1, eq 22)."""
    a_dif = c.k1 * (x_m - c.alpha * x_s) + c.k2 * (v_m - c.alpha * v_s)
    a_com = c.k3 * (f_m + c.beta * f_s)
    total = c.alpha + c.beta
    return (c.beta * a_dif + c.alpha * a_com) / total, (a_com - a_dif) / total


def motor_substep(m: MotorConstants, current: float, applied: float, x: float, v: float,
                  dt: float) -> tuple[float, float, float]:
    """One semi-implicit Euler sub-step with Karnopp stick-slip friction.

    Returns ``(x, v, acceleration)`` at the end of the sub-step.
    """
    drive = m.force_constant * current + applied - m.gravity
    slow = abs(v) < m.stick_velocity
    stuck = slow and abs(drive) <= m.static
    direction = drive if slow else v
    sign = 1.0 if direction > 0.0 else -1.0
    # breaking away, kinetic friction can at most cancel the drive
    kinetic = min(m.coulomb, abs(drive)) if slow else m.coulomb
    friction = kinetic * sign + (0.0 if slow else m.viscous * v)
    acceleration = 0.0 if stuck else (drive - friction) * m.inv_mass
    new_v = v + acceleration * dt
    # friction alone must not reverse the motion within one sub-step
    if stuck or (new_v * v < 0.0 and abs(drive) <= m.coulomb):
        new_v = 0.0
    return x + new_v * dt, new_v, acceleration


def wall_force(c: LoopConstants, x: float, v: float) -> float:
    """Force of the wall on the slave, towards -x (>= 0: it only pushes)."""
    penetration = x - c.wall_position
    force = c.wall_stiffness * penetration + c.wall_damping * v
    return force if (penetration > 0.0 and force > 0.0) else 0.0


def sample_control(c: LoopConstants, dev_m: DeviceState, dev_s: DeviceState, x_m: float,
                   v_m: float, x_s: float, v_s: float) -> tuple[float, float, float, float]:
    """Steps 2-5 of a sample: sense both devices, control, actuate.

    Returns ``(i_m, i_s, a_m_ref, a_s_ref)``; the estimates are in ``dev_m``/``dev_s``.
    """
    xm_enc, vm_hat, _, f_m = device_sense(c.dev_m, dev_m, x_m, v_m)
    xs_enc, vs_hat, _, f_s = device_sense(c.dev_s, dev_s, x_s, v_s)
    a_m, a_s = bilateral_accelerations(c.ctrl, xm_enc, vm_hat, f_m, xs_enc, vs_hat, f_s)
    i_m = device_actuate(c.dev_m, dev_m, a_m)
    i_s = device_actuate(c.dev_s, dev_s, a_s)
    return i_m, i_s, a_m, a_s


def sample_physics(c: LoopConstants, x_m: float, v_m: float, x_s: float, v_s: float,
                   i_m: float, i_s: float, x_int: float,
                   v_int: float) -> tuple[float, float, float, float, float, float]:
    """Step 7 of a sample: ``n_sub`` sub-steps with the currents held.

    Returns the new ``(x_m, v_m, x_s, v_s)`` and the sample means of the hand
    force on the master and of the wall force on the slave.
    """
    n_sub = c.n_sub
    dt = c.period / n_sub
    f_op_sum = 0.0
    f_env_sum = 0.0
    for j in range(n_sub):
        # the hand's intended position moves on within the sample
        x_i = x_int + v_int * (j * dt)
        f_spring = c.hand_stiffness * (x_i - x_m) + c.hand_damping * (v_int - v_m)
        x_m, v_m, acc_m = motor_substep(c.master, i_m, f_spring, x_m, v_m, dt)
        f_op_sum += f_spring - c.hand_mass * acc_m
        f_env = wall_force(c, x_s, v_s)
        x_s, v_s, _ = motor_substep(c.slave, i_s, -f_env, x_s, v_s, dt)
        f_env_sum += f_env
    return x_m, v_m, x_s, v_s, f_op_sum / n_sub, f_env_sum / n_sub


def check_health(c: LoopConstants, k: int, x_m: float, v_m: float, x_s: float, v_s: float,
                 dev_m: DeviceState, dev_s: DeviceState) -> None:
    """Raise if a state ran away or an estimate is not finite (``not <=`` also catches NaN)."""
    if not (abs(x_m) <= c.x_limit and abs(x_s) <= c.x_limit and abs(v_m) <= c.v_limit
            and abs(v_s) <= c.v_limit and math.isfinite(dev_m.tau_hat + dev_s.tau_hat
                                                         + dev_m.f_hat + dev_s.f_hat)):
        raise RuntimeError(f"pure-Python loop unstable at sample {k}")


def new_devices(c: LoopConstants) -> tuple[DeviceState, DeviceState]:
    """Both devices at rest at the initial positions."""
    return (DeviceState(*initial_device_state(c.x0_m, c.dev_m.resolution)),
            DeviceState(*initial_device_state(c.x0_s, c.dev_s.resolution)))


RECORDED = ("x_m", "x_s", "f_m_hat", "f_s_hat", "i_m", "i_s", "f_env")


def run(c: LoopConstants, intent_x: Sequence[float], intent_v: Sequence[float],
        n: int) -> dict[str, list[float]]:
    """Simulate samples ``0 .. n-1``; returns the signals of ``RECORDED`` at every sample."""
    intent_x = [float(v) for v in intent_x]  # Python floats, not numpy scalars
    intent_v = [float(v) for v in intent_v]
    dev_m, dev_s = new_devices(c)
    x_m, v_m, x_s, v_s = c.x0_m, 0.0, c.x0_s, 0.0
    out: dict[str, list[float]] = {name: [] for name in RECORDED}
    for k in range(n):
        i_m, i_s, _, _ = sample_control(c, dev_m, dev_s, x_m, v_m, x_s, v_s)
        out["x_m"].append(x_m)
        out["x_s"].append(x_s)
        out["f_m_hat"].append(dev_m.f_hat)
        out["f_s_hat"].append(dev_s.f_hat)
        out["i_m"].append(i_m)
        out["i_s"].append(i_s)
        x_m, v_m, x_s, v_s, _, f_env = sample_physics(c, x_m, v_m, x_s, v_s, i_m, i_s,
                                                      intent_x[k], intent_v[k])
        out["f_env"].append(f_env)
        check_health(c, k, x_m, v_m, x_s, v_s, dev_m, dev_s)
    return out
