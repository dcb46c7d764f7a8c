"""The bilateral loop as bdsim block diagrams.

Two diagrams, both with one 1 kHz clock:

* :func:`discrete_diagram` — three blocks: an intended-motion source, a clocked
  ``Plant`` (hand + master, slave + wall, the ``n_sub`` sub-steps inside its
  ``next``) and a clocked ``Controller`` (both devices and Table 2.1) with
  direct feedthrough (currents at sample k from positions at sample k). The
  arithmetic is the pure-Python baseline's, so this is the engine's discrete
  loop and must agree with it exactly.
* :func:`continuous_diagram` — the plant as a bdsim continuous block integrated
  by bdsim's ``solve_ivp`` between clock ticks, and a clocked controller whose
  currents are held between ticks (zero-order hold, no feedthrough). A
  different integrator for the same equations (Karnopp friction as an ODE,
  without the per-sub-step "friction must not reverse the motion" clamp), so
  it agrees only approximately.

Clock timing: a bdsim clock first ticks one period after the start (its tick
counter starts at 1; there is no update at ``t = 0``), so the diagram runs one
period late: tick ``k + 1`` at ``t = (k + 1) T`` processes sample ``k``. The
clock's state log then holds the state after each sample. (In the continuous
diagram the plant rests, at zero current, during that first period.)
"""

from __future__ import annotations

import contextlib
import io
import math

import numpy as np

from . import pure_python as pp
from .common import LoopConstants, initial_device_state

CLOCK = "control_clock"


def _bdsim():
    """Import bdsim quietly (it announces the toolboxes it could not find)."""
    with contextlib.redirect_stdout(io.StringIO()):
        import bdsim
    return bdsim


def _make_runner():
    bdsim = _bdsim()
    with contextlib.redirect_stdout(io.StringIO()):
        # sysargs=False: bdsim must not parse this benchmark's command line
        return bdsim.BDSim(banner=False, toolboxes=False, sysargs=False, graphics=False,
                           animation=False, progress=False, quiet=True)


def _blocks():
    """The block classes (defined on first use so that importing this module needs no bdsim)."""
    from bdsim.components import ContinuousBlock, SampledBlock, SourceBlock

    class Intent(SourceBlock):
        """Intended position and velocity of the sample whose tick is at or before ``t``.

        With ``interpolate`` the position moves on linearly between ticks (for a
        continuous plant, as the sub-steps of the discrete loop do); without, a
        tick gets exactly the precomputed ``x_int[k]``.
        """

        nin = 0
        nout = 2

        def __init__(self, x: np.ndarray, v: np.ndarray, period: float, interpolate: bool,
                     **blockargs) -> None:
            super().__init__(nout=2, **blockargs)
            self.x = x.tolist()
            self.v = v.tolist()
            self.period = period
            self.interpolate = interpolate

        def output(self, t, inputs, x):
            # sample k is processed by the tick at (k + 1) T; the 1e-9 guards floor()
            # against a t a rounding error below a tick
            k = min(max(math.floor(t / self.period + 1e-9) - 1, 0), len(self.x) - 1)
            if not self.interpolate:
                return [self.x[k], self.v[k]]
            return [self.x[k] + self.v[k] * max(t - (k + 1) * self.period, 0.0), self.v[k]]

    class Plant(SampledBlock):
        """True plant, one control sample per clock tick (``n_sub`` sub-steps inside)."""

        nin = 4  # i_m, i_s, x_int, v_int
        nout = 4  # x_m, v_m, x_s, v_s

        def __init__(self, clock, c: LoopConstants, **blockargs) -> None:
            super().__init__(clock, x0=[c.x0_m, 0.0, c.x0_s, 0.0], nin=4, nout=4, **blockargs)
            self.c = c

        def output(self, t, inputs, x):
            return x.tolist()

        def next(self, t, inputs, x):
            i_m, i_s, x_int, v_int = (float(u) for u in inputs)
            x_m, v_m, x_s, v_s, _, _ = pp.sample_physics(self.c, *x.tolist(), i_m, i_s,
                                                         x_int, v_int)
            return np.array([x_m, v_m, x_s, v_s])

    class Controller(SampledBlock):
        """Both devices and Table 2.1; the currents of sample k depend on positions of sample k."""

        nin = 4  # x_m, v_m, x_s, v_s
        nout = 3  # i_m, i_s, f_s_hat

        def __init__(self, clock, c: LoopConstants, feedthrough: bool = True,
                     **blockargs) -> None:
            x0 = (initial_device_state(c.x0_m, c.dev_m.resolution)
                  + initial_device_state(c.x0_s, c.dev_s.resolution))
            super().__init__(clock, x0=x0, nin=4, nout=3, feedthrough=feedthrough, **blockargs)
            self.c = c
            self.held = not feedthrough

        def _step(self, inputs, x):
            v = x.tolist()
            dev_m = pp.DeviceState(*v[0:6])
            dev_s = pp.DeviceState(*v[6:12])
            i_m, i_s, _, _ = pp.sample_control(self.c, dev_m, dev_s,
                                               *(float(u) for u in inputs))
            return i_m, i_s, dev_m, dev_s

        def output(self, t, inputs, x):
            if self.held:  # zero-order hold: the currents stored at the last tick
                return [float(x[5]), float(x[11]), float(x[10])]
            i_m, i_s, _, dev_s = self._step(inputs, x)
            return [i_m, i_s, dev_s.f_hat]

        def next(self, t, inputs, x):
            _, _, dev_m, dev_s = self._step(inputs, x)
            return np.array(dev_m.as_list() + dev_s.as_list())

    class PlantODE(ContinuousBlock):
        """True plant as an ODE: ``x' = v``, ``M v' = K i + f - friction(v)`` (Karnopp band)."""

        nin = 4
        nout = 4

        def __init__(self, c: LoopConstants, **blockargs) -> None:
            super().__init__(x0=[c.x0_m, 0.0, c.x0_s, 0.0], nin=4, nout=4, **blockargs)
            self.c = c

        def output(self, t, inputs, x):
            return x.tolist()

        @staticmethod
        def _accel(m, current: float, applied: float, v: float) -> float:
            drive = m.force_constant * current + applied - m.gravity
            slow = abs(v) < m.stick_velocity
            if slow and abs(drive) <= m.static:
                return 0.0
            sign = 1.0 if (drive if slow else v) > 0.0 else -1.0
            kinetic = min(m.coulomb, abs(drive)) if slow else m.coulomb
            return (drive - (kinetic * sign + (0.0 if slow else m.viscous * v))) * m.inv_mass

        def deriv(self, t, inputs, x):
            c = self.c
            i_m, i_s, x_int, v_int = (float(u) for u in inputs)
            x_m, v_m, x_s, v_s = x.tolist()
            f_spring = c.hand_stiffness * (x_int - x_m) + c.hand_damping * (v_int - v_m)
            a_m = self._accel(c.master, i_m, f_spring, v_m)
            a_s = self._accel(c.slave, i_s, -pp.wall_force(c, x_s, v_s), v_s)
            return np.array([v_m, a_m, v_s, a_s])

    return Intent, Plant, Controller, PlantODE


