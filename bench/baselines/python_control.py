"""The bilateral loop as python-control discrete-time nonlinear I/O systems.

Two models, both with ``dt = T`` (one update per control sample), simulated by
``control.input_output_response`` with the intended motion as the input signal:

* :func:`monolithic_system` — one ``nlsys`` whose update function runs a whole
  sample (sense, control, actuate, ``n_sub`` physics sub-steps).
* :func:`interconnected_system` — a ``plant`` (hand + master, slave + wall, the
  sub-steps inside its update) and a ``controller`` (both devices and Table 2.1)
  joined by ``control.interconnect`` through named signals. The controller has
  direct feedthrough (the currents at sample k depend on the positions at
  sample k); the plant has none, so the loop is not algebraic.

The arithmetic is the pure-Python baseline's (``pure_python.sample_control`` /
``sample_physics``), so the difference in speed is python-control's overhead.

Timing of the discrete model: state ``x[k]`` holds the true plant at ``t_k`` and
the device states after sample ``k-1``; ``x[k+1] = f(x[k], u[k])`` is sample
``k``. The outputs at ``k`` (``x_s[k]``, ``f_s_hat[k]``) are computed from
``x[k]`` and, for the estimate, by running the slave's sensing on a copy.
"""

from __future__ import annotations

import control
import numpy as np

from . import pure_python as pp
from .common import DEVICE_STATE_FIELDS, LoopConstants, initial_device_state

PLANT_STATES = ("x_m", "v_m", "x_s", "v_s")
DEV_M_STATES = tuple(f"dev_m.{f}" for f in DEVICE_STATE_FIELDS)
DEV_S_STATES = tuple(f"dev_s.{f}" for f in DEVICE_STATE_FIELDS)


def monolithic_system(c: LoopConstants) -> control.NonlinearIOSystem:
    """One discrete ``nlsys``: states plant + devices, input the intent, outputs x_s, f_s_hat."""

    def update(t, x, u, params):
        v = x.tolist()  # Python floats: the pure-Python kernels run at full speed
        x_int, v_int = u.tolist()
        dev_m = pp.DeviceState(*v[4:10])
        dev_s = pp.DeviceState(*v[10:16])
        i_m, i_s, _, _ = pp.sample_control(c, dev_m, dev_s, v[0], v[1], v[2], v[3])
        x_m, v_m, x_s, v_s, _, _ = pp.sample_physics(c, v[0], v[1], v[2], v[3], i_m, i_s,
                                                     x_int, v_int)
        return [x_m, v_m, x_s, v_s, *dev_m.as_list(), *dev_s.as_list()]

    def output(t, x, u, params):
        v = x.tolist()
        dev_s = pp.DeviceState(*v[10:16])  # a copy: sensing here must not change the state
        _, _, _, f_s = pp.device_sense(c.dev_s, dev_s, v[2], v[3])
        return [v[2], f_s]

    return control.nlsys(update, output, dt=c.period, name="bilateral",
                         states=list(PLANT_STATES + DEV_M_STATES + DEV_S_STATES),
                         inputs=["x_int", "v_int"], outputs=["x_s", "f_s_hat"])


def interconnected_system(c: LoopConstants) -> control.InterconnectedSystem:
    """Plant and controller ``nlsys`` joined by ``control.interconnect`` (signals by name)."""

    def plant_update(t, x, u, params):
        x_m, v_m, x_s, v_s = x.tolist()
        i_m, i_s, x_int, v_int = u.tolist()
        x_m, v_m, x_s, v_s, _, _ = pp.sample_physics(c, x_m, v_m, x_s, v_s, i_m, i_s,
                                                     x_int, v_int)
        return [x_m, v_m, x_s, v_s]

    plant = control.nlsys(plant_update, lambda t, x, u, params: x, dt=c.period, name="plant",
                          states=list(PLANT_STATES), inputs=["i_m", "i_s", "x_int", "v_int"],
                          outputs=list(PLANT_STATES))

    def controller_step(x, u):
        v = x.tolist()
        dev_m = pp.DeviceState(*v[0:6])
        dev_s = pp.DeviceState(*v[6:12])
        i_m, i_s, _, _ = pp.sample_control(c, dev_m, dev_s, *u.tolist())
        return i_m, i_s, dev_m, dev_s

    def controller_update(t, x, u, params):
        _, _, dev_m, dev_s = controller_step(x, u)
        return [*dev_m.as_list(), *dev_s.as_list()]

    def controller_output(t, x, u, params):
        # feedthrough: the currents of sample k from the positions of sample k
        i_m, i_s, dev_m, dev_s = controller_step(x, u)
        return [i_m, i_s, dev_s.f_hat]

    controller = control.nlsys(controller_update, controller_output, dt=c.period,
                               name="controller", states=list(DEV_M_STATES + DEV_S_STATES),
                               inputs=list(PLANT_STATES),
                               outputs=["i_m", "i_s", "f_s_hat"])
    return control.interconnect([plant, controller], inplist=["x_int", "v_int"],
                                outlist=["x_s", "f_s_hat"], dt=c.period, name="bilateral")


def initial_state(c: LoopConstants) -> np.ndarray:
    """Plant at rest at the initial positions, devices primed (both models use this order)."""
    return np.array([c.x0_m, 0.0, c.x0_s, 0.0,
                     *initial_device_state(c.x0_m, c.dev_m.resolution),
                     *initial_device_state(c.x0_s, c.dev_s.resolution)])


def simulate(sys: control.NonlinearIOSystem, c: LoopConstants, intent_x: np.ndarray,
             intent_v: np.ndarray, n: int) -> dict[str, np.ndarray]:
    """Samples ``0 .. n-1`` of ``sys`` driven by the intended motion; ``x_s`` and ``f_s_hat``."""
    t = np.arange(n) * c.period
    resp = control.input_output_response(sys, timepts=t, inputs=np.vstack([intent_x[:n],
                                                                           intent_v[:n]]),
                                         initial_state=initial_state(c))
    return {"x_s": np.asarray(resp.outputs[0]), "f_s_hat": np.asarray(resp.outputs[1])}
