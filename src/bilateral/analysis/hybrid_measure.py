"""The hybrid matrix measured: excite the nonlinear simulation, divide cross-spectra.

No new input is added to the worlds. The operator's hand is the excitation: its
intended motion ``x_int`` (the scenario's own hand impedance) is a random-phase
multisine, periodic over ``N`` samples, on log-spaced lines of the ``1/(N T)`` grid.
The hand is not a force source, and need not be: the four port signals are all
recorded (``f_h`` = ``f_op``, the sample mean of the force on the master, ``v_m``,
``f_e`` = ``f_env``, ``v_s``), and two experiments with *different environments*
make the two imposed variables ``(v_m, f_e)`` independent (Hannaford's two-experiment
identification):

* A, free space: the wall disabled, ``f_e = 0``;
* B, pressed on a spring-damper (the scenario's wall, at the slave's start): the
  hand's intent is offset so that at rest it presses with ``contact_force_n``
  (:func:`contact_offset`), so the slave stays in contact and ``f_e = k x_s + d v_s``
  is linear throughout (the wall of the simulation only pushes; the share of samples
  out of contact is reported).

With the excitation ``r`` as the reference (an instrument uncorrelated with anything
the loop adds), the cross-spectra of each experiment obey ``S_yr = H S_ur`` for
``y = [f_h, -v_s]``, ``u = [v_m, f_e]``, so per line::

    H = [S_yr^A  S_yr^B] [S_ur^A  S_ur^B]^-1

estimated by :func:`scipy.signal.csd` with one segment per period (boxcar window: the
lines are exactly periodic, no leakage) averaged over the periods of several phase
realisations (the batch of one run). Nonlinear distortions (stiction, Coulomb
friction, quantisation, saturation) change with the phases and show as a drop of the
ordinary coherence (:func:`scipy.signal.coherence`) between ``r`` and the port
signals; :func:`measure_hybrid` reports its minimum per line. The first
``transient_periods`` periods of each element are discarded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from ..errors import ConfigError

PORT_SIGNALS = ("f_op", "v_m", "f_env", "v_s")
RECORDED = PORT_SIGNALS + ("i_m", "i_s")


@dataclass(frozen=True)
class Excitation:
    """The multisine and the experiment lengths.

    Attributes
    ----------
    period_samples : int
        ``N``: the multisine's period and the spectral segment (Δf = 1/(N T)).
    lines : int
        Excited lines, log-spaced between ``lo_hz`` and ``hi_hz`` (fewer if lines coincide).
    lo_hz, hi_hz : float
    rms_m : float
        RMS of the intended motion about its offset.
    tilt : float
        Line amplitudes fall as ``f^-tilt`` (0.5: pink; keeps the high lines from
        saturating the drives while the hand still excites them).
    realisations : int
        Random-phase realisations per experiment (batch elements).
    transient_periods, measured_periods : int
        Periods discarded, and periods kept, per element.
    wall_stiffness_n_per_m, wall_damping_n_s_per_m : float
        The spring-damper of experiment B when the scenario has no wall (else its own wall,
        the one its gains were chosen for: a delayed force loop is stable only against
        environments soft enough, E20).
    contact_force_n : float
        The static force with which the hand presses the slave on that wall in B (doubled
        while the slave still leaves the wall, up to half the weaker drive's limit).
    seed : int
    """

    period_samples: int = 2048
    lines: int = 40
    lo_hz: float = 0.5
    hi_hz: float = 200.0
    rms_m: float = 0.0015
    tilt: float = 0.5
    realisations: int = 8
    transient_periods: int = 2
    measured_periods: int = 2
    wall_stiffness_n_per_m: float = 300.0
    wall_damping_n_s_per_m: float = 5.0
    contact_force_n: float = 3.0
    seed: int = 12

    def bins(self, period_s: float) -> np.ndarray:
        """Excited FFT bins (unique, inside (0, N/2))."""
        df = 1.0 / (self.period_samples * period_s)
        lo = max(1, int(round(self.lo_hz / df)))
        hi = min(self.period_samples // 2 - 1, int(round(self.hi_hz / df)))
        if hi <= lo:
            raise ConfigError("excitation", f"no line between {self.lo_hz} and {self.hi_hz} Hz",
                              f"lo_hz < hi_hz < {0.5 / period_s:g} Hz, at least {df:.3g} Hz apart")
        return np.unique(np.round(np.logspace(math.log10(lo), math.log10(hi), self.lines)).astype(int))


def multisine(exc: Excitation, period_s: float, n_samples: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """One random-phase realisation: position and its exact derivative, shape (n_samples,)."""
    k = exc.bins(period_s)
    w = 2 * np.pi * k / (exc.period_samples * period_s)
    phase = rng.uniform(0, 2 * np.pi, k.size)
    amp = (k / k[0]) ** -exc.tilt
    amp *= exc.rms_m / math.sqrt(0.5 * np.sum(amp**2))
    t = np.arange(n_samples) * period_s
    arg = np.outer(t, w) + phase
    return np.sin(arg) @ amp, np.cos(arg) @ (amp * w)


def contact_offset(scenario, stiffness_n_per_m: float, force_n: float) -> float:
    """The hand's intent offset that presses the slave on a wall at 0 with ``force_n`` at rest.

    The static equilibrium of the linear loop (:mod:`bilateral.analysis.two_port_worlds`;
    delays do not change it, so they are set to 0) with the hand spring
    ``f_h = k_h (o - x_m)`` and the wall ``f_e = k_w x_s`` attached:
    ``x = A x + B [k_h (o - x_m), k_w x_s]``, linear in the offset ``o``.
    """
    from .two_port import Link, LoopParts, loop_parts, state_space

    parts = loop_parts(scenario)
    parts = LoopParts(parts.blocks, tuple(Link(ln.source, ln.target, 0) for ln in parts.links),
                      parts.period_s, ports=parts.ports)
    a, b, c, _d = state_space(parts)
    fh, fe = parts.inputs.index("f_h"), parts.inputs.index("f_e")
    xm, xs = parts.outputs.index("x_m"), parts.outputs.index("x_s")
    k_h = scenario.operator.hand_stiffness_n_per_m
    feedback = np.zeros((b.shape[1], a.shape[0]))
    feedback[fh] = -k_h * c[xm]
    feedback[fe] = stiffness_n_per_m * c[xs]
    # least squares: states without a static equilibrium of their own (integrators of
    # estimates no output reads) are left at the minimum norm, the rest is exact
    x = np.linalg.lstsq(np.eye(a.shape[0]) - a - b @ feedback, b[:, fh] * k_h, rcond=None)[0]  # o = 1 m
    force_per_m = stiffness_n_per_m * float(c[xs] @ x)
    static = np.eye(a.shape[0]) - a - b @ feedback
    if 0 < force_per_m < 1e-6 * stiffness_n_per_m and np.linalg.cond(static) > 1e12:
        # no unique static equilibrium: the slave's rest position is set by the motion's
        # history (the wave scheme without drift correction integrates the wave velocity).
        # The slave has followed the handle's motion to the wall: hand and wall springs in
        # series (the press is doubled in measure_hybrid while B still leaves the wall)
        return force_n / stiffness_n_per_m + force_n / k_h
    if not force_per_m > 0:
        raise ConfigError("operator.hand_stiffness_n_per_m", "the hand cannot press the slave on "
                          "the wall at rest (no static path from the handle to the slave)",
                          "a scheme in which the slave follows the master")
    return force_n / force_per_m


def _experiments(scenario, exc: Excitation, press_n: float):
    """Scenarios A (free) and B (pressed on a spring-damper with ``press_n``), each ``realisations`` times."""
    n = exc.period_samples * (exc.transient_periods + exc.measured_periods)
    base = {"sim.duration_s": n * scenario.sim.period_s, "sim.record_every": 1,
            "operator.intent": "hold", "operator.offset_m": 0.0}
    if scenario.world == "network" and scenario.force.feedback == "estimated":
        # eq 79 as in the model: the master's wall (and so its adaptation) out of reach
        base["force.wall_position_error_m"] = 0.9 - scenario.environment.position_m
    free = scenario.with_changes({**base, "environment.enabled": False})
    env = scenario.environment
    if env.enabled:
        from ..plants.environment import linear_wall

        linear_wall(env, "the measured hybrid matrix")
    k_w, d_w = ((env.stiffness_n_per_m, env.damping_n_s_per_m) if env.enabled and env.stiffness_n_per_m > 0
                else (exc.wall_stiffness_n_per_m, exc.wall_damping_n_s_per_m))
    pressed = dict(base)
    if "force.wall_position_error_m" in base:
        pressed["force.wall_position_error_m"] = 0.9
    pressed["operator.offset_m"] = contact_offset(scenario, k_w, press_n)
    spring = scenario.with_changes({
        **pressed, "environment.enabled": True, "environment.position_m": 0.0,
        "environment.stiffness_n_per_m": k_w, "environment.damping_n_s_per_m": d_w})
    return [free] * exc.realisations + [spring] * exc.realisations, n, (k_w, d_w)


def _run(scenarios, intent_x, intent_v):
    """One batch through the world's own loop, with these intended motions (one row per element)."""
    from ..sim.loop import loop_of, run_loop
    from ..sim.recording import select_signals

    world = scenarios[0].world
    rows = np.arange(len(scenarios), dtype=np.int64)
    if world == "bilateral":
        from ..plugins.bilateral_world import world_for

        eng = world_for(scenarios)  # the world's own module, or its variant with the plug-ins
        a = eng.assemble(scenarios)
        inputs = (intent_x, intent_v, rows)
    elif world == "network":
        from ..worlds import network as eng
        from ..worlds.network import assemble_network

        a = assemble_network(scenarios)
        inputs = (a["ring"], a["plan_meas"], a["plan_ctrl"], intent_x, intent_v, rows)
    elif world == "teleop":
        from ..worlds import teleop as eng
        from ..worlds.teleop import assemble_teleop

        a = assemble_teleop(scenarios)
        inputs = (a["ring"], a["plan_meas"], a["plan_ctrl"], intent_x, intent_v, rows)
    else:
        raise ConfigError("world", f"{world!r} has no hybrid-matrix measurement",
                          "bilateral, network, teleop")
    record = select_signals(eng.SIGNALS, eng.RECORD_ROWS, list(RECORDED))
    return run_loop(loop_of(eng, scenarios), a["P"], a["S"], inputs, a["t"], scenarios, record=record)


def check_measurable(scenario) -> None:
    """A measurement needs the hand on the master (one line otherwise)."""
    if scenario.world == "network" and scenario.master_drive.mode != "hand":
        raise ConfigError("master_drive.mode", "'reference': no hand moves the master, so the operator "
                          "side cannot be excited", "'hand' for --measure (the model needs neither)")
    if scenario.world not in ("bilateral", "network", "teleop"):
        raise ConfigError("world", f"{scenario.world!r} has no hybrid-matrix measurement",
                          "bilateral, network, teleop")


def _segments(x: np.ndarray, exc: Excitation, which: int | None = None) -> np.ndarray:
    """The kept periods of every element end to end (one csd segment each), or only kept period ``which``."""
    n0 = exc.period_samples * exc.transient_periods
    if which is not None:
        n0 += exc.period_samples * which
        return np.ascontiguousarray(x[:, n0:n0 + exc.period_samples]).ravel()
    n1 = n0 + exc.period_samples * exc.measured_periods
    return np.ascontiguousarray(x[:, n0:n1]).ravel()


def _spectra(r_all, traj, exc: Excitation, bins, n, period, which=None):
    """``S_yr``, ``S_ur`` (L, 2, 2) (columns: experiments A, B), coherence, B's direct Z_t, contact."""
    opts = {"fs": 1.0 / period, "window": "boxcar", "nperseg": exc.period_samples, "noverlap": 0,
            "detrend": False}
    s_yr = np.zeros((bins.size, 2, 2), dtype=complex)
    s_ur = np.zeros((bins.size, 2, 2), dtype=complex)
    coh = np.ones(bins.size)
    half = exc.realisations
    for col, sl in enumerate((slice(0, half), slice(half, 2 * half))):
        r = _segments(r_all[sl], exc, which)
        sig = {name: _segments(np.asarray(traj[name])[sl, :n], exc, which) for name in PORT_SIGNALS}
        cross = {name: signal.csd(r, sig[name], **opts)[1][bins] for name in PORT_SIGNALS}
        s_yr[:, 0, col], s_yr[:, 1, col] = cross["f_op"], -cross["v_s"]
        s_ur[:, 0, col], s_ur[:, 1, col] = cross["v_m"], cross["f_env"]
        for name in PORT_SIGNALS:
            if col == 0 and name == "f_env":
                continue  # f_e = 0 in free space: nothing to be coherent with
            if which is None:
                coh = np.minimum(coh, signal.coherence(r, sig[name], **opts)[1][bins])
    z_direct = cross["f_op"] / cross["v_m"]
    # the wall only pushes: a sample without force is a sample out of contact
    contact_lost = float(np.mean(sig["f_env"] <= 0.0))
    return s_yr, s_ur, coh, z_direct, contact_lost


def _excite(scenario, exc: Excitation, press_n: float) -> dict:
    """One batched run of both experiments; the trajectory, the excitation and B's contact."""
    scenarios, n, wall = _experiments(scenario, exc, press_n)
    period = scenario.sim.period_s
    rng = np.random.default_rng(exc.seed)
    xs, vs = zip(*(multisine(exc, period, n + 1, rng) for _ in scenarios), strict=True)
    r_all = np.stack(xs)
    # the intent about each element's offset (B presses on its wall), faded in over the
    # first period so that the press starts smoothly (it lies in the discarded transient)
    t = np.arange(n + 1) * period
    ramp_t = exc.period_samples * period
    s_ramp = np.clip(t / ramp_t, 0.0, 1.0)
    ramp = 10 * s_ramp**3 - 15 * s_ramp**4 + 6 * s_ramp**5
    ramp_v = np.where(t < ramp_t, (30 * s_ramp**2 - 60 * s_ramp**3 + 30 * s_ramp**4) / ramp_t, 0.0)
    offsets = np.array([sc.operator.offset_m for sc in scenarios])[:, None]
    traj = _run(scenarios, np.ascontiguousarray(r_all + offsets * ramp),
                np.ascontiguousarray(np.stack(vs) + offsets * ramp_v))
    f_env = _segments(np.asarray(traj["f_env"])[exc.realisations:, :n], exc)
    # the wall only pushes: a sample without force is a sample out of contact
    return {"traj": traj, "r": r_all[:, :n], "n": n, "scenarios": scenarios, "wall": wall,
            "press_n": press_n, "contact_lost": float(np.mean(f_env <= 0.0))}


def measure_hybrid(scenario, exc: Excitation | None = None) -> dict:
    """H on the excited lines, from one batched run of the nonlinear simulation.

    Returns
    -------
    dict
        ``freq_hz`` (L,), ``h`` (L, 2, 2) in the conventions of
        :mod:`bilateral.analysis.two_port`, ``coherence`` (L,): the smallest
        coherence of the excitation with any port signal in either experiment,
        ``h_spread`` (L, 2, 2): ``|H|`` of the first kept periods minus that of the
        second (what is left of the start-up transient: it shrinks period by period),
        ``z_t_spring`` (L,): ``f_h / v_m`` measured directly in experiment B,
        ``contact_lost_fraction``: the share of kept samples of B with the slave off the
        wall (0 for a valid B), ``saturated_fraction``: the share of kept samples with
        a drive at its current limit (either device, either experiment),
        ``s_yr``, ``s_ur`` (L, 2, 2): the cross-spectra (columns: experiments A, B),
        ``condition`` (L,): the condition number of the ``S_ur`` matrix inverted per
        line, the excitation, the wall of B and ``segments`` (averaged periods per
        experiment).
    """
    exc = exc or Excitation()
    check_measurable(scenario)
    # the press of B: doubled while the slave still leaves the wall (a slave that follows
    # the master's free motion needs a deeper press than one held by a reflected force),
    # up to half the weaker drive's limit
    limit_n = 0.5 * min(scenario.master.max_force_n, scenario.slave.max_force_n)
    press_n = min(exc.contact_force_n, limit_n)
    while True:
        run = _excite(scenario, exc, press_n)
        if run["contact_lost"] == 0.0 or press_n >= limit_n:
            break
        press_n = min(2.0 * press_n, limit_n)
    traj, r_all, n, scenarios, (k_w, d_w) = run["traj"], run["r"], run["n"], run["scenarios"], run["wall"]
    period = scenario.sim.period_s
    bins = exc.bins(period)
    s_yr, s_ur, coh, z_direct, contact_lost = _spectra(r_all, traj, exc, bins, n, period)
    h = s_yr @ np.linalg.inv(s_ur)
    spread = np.zeros(h.shape)
    if exc.measured_periods >= 2:
        first, last = (_spectra(r_all, traj, exc, bins, n, period, j)
                       for j in (0, exc.measured_periods - 1))
        spread = np.abs(first[0] @ np.linalg.inv(first[1]) - last[0] @ np.linalg.inv(last[1]))
    # the drives' limit: the share of kept samples with a current at its bound
    limits = {"i_m": scenario.master.max_force_n, "i_s": scenario.slave.max_force_n}
    kn = scenario.estimators.nominal_force_constant_n_per_a
    saturated = max(float(np.mean(np.abs(_segments(np.asarray(traj[name])[:, :n], exc))
                                  >= (1.0 - 1e-9) * limit / kn)) for name, limit in limits.items())
    return {"freq_hz": bins / (exc.period_samples * period), "h": h, "coherence": coh,
            "s_yr": s_yr, "s_ur": s_ur,
            "h_spread": spread, "z_t_spring": z_direct, "contact_lost_fraction": contact_lost,
            "saturated_fraction": saturated, "condition": np.linalg.cond(s_ur),
            "excitation": exc, "segments": exc.realisations * exc.measured_periods,
            "wall": {"stiffness_n_per_m": k_w, "damping_n_s_per_m": d_w, "press_n": run["press_n"],
                     "hand_offset_m": scenarios[-1].operator.offset_m}}