def _diagram(c: LoopConstants, intent_x: np.ndarray, intent_v: np.ndarray, continuous: bool):
    runner = _make_runner()
    Intent, Plant, Controller, PlantODE = _blocks()
    with contextlib.redirect_stdout(io.StringIO()):
        bd = runner.blockdiagram()
        # named: results are keyed by clock name, and default names count clocks globally
        clock = bd.clock(c.period, name=CLOCK)
        intent = Intent(intent_x, intent_v, c.period, interpolate=continuous, bd=bd,
                        name="intent")
        if continuous:
            plant = PlantODE(c, bd=bd, name="plant")
        else:
            plant = Plant(clock, c, bd=bd, name="plant")
        ctrl = Controller(clock, c, feedthrough=not continuous, bd=bd, name="controller")
        for port in range(4):
            bd.connect(plant[port], ctrl[port])
        bd.connect(ctrl[0], plant[0])
        bd.connect(ctrl[1], plant[1])
        bd.connect(intent[0], plant[2])
        bd.connect(intent[1], plant[3])
        bd.compile()
    return runner, bd


def discrete_diagram(c: LoopConstants, intent_x: np.ndarray, intent_v: np.ndarray):
    """The discrete diagram (compiled): ``(runner, diagram)``."""
    return _diagram(c, intent_x, intent_v, continuous=False)


def continuous_diagram(c: LoopConstants, intent_x: np.ndarray, intent_v: np.ndarray):
    """The diagram with a continuous plant (compiled): ``(runner, diagram)``."""
    return _diagram(c, intent_x, intent_v, continuous=True)


def simulate(runner, bd, c: LoopConstants, n: int, continuous: bool = False,
             max_step: float | None = None) -> dict[str, np.ndarray]:
    """Run samples ``0 .. n-1``; returns ``x_s`` and ``f_s_hat`` at the sample instants.

    The clock log holds the state after each tick: for the discrete diagram
    ``[plant (4), controller (12)]``; ``x_s[k]`` is the plant before tick ``k``
    and ``f_s_hat[k]`` the slave estimate stored at tick ``k``.
    """
    # end a quarter period after the last tick, n T (sample n-1): a tick at exactly
    # the end time is not processed
    t_end = (n + 0.25) * c.period
    kwargs = {}
    if continuous:
        kwargs["max_step"] = c.period if max_step is None else max_step
    with contextlib.redirect_stdout(io.StringIO()):
        out = runner.run(bd, T=t_end, **kwargs)
    log = np.asarray(out[CLOCK].X)
    if log.shape[0] != n:
        raise RuntimeError(f"bdsim ran {log.shape[0]} clock ticks for {n} samples")
    if continuous:
        # continuous plant states are logged at solver points; take them at the ticks
        t_cont = np.asarray(out.t)
        x_cont = np.asarray(out.x)
        t_ticks = (np.arange(n) + 1) * c.period
        idx = np.searchsorted(t_cont, t_ticks - 1e-12)
        x_s = x_cont[np.minimum(idx, len(t_cont) - 1), 2]
        f_s_hat = log[:, 10]
    else:
        x_s = np.concatenate([[c.x0_s], log[:-1, 2]])
        f_s_hat = log[:, 4 + 10]
    return {"x_s": x_s, "f_s_hat": f_s_hat}
