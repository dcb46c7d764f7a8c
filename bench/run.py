"""Benchmark of the ``bilateral-free-contact`` sample loop: the engine against baselines.

Run from the repository root::

    python bench/run.py            # full: 10 s horizons, batch of 1000 (a few minutes)
    python bench/run.py --quick    # smoke test: shorter horizons, smaller batch (< 1 min)
    python bench/run.py --json results.json

Every implementation simulates the same loop (same sample order, equations,
parameters and intended motion) and is checked against the engine's single
run: the script exits with status 1 if one disagrees beyond its stated
tolerance, or fails to run. Targets are printed as PASS / MISS (``--strict``:
exit status 2 on a MISS). See bench/README.md for what each row is.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import importlib.metadata
import json
import os
import platform
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

import bilateral
from bilateral.controllers.teleop.params import SCHEMES

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # the baselines package lives next to this script

import single_timing  # noqa: E402
from baselines import common  # noqa: E402

SCENARIO = "bilateral-free-contact"
REAL_TIME_STEPS_PER_S = 1000.0  # the control rate: 1 kHz

# agreement with the engine's single run, by kind of implementation
TOL_EXACT_X = 1e-9  # m: the same discrete loop in the same operation order
TOL_EXACT_F = 1e-6  # N
# a continuous plant is another integrator of the same equations; stick-slip makes the
# trajectory sensitive to that (the discrete loop itself moves by ~2 mm when its sub-steps
# are doubled), so this is a sanity bound only
TOL_CONT_X = 5e-3  # m
TOL_CONT_F = 5.0  # N

# Targets are ratios of rows measured side by side in the same run (this machine's absolute
# speed moves by 15 % or more within a day, so absolute targets said more about the host than
# about the code): the engine against the hand-fused loops that share its arithmetic, the
# network world against the bilateral world, a coupled two-joint plant against the same world
# with independent joints. The absolute rates are printed beside them.
TARGET_FUSED_RATIO = 1.3          # hand-fused single / engine single, at most
TARGET_BATCH_OF_FUSED = 0.8       # engine batched end to end / hand-fused SIMD kernel, at least
TARGET_NETWORK_OF_BILATERAL = 0.4  # network world batched / bilateral world batched, at least
TARGET_COUPLED_OF_INDEPENDENT = 0.5  # two-joint coupled plant / independent joints, at least
# multilateral world (2 masters, 1 slave) / bilateral world, batched, per device-step, at least
TARGET_MULTILATERAL_OF_BILATERAL = 0.3
TARGET_ARM_OF_INDEPENDENT = 0.5  # arm world, coupled two-link arms / independent joints, at least
TARGET_CLI_S = 2.0
# the batched targets' rows timed in turn: rounds of a block of calls per row (about 17 s)
BATCHED_ROUNDS = 5
BATCHED_BLOCK = 2
TARGET_PLUGIN_OF_BUILTIN = 0.9  # plug-in copies of pp, of the wall and hand / the built-in, batched
# one preset per world for the per-world batched rows
WORLD_PRESETS = {"bilateral": "bilateral-free-contact", "grasp": "grasp-step-force",
                 "fobs": "fobs-disturbance", "network": "delay-step", "network (teleop)": "teleop-delay",
                 "multilateral": "multilateral-2m1s"}
# devices per system of each world's preset (a device-step: one device through one sample)
WORLD_DEVICES = {"multilateral": 3}


@dataclass
class Row:
    """One line of the results table."""

    name: str
    steps_per_s: float | None  # control samples per second (batched: system-steps per second)
    horizon_s: float | None  # simulated seconds per run
    batch: int = 1
    seconds: float | None = None  # wall time of the timed call (best of the repeats)
    repeats: int = 0
    dx: float | None = None  # max |x_s - x_s(engine)|, m
    df: float | None = None  # max |f_s_hat - f_s_hat(engine)|, N
    tol_x: float | None = None
    tol_f: float | None = None
    note: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def agrees(self) -> bool:
        if self.tol_x is None or self.dx is None:
            return True
        return bool(self.dx <= self.tol_x and (self.df is None or self.df <= self.tol_f))


def best_time(fn: Callable[[], object], repeats: int,
              min_sample_s: float = 0.1) -> tuple[float, object]:
    """Best per-call wall time of ``repeats`` samples (time.perf_counter), and the last result.

    As :mod:`timeit` does: the garbage collector is off while a sample runs, and a call
    shorter than ``min_sample_s`` is timed as the mean of enough back-to-back calls to
    fill it. A lone millisecond-scale call right after a collection measures cold caches
    and the collector's timing, not the code (a single bilateral run: 3.8 ms that way,
    3.1 ms in steady state). Every row, the hand-fused baselines included, is timed alike.
    """
    gc.collect()
    t0 = time.perf_counter()
    result = fn()
    first = time.perf_counter() - t0
    calls = max(1, int(np.ceil(min_sample_s / max(first, 1e-9))))
    # a call long enough to be its own sample is one of the repeats (the slow frameworks)
    best, samples = (first, repeats - 1) if calls == 1 else (float("inf"), repeats)
    was_enabled = gc.isenabled()
    try:
        for _ in range(samples):
            gc.collect()
            gc.disable()
            t0 = time.perf_counter()
            for _ in range(calls):
                result = fn()
            best = min(best, (time.perf_counter() - t0) / calls)
            if was_enabled:
                gc.enable()
    finally:
        if was_enabled:
            gc.enable()
    return best, result


def max_diff(a, b) -> float:
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"shapes differ: {a.shape} vs {b.shape}")
    return float(np.max(np.abs(a - b))) if a.size else 0.0


class Bench:
    """Runs every implementation and collects rows."""

    def __init__(self, quick: bool) -> None:
        self.quick = quick
        self.sc = bilateral.load_scenario(SCENARIO)
        self.c = common.loop_constants(self.sc)
        self.n = common.n_samples(self.sc)
        self.period = self.sc.sim.period_s
        self.ix, self.iv = common.intent(self.sc)
        self.batch = 256 if quick else 1000
        self.record_every = 10
        # python-level frameworks: shorter horizons in --quick (3 s: the slave has left its
        # stiction and moved by then, so the agreement check is not trivial)
        self.n_framework = 3001 if quick else self.n
        self.repeats_fast = 3
        self.single_rounds = single_timing.SINGLE_ROUNDS
        self.rows: list[Row] = []
        self.ref: dict[str, np.ndarray] = {}

    # -- helpers ---------------------------------------------------------------------------------
    def horizon(self, n: int) -> float:
        return (n - 1) * self.period

    def check(self, row: Row, x_s, f_s, n: int, exact: bool = True, every: int = 1) -> None:
        """Fill the agreement of ``row`` from trajectories over samples ``0 .. n-1``."""
        ref_x = self.ref["x_s"][:n:every]
        ref_f = self.ref["f_s_hat"][:n:every]
        x_s = np.asarray(x_s)
        f_s = np.asarray(f_s)
        if x_s.ndim == 2:  # a batch: (T, B), every element against the single run
            ref_x, ref_f = ref_x[:, None], ref_f[:, None]
        row.dx = max_diff(x_s, np.broadcast_to(ref_x, x_s.shape))
        row.df = max_diff(f_s, np.broadcast_to(ref_f, f_s.shape))
        row.tol_x, row.tol_f = (TOL_EXACT_X, TOL_EXACT_F) if exact else (TOL_CONT_X, TOL_CONT_F)

    def add(self, row: Row) -> Row:
        self.rows.append(row)
        rate = f"{row.steps_per_s:.3g} steps/s" if row.steps_per_s else "n/a"
        print(f"  {row.name:<42} {rate:>18}", flush=True)
        return row

    def guarded(self, name: str, fn: Callable[[], None]) -> None:
        """Run one measurement; a failure becomes a row that says why (no number)."""
        try:
            fn()
        except Exception as err:  # report and carry on with the other implementations
            detail = f"{type(err).__name__}: {err}".splitlines()[0][:160]
            self.add(Row(name, None, None, note=f"failed: {detail}"))
            if os.environ.get("BENCH_DEBUG"):
                traceback.print_exc()

    # -- 1: engine single run --------------------------------------------------------------------
    def engine_single(self) -> None:
        """The single-run rows, timed together (bench/single_timing.py): the engine end to end
        (the reference trajectory), its kernel alone and the hand-fused single loop, each the
        best of ``single_rounds`` single calls taken in turn, so that their ratio is read on
        the same minutes of the machine."""
        sc = self.sc
        bilateral.simulate(sc)  # warm-up: loads/compiles the kernel
        calls = {"engine": lambda: bilateral.simulate(sc)}
        setups = {"kernel": ("engine single, kernel only", self._engine_single_kernel_call),
                  "fused": ("hand-fused numba single", self._fused_single_call)}
        failed = {}
        for key, (name, setup) in setups.items():
            try:
                calls[key] = setup()  # compiled and called once: warm
            except Exception as err:  # the row says why; the others are measured
                failed[key] = Row(name, None, None, note=f"failed: {type(err).__name__}: {err}"
                                  .splitlines()[0][:160])
        timed = single_timing.interleaved_best(calls, self.single_rounds)

        def row(key: str, name: str, note: str) -> Row:
            t = timed[key]
            spread = (f"best of {t['calls']} calls, in blocks taken in turn with the other "
                      "single-run rows; "
                      f"p10 {t['p10_s'] * 1e3:.3f} ms, median {t['median_s'] * 1e3:.3f} ms")
            return Row(name, self.n / t["best_s"], self.horizon(self.n), seconds=t["best_s"],
                       repeats=t["calls"], note=f"{note}; {spread}",
                       extra={"p10_s": t["p10_s"], "median_s": t["median_s"]})

        traj = timed["engine"]["result"]
        self.ref = {"x_s": traj["x_s"][0].copy(), "f_s_hat": traj["f_s_hat"][0].copy()}
        engine = row("engine", "engine single: simulate(sc)", "reference trajectory")
        engine.dx = engine.df = 0.0
        self.add(engine)
        if "kernel" in timed:
            kernel = row("kernel", "engine single, kernel only",
                         "one call of its compiled loop (loop_for) over the horizon: no assembly, "
                         "no Trajectory")
            out = timed["kernel"]["result"]
            sig = self.engine_internals()[1].SIGNALS
            self.check(kernel, out[sig.index("x_s"), :, 0], out[sig.index("f_s_hat"), :, 0], self.n)
            self.add(kernel)
        if "fused" in timed:
            from baselines import fused_numba as fz

            fail, out1 = timed["fused"]["result"]
            if fail >= 0:
                failed["fused"] = Row("hand-fused numba single", None, None,
                                      note=f"failed: run unstable at sample {fail}")
            else:
                fused = row("fused", "hand-fused numba single", "kernel only")
                self.check(fused, out1[fz.SIGNALS.index("x_s"), :, 0],
                           out1[fz.SIGNALS.index("f_s_hat"), :, 0], self.n)
                self.add(fused)
        for failure in failed.values():
            self.add(failure)

    def _engine_single_kernel_call(self) -> Callable[[], np.ndarray]:
        kernel = self._engine_kernel([self.sc], 1)[1]
        kernel()
        return kernel

    def _fused_single_call(self) -> Callable[[], tuple[int, np.ndarray]]:
        from baselines import fused_numba as fz

        P1 = np.ascontiguousarray(fz.pack(self.c)[:, None])
        IX = np.ascontiguousarray(self.ix[None])
        IV = np.ascontiguousarray(self.iv[None])
        out1 = np.full((len(fz.SIGNALS), self.n, 1), np.nan)
        fz.run_single(P1, IX, IV, 1, out1)  # compile (or load from cache)
        return lambda: (fz.run_single(P1, IX, IV, 1, out1), out1)

    def engine_internals(self):
        """The engine's kernel and assembly (internal API: may change while the project moves)."""
        simulate_mod = importlib.import_module("bilateral.sim.simulate")
        engine = importlib.import_module("bilateral.worlds.bilateral")
        return simulate_mod, engine

    def _engine_kernel(self, scenarios: list, every: int) -> tuple[dict, Callable[[], np.ndarray]]:
        """Assembled arrays and a function that runs the whole horizon in one kernel call."""
        _, engine = self.engine_internals()
        loop_mod = importlib.import_module("bilateral.sim.loop")
        loop = engine.loop_for(scenarios)
        a = engine.assemble(scenarios)
        sim = scenarios[0].sim
        n = a["t"].shape[0]
        batch = len(scenarios)
        out = np.full((len(engine.SIGNALS), (n + every - 1) // every, batch), np.nan)
        fail_code = np.zeros(batch, dtype=np.int64)
        fail_step = np.full(batch, -1, dtype=np.int64)
        fail_value = np.zeros(batch)
        done_step = np.zeros(batch, dtype=np.int64)
        state0 = a["S"].copy()

        def kernel() -> np.ndarray:
            S = state0.copy()  # fresh state: the kernel updates it in place
            fail_code[:] = 0
            cfg = (sim.period_s, sim.substeps, every, sim.runaway_position_m,
                   sim.runaway_velocity_m_s, 0, n)
            # the loop simulate runs for these scenarios (loop_for: linear walls here), not
            # run_bilateral's whole one (it compiles the contact models too)
            loop_mod.run_tasks(loop, a["P"], S, (a["intent_x"], a["intent_v"], a["intent_row"]),
                                   cfg, (out, engine.RECORD_ROWS, fail_code, fail_step, fail_value,
                                         done_step))
            if fail_code.any():
                raise RuntimeError("engine kernel reported an unstable element")
            return out

        return {"signals": engine.SIGNALS}, kernel

    # -- 2: engine batched -----------------------------------------------------------------------
    def engine_batch(self) -> None:
        B, every = self.batch, self.record_every
        sc = self.sc.with_changes({"sim.record_every": every})
        bilateral.simulate(sc, batch=B)  # warm-up
        seconds, traj = best_time(lambda: bilateral.simulate(sc, batch=B), self.repeats_fast)
        row = Row("engine batched: simulate(batch=B)", B * self.n / seconds,
                  self.horizon(self.n), batch=B, seconds=seconds, repeats=self.repeats_fast,
                  note=f"sim.record_every = {every}; setup + kernel + Trajectory")
        self.check(row, traj["x_s"].T, traj["f_s_hat"].T, self.n, every=every)
        self.add(row)
        # the same with fresh memory for each record, as a first call gets (sim/records.py:
        # the row above reuses the record of the call before last, as a loop of runs does)
        records = importlib.import_module("bilateral.sim.records")

        def fresh_record():
            records.release()
            return bilateral.simulate(sc, batch=B)

        seconds, _ = best_time(fresh_record, self.repeats_fast)
        self.add(Row("engine batched: simulate(batch=B), fresh record", B * self.n / seconds,
                     self.horizon(self.n), batch=B, seconds=seconds, repeats=self.repeats_fast,
                     note="as above, a fresh record each call (its page faults included)"))

        # the Python-side setup inside simulate(): per-element scenarios, then packing
        simulate_mod, engine = self.engine_internals()
        t_expand, scenarios = best_time(lambda: simulate_mod.expand_batch(sc, B),
                                        self.repeats_fast)
        t_assemble, _ = best_time(lambda: engine.assemble(scenarios), self.repeats_fast)
        setup = t_expand + t_assemble
        meta, kernel = self._engine_kernel(scenarios, every)
        kernel()
        k_seconds, out = best_time(kernel, self.repeats_fast)
        sig = meta["signals"]
        krow = Row("engine batched, kernel only", B * self.n / k_seconds,
                   self.horizon(self.n), batch=B, seconds=k_seconds, repeats=self.repeats_fast,
                   note=f"Python-side setup, not included: expand_batch {t_expand:.3f} s "
                        f"+ assemble {t_assemble:.3f} s = {setup:.3f} s",
                   extra={"setup_s": setup, "expand_batch_s": t_expand,
                          "assemble_s": t_assemble})
        self.check(krow, out[sig.index("x_s")], out[sig.index("f_s_hat")], self.n, every=every)
        self.add(krow)

    # -- 2b: every world, batched ---------------------------------------------------------------
    def worlds_batched(self) -> None:
        """Each world's batched ``simulate`` end to end (its own preset; no agreement check)."""
        B, every = self.batch, self.record_every
        for world, preset in WORLD_PRESETS.items():
            sc = bilateral.load_scenario(preset).with_changes({"sim.record_every": every})
            n = int(round(sc.sim.duration_s / sc.sim.period_s)) + 1
            bilateral.simulate(sc, batch=B)  # warm-up
            seconds, _ = best_time(lambda sc=sc: bilateral.simulate(sc, batch=B), self.repeats_fast)
            self.add(Row(f"world {world} batched ({preset})", B * n / seconds,
                         (n - 1) * sc.sim.period_s, batch=B, seconds=seconds,
                         repeats=self.repeats_fast,
                         note=f"simulate(batch=B) end to end, sim.record_every = {every}",
                         extra={"devices": WORLD_DEVICES.get(world, 2)}))
        self.network_kernel(B, every)
        self.teleop_schemes(B, every)
        self.guarded("joint bench", lambda: self.joints(B))
        self.guarded("arm bench", lambda: self.arms(B))
        self.guarded("plug-in bench", lambda: self.plugin_pp(B))

    def plugin_pp(self, B: int) -> None:
        """A plug-in copy of pp against the built-in pp, batched, side by side (plugin_speed.py)."""
        sys.path.insert(0, str(HERE))
        plugin_speed = importlib.import_module("plugin_speed")
        duration = 0.5 if self.quick else 2.0
        rates = plugin_speed.measure(B, duration, self.repeats_fast)
        if not rates["agree"]:
            raise RuntimeError("the plug-in copy of pp does not reproduce the built-in pp")
        for key, label in (("builtin", "built-in pp"), ("plugin", f"plug-in {plugin_speed.REF}")):
            self.add(Row(f"teleop-pp batched, {label}", rates[key], duration, batch=B,
                         repeats=self.repeats_fast,
                         note="bench/plugin_speed.py: simulate(batch=B) end to end, x_s recorded"))
        # the plug-in wall and hand (plugin_speed.py --world teleop-wall), the same way
        rates = plugin_speed.measure(B, duration, self.repeats_fast, "teleop-wall")
        if not rates["agree"]:
            raise RuntimeError("the plug-in wall and hand do not reproduce the built-in ones")
        for key, label in (("builtin", "built-in"), ("plugin", "plug-ins")):
            self.add(Row(f"teleop-pp wall and hand batched, {label}", rates[key], duration, batch=B,
                         repeats=self.repeats_fast,
                         note="bench/plugin_speed.py --world teleop-wall: simulate(batch=B) end to end"))

    def arms(self, B: int) -> None:
        """The arm world batched: coupled two-link arms and independent joints (arm_world.py)."""
        sys.path.insert(0, str(HERE))
        arm_world = importlib.import_module("arm_world")
        duration = 0.5 if self.quick else 2.0
        rates = arm_world.measure(B, duration, self.repeats_fast)
        for plant in ("independent", "coupled"):
            self.add(Row(f"arms: arm-free-contact, {plant} joints, batched", rates[plant], duration,
                         batch=B, repeats=self.repeats_fast,
                         note="bench/arm_world.py: the arm world's loop alone; independent = "
                              "constant nominal inertias, no M(q), Coriolis, gravity"))

    def joints(self, B: int) -> None:
        """A two-joint device, coupled plant and independent joints, side by side (joint_world.py)."""
        sys.path.insert(0, str(HERE))
        joint_world = importlib.import_module("joint_world")
        duration = 0.5 if self.quick else 2.0
        rates = joint_world.measure(B, duration, self.repeats_fast)
        for plant in ("independent", "coupled"):
            self.add(Row(f"joints: two-joint device, {plant}, batched", rates[plant], duration,
                         batch=B, repeats=self.repeats_fast,
                         note="bench/joint_world.py: the roster's per-joint rows, PD through each "
                              "joint's DOB; the loop alone"))

    def teleop_schemes(self, B: int, every: int) -> None:
        """Each teleop scheme batched (its preset, end to end): the field's schemes' speed."""
        presets = {s.name for s in bilateral.list_scenarios()}
        for scheme in SCHEMES:
            # the field's five schemes have a preset each; the predictors run compare-predictors
            name = f"teleop-{scheme}" if f"teleop-{scheme}" in presets else "compare-predictors"
            sc = bilateral.load_scenario(name).with_changes({"sim.record_every": every,
                                                             "controller.scheme": scheme})
            n = int(round(sc.sim.duration_s / sc.sim.period_s)) + 1
            bilateral.simulate(sc, batch=B)  # warm-up
            seconds, _ = best_time(lambda sc=sc: bilateral.simulate(sc, batch=B), self.repeats_fast)
            self.add(Row(f"world teleop, scheme {scheme}, batched", B * n / seconds,
                         (n - 1) * sc.sim.period_s, batch=B, seconds=seconds, repeats=self.repeats_fast,
                         note=f"{name}, simulate(batch=B), sim.record_every = {every}"))

    def network_kernel(self, B: int, every: int) -> None:
        """The network world's loop alone on assembled arrays (its delay schedules excluded)."""
        simulate_mod = importlib.import_module("bilateral.sim.simulate")
        eng = importlib.import_module("bilateral.worlds.network")
        loop = importlib.import_module("bilateral.sim.loop")
        sc = bilateral.load_scenario(WORLD_PRESETS["network"]).with_changes({"sim.record_every": every})
        scenarios = simulate_mod.expand_batch(sc, B)
        t_assemble, a = best_time(lambda: eng.assemble_network(scenarios), 1)
        n, sim = a["t"].shape[0], sc.sim
        out = loop.allocate_record(len(eng.SIGNALS), (n + every - 1) // every, B)

        # the loop's state and ring, reset before each call by copies into memory touched once
        # (a fresh 16 MB ring per call measured its page faults, not the loop)
        S, ring = a["S"].copy(), a["ring"].copy()

        def kernel() -> None:
            np.copyto(S, a["S"])
            np.copyto(ring, a["ring"])
            status = (out, eng.RECORD_ROWS, np.zeros(B, dtype=np.int64), np.full(B, -1, dtype=np.int64),
                      np.zeros(B), np.full(B, -1, dtype=np.int64))
            inputs = (ring, a["plan_meas"], a["plan_ctrl"], a["intent_x"], a["intent_v"], a["intent_row"])
            cfg = (sim.period_s, sim.substeps, every, sim.runaway_position_m, sim.runaway_velocity_m_s,
                   0, n)
            loop.run_tasks(loop.loop_of(eng, scenarios), a["P"], S, inputs, cfg, status)

        kernel()
        seconds, _ = best_time(kernel, self.repeats_fast)
        self.add(Row("world network, kernel only (delay-step)", B * n / seconds, (n - 1) * sim.period_s,
                     batch=B, seconds=seconds, repeats=self.repeats_fast,
                     note=f"the loop on assembled arrays; assembly (delay schedules of {2 * B} "
                          f"channels) not included: {t_assemble:.3f} s"))

    # -- 3: pure Python --------------------------------------------------------------------------
    def pure_python(self) -> None:
        from baselines import pure_python

        n = self.n
        seconds, out = best_time(lambda: pure_python.run(self.c, self.ix, self.iv, n),
                                 self.repeats_fast)
        row = Row("pure Python", n / seconds, self.horizon(n),
                  seconds=seconds, repeats=self.repeats_fast,
                  note="scalar floats and math, one function call per block")
        self.check(row, out["x_s"], out["f_s_hat"], n)
        self.add(row)

    # -- 4: python-control -----------------------------------------------------------------------
    def python_control(self) -> None:
        from baselines import python_control as pc

        n = self.n_framework
        short = "" if n == self.n else f"shortened horizon {self.horizon(n):g} s"
        what = {"python-control nlsys (one system)":
                "one discrete nlsys, whole sample in its update function",
                "python-control interconnect":
                "plant nlsys + controller nlsys (feedthrough) via control.interconnect"}
        for label, build in (("python-control nlsys (one system)", pc.monolithic_system),
                             ("python-control interconnect",
                              pc.interconnected_system)):
            def one(label=label, build=build) -> None:
                sys_ = build(self.c)
                repeats = 1 if self.quick else 2
                seconds, out = best_time(lambda: pc.simulate(sys_, self.c, self.ix, self.iv, n),
                                         repeats)
                row = Row(label, n / seconds, self.horizon(n), seconds=seconds,
                          repeats=repeats, note=", ".join(filter(None, [short, what[label]])))
                self.check(row, out["x_s"], out["f_s_hat"], n)
                self.add(row)

            self.guarded(label, one)

    # -- 5: bdsim --------------------------------------------------------------------------------
    def bdsim(self) -> None:
        from baselines import bdsim_impl as bi

        n = self.n_framework
        short = "" if n == self.n else f"shortened horizon {self.horizon(n):g} s"

        def discrete() -> None:
            runner, bd = bi.discrete_diagram(self.c, self.ix, self.iv)
            repeats = 1 if self.quick else 2
            seconds, out = best_time(lambda: bi.simulate(runner, bd, self.c, n), repeats)
            row = Row("bdsim discrete (clocked blocks)", n / seconds, self.horizon(n),
                      seconds=seconds, repeats=repeats,
                      note=", ".join(filter(None, [short, "intent source + clocked plant + "
                                                   "clocked controller (feedthrough), 1 kHz"])))
            self.check(row, out["x_s"], out["f_s_hat"], n)
            self.add(row)

        def continuous() -> None:
            runner, bd = bi.continuous_diagram(self.c, self.ix, self.iv)
            seconds, out = best_time(
                lambda: bi.simulate(runner, bd, self.c, n, continuous=True), 1)
            note = "plant ODE by bdsim's solve_ivp (RK45, max_step 1 ms), held currents; " \
                   "another integrator, so only a sanity tolerance"
            row = Row("bdsim hybrid (continuous plant)", n / seconds, self.horizon(n),
                      seconds=seconds, repeats=1, note=(short + "; " if short else "") + note)
            self.check(row, out["x_s"], out["f_s_hat"], n, exact=False)
            self.add(row)

        self.guarded("bdsim discrete (clocked blocks)", discrete)
        self.guarded("bdsim hybrid (continuous plant)", continuous)

    # -- 6: hand-fused numba ---------------------------------------------------------------------
    def fused(self) -> None:
        from baselines import fused_numba as fz

        # (the single loop is timed with the engine's single-run rows: engine_single)
        n = self.n
        IX = np.ascontiguousarray(self.ix[None])
        IV = np.ascontiguousarray(self.iv[None])
        B, every = self.batch, self.record_every
        PB = fz.pack_batch(self.c, B)
        rows = np.zeros(B, dtype=np.int64)
        fail_step = np.zeros(B, dtype=np.int64)
        outB = np.full((len(fz.SIGNALS), (n + every - 1) // every, B), np.nan)
        for label, note, fn in (
                ("prange/element", "prange over elements, scalar code", fz.run_batch_elements),
                ("SIMD chunks", f"prange over chunks of {fz.W}, batch innermost (vectorised)",
                 fz.run_batch_inner)):
            outB[:] = np.nan
            fn(PB, IX, IV, rows, every, outB, fail_step)
            seconds, _ = best_time(lambda fn=fn: fn(PB, IX, IV, rows, every, outB, fail_step),
                                   self.repeats_fast)
            if (fail_step >= 0).any():
                raise RuntimeError("fused batch reported an unstable element")
            row = Row(f"hand-fused numba batched, {label}", B * n / seconds,
                      self.horizon(n), batch=B, seconds=seconds, repeats=self.repeats_fast,
                      note=f"kernel only; {note}")
            self.check(row, outB[fz.SIGNALS.index("x_s")], outB[fz.SIGNALS.index("f_s_hat")],
                       n, every=every)
            self.add(row)

    # -- 4: the batched targets' rows, side by side -------------------------------------------------
    def batched_side_by_side(self) -> None:
        """The rows of the batched targets timed in turn (bench/single_timing.py's blocks).

        Timed one after the other, minutes apart, two rows of a ratio see different
        machines: on this 2-core machine the batched end-to-end ratio read 0.74, 0.97 and
        0.74 in three runs of one afternoon (bench/README.md). Here each row is a block of
        ``BATCHED_BLOCK`` calls in every round, the rows taking turns, and a row's figure is
        its best call.
        """
        from baselines import fused_numba as fz

        B, every, n = self.batch, self.record_every, self.n
        PB = fz.pack_batch(self.c, B)
        IX, IV = np.ascontiguousarray(self.ix[None]), np.ascontiguousarray(self.iv[None])
        rows, fail_step = np.zeros(B, dtype=np.int64), np.zeros(B, dtype=np.int64)
        outB = np.full((len(fz.SIGNALS), (n + every - 1) // every, B), np.nan)
        calls = {"hand-fused numba batched, SIMD chunks": (
            lambda: fz.run_batch_inner(PB, IX, IV, rows, every, outB, fail_step), n, SCENARIO)}
        for world, preset in (("bilateral", WORLD_PRESETS["bilateral"]),
                              ("network", WORLD_PRESETS["network"]),
                              ("multilateral", WORLD_PRESETS["multilateral"])):
            sc = bilateral.load_scenario(preset).with_changes({"sim.record_every": every})
            steps = int(round(sc.sim.duration_s / sc.sim.period_s)) + 1
            calls[f"world {world} batched ({preset})"] = (
                lambda sc=sc: bilateral.simulate(sc, batch=B), steps, world)
        for fn, _, _ in calls.values():
            fn()  # warm: compiled, caches and records made
        rounds = 2 if self.quick else BATCHED_ROUNDS
        timed = single_timing.interleaved_best({name: fn for name, (fn, _, _) in calls.items()},
                                               rounds=rounds, block=BATCHED_BLOCK)
        for name, (_, steps, world) in calls.items():
            best = timed[name]["best_s"]
            self.add(Row(f"side by side: {name}", B * steps / best, (steps - 1) * self.period,
                         batch=B, seconds=best, repeats=timed[name]["calls"],
                         note=f"best of {timed[name]['calls']} calls in blocks of {BATCHED_BLOCK} taken "
                              f"in turn (median {timed[name]['median_s']:.3f} s)",
                         extra={"devices": WORLD_DEVICES.get(world, 2)}))

    # -- CLI -------------------------------------------------------------------------------------
    def cli(self) -> dict:
        """Wall time of a second ``bilateral run`` beside its baselines (bench/cli_second_run.py).

        The second run (the first may compile and fill caches) in a fresh process, the
        best of 3, taken in turn with: the same run drawing its figures in-process, with
        ``--no-figures``, and ``python -c "import bilateral"`` (the floor: interpreter,
        NumPy, numba and the package's modules), so that the target is read beside what
        the machine gave every row in the same minutes.
        """
        import cli_second_run

        measured = cli_second_run.measure(SCENARIO, repeats=1 if self.quick else 3)
        rows = measured["rows_s"]
        return {"command": f"bilateral run {SCENARIO} --out <tmpdir> --quiet",
                "available": True, "first_s": measured["first_s"],
                "second_s": measured["second_s"], "no_figures_s": rows["--no-figures"],
                "in_process_figures_s": rows["figures in-process"],
                "import_s": rows["import bilateral"], "phases_s": measured["phases_s"],
                "detail": ""}


def format_table(bench: Bench) -> str:
    """The results table: one line per implementation, its note on the line below."""
    engine = next((r for r in bench.rows if r.name.startswith("engine single:")), None)
    base = engine.steps_per_s if engine and engine.steps_per_s else None
    head = (f"{'implementation':<42} {'B':>5} {'steps/s':>9} {'x real':>8} {'vs engine':>9} "
            f"{'horizon':>7} {'max|dx_s| m':>11} {'max|df_s| N':>11}  agrees")
    lines = [head, "-" * len(head)]
    for r in bench.rows:
        if r.steps_per_s is None:
            lines.append(f"{r.name:<42} {'':>5} {'n/a':>9}   {r.note}")
            continue
        ratio = f"{r.steps_per_s / base:.3g}x" if base else "n/a"
        if r is engine:
            dx = df = ok = "ref"
        else:
            dx = f"{r.dx:.1e}" if r.dx is not None else "-"
            df = f"{r.df:.1e}" if r.df is not None else "-"
            ok = "yes" if r.agrees else "NO"
        x_real = r.steps_per_s / REAL_TIME_STEPS_PER_S
        x_real_text = f"{x_real:.0f}" if x_real >= 10 else f"{x_real:.2g}"
        lines.append(f"{r.name:<42} {r.batch:>5} {r.steps_per_s:>9.3g} "
                     f"{x_real_text:>8} {ratio:>9} "
                     f"{r.horizon_s:>6.3g}s {dx:>11} {df:>11}  {ok}")
        if r.note:
            lines.append(f"    {r.note}")
    lines.append("steps/s: control samples per second of wall time; for B > 1 system-steps/s "
                 "= B x samples / wall time. x real = steps/s / 1000.")
    lines.append(f"tolerances: same discrete loop |dx_s| <= {TOL_EXACT_X:g} m and "
                 f"|df_s_hat| <= {TOL_EXACT_F:g} N; continuous plant (sanity only) "
                 f"{TOL_CONT_X:g} m, {TOL_CONT_F:g} N")
    return "\n".join(lines)


def evaluate_targets(bench: Bench, cli: dict) -> list[dict]:
    by_name = {r.name: r for r in bench.rows}

    def find(prefix: str) -> Row | None:
        return next((r for n, r in by_name.items() if n.startswith(prefix) and r.steps_per_s),
                    None)

    engine = find("engine single:")
    engine_kernel = find("engine single, kernel")
    fused = find("hand-fused numba single")
    batch = find("engine batched:")
    batch_kernel = find("engine batched, kernel")
    fused_batch = [r for r in bench.rows if r.name.startswith("hand-fused numba batched")
                   and r.steps_per_s]
    # the batched targets from the rows timed in turn where there are (batched_side_by_side);
    # the rows timed one after the other are then shown beside them
    side_engine = find("side by side: world bilateral batched")
    side_fused = find("side by side: hand-fused numba batched")
    apart = (f"; timed apart {batch.steps_per_s / max(r.steps_per_s for r in fused_batch):.2f}"
             if batch and fused_batch else "")
    if side_engine and side_fused:
        batch, fused_batch = side_engine, [side_fused]
    else:
        apart = ""
    targets = []

    def target(name: str, value, ok: bool | None, shown: str, info: str = "") -> None:
        status = "n/a" if ok is None else ("PASS" if ok else "MISS")
        targets.append({"target": name, "value": value, "status": status, "shown": shown,
                        "info": info})

    if engine:
        x_rt = engine.steps_per_s / REAL_TIME_STEPS_PER_S
        info = (f"kernel only: {engine_kernel.steps_per_s / REAL_TIME_STEPS_PER_S:.0f}x"
                if engine_kernel else "")
        target("engine single run, x real time (reported)", x_rt, None,
               f"{x_rt:.0f}x real time", info)
    if engine and fused:
        ratio = fused.steps_per_s / engine.steps_per_s
        info = (f"kernel only: {fused.steps_per_s / engine_kernel.steps_per_s:.2f}x"
                if engine_kernel else "")
        target(f"engine single within {TARGET_FUSED_RATIO:g}x of hand-fused single", ratio,
               ratio <= TARGET_FUSED_RATIO, f"hand-fused is {ratio:.2f}x faster", info)
    if batch and fused_batch:
        best = max(fused_batch, key=lambda r: r.steps_per_s)
        ratio = batch.steps_per_s / best.steps_per_s
        info = f"engine {batch.steps_per_s:.3g}, hand-fused {best.steps_per_s:.3g} system-steps/s"
        if batch_kernel:
            info += f"; engine kernel only {batch_kernel.steps_per_s:.3g}"
        fresh = find("engine batched: simulate(batch=B), fresh")
        if fresh:
            info += f"; a fresh record each call {fresh.steps_per_s / best.steps_per_s:.2f} of hand-fused"
        info += apart
        target(f"engine batched end to end >= {TARGET_BATCH_OF_FUSED:g} of hand-fused SIMD (B={batch.batch})",
               ratio, ratio >= TARGET_BATCH_OF_FUSED, f"{ratio:.2f} of hand-fused", info)
    network_kernel = find("world network, kernel only")
    bilateral_apart = find("world bilateral batched")

    def against_bilateral(world: str) -> tuple[Row | None, Row | None, bool]:
        """``(world's row, bilateral's row, side by side)``: the pair timed in turn where there is one."""
        side = find(f"side by side: world {world}")
        if side_engine and side:
            return side, side_engine, True
        return find(f"world {world} batched"), bilateral_apart, False

    network, bilateral_world, net_side = against_bilateral("network")
    apart_net = ""
    if net_side and find("world network batched") and bilateral_apart:
        apart_net = (f"; timed apart "
                     f"{find('world network batched').steps_per_s / bilateral_apart.steps_per_s:.2f}")
    multi, multi_base, _ = against_bilateral("multilateral")
    if network and bilateral_world:
        ratio = network.steps_per_s / bilateral_world.steps_per_s
        info = f"network {network.steps_per_s:.3g}, bilateral {bilateral_world.steps_per_s:.3g}"
        info += apart_net
        if network_kernel:
            info += f"; network kernel only {network_kernel.steps_per_s:.3g}"
        target(f"network world batched >= {TARGET_NETWORK_OF_BILATERAL:g} of the bilateral world",
               ratio, ratio >= TARGET_NETWORK_OF_BILATERAL, f"{ratio:.2f} of bilateral", info)
    if multi and multi_base:
        per_device = (multi.steps_per_s * multi.extra["devices"]) / (multi_base.steps_per_s * 2)
        target(f"multilateral 2m1s batched >= {TARGET_MULTILATERAL_OF_BILATERAL:g} of the bilateral "
               "world per device-step", per_device, per_device >= TARGET_MULTILATERAL_OF_BILATERAL,
               f"{per_device:.2f} of bilateral",
               f"multilateral {multi.steps_per_s:.3g} system-steps/s x 3 devices, bilateral "
               f"{multi_base.steps_per_s:.3g} x 2")
    coupled = find("joints: two-joint device, coupled")
    independent = find("joints: two-joint device, independent")
    if coupled and independent:
        ratio = coupled.steps_per_s / independent.steps_per_s
        target(f"two-joint coupled plant >= {TARGET_COUPLED_OF_INDEPENDENT:g} of independent joints",
               ratio, ratio >= TARGET_COUPLED_OF_INDEPENDENT, f"{ratio:.2f} of independent",
               f"coupled {coupled.steps_per_s:.3g}, independent {independent.steps_per_s:.3g}")
    arm_coupled = find("arms: arm-free-contact, coupled")
    arm_independent = find("arms: arm-free-contact, independent")
    if arm_coupled and arm_independent:
        ratio = arm_coupled.steps_per_s / arm_independent.steps_per_s
        target(f"arm world, coupled arms >= {TARGET_ARM_OF_INDEPENDENT:g} of independent joints",
               ratio, ratio >= TARGET_ARM_OF_INDEPENDENT, f"{ratio:.2f} of independent",
               f"coupled {arm_coupled.steps_per_s:.3g}, independent {arm_independent.steps_per_s:.3g}")
    plugin = find("teleop-pp batched, plug-in")
    builtin = find("teleop-pp batched, built-in pp")
    if plugin and builtin:
        ratio = plugin.steps_per_s / builtin.steps_per_s
        target(f"plug-in copy of pp >= {TARGET_PLUGIN_OF_BUILTIN:g} of the built-in pp, batched",
               ratio, ratio >= TARGET_PLUGIN_OF_BUILTIN, f"{ratio:.2f} of the built-in",
               f"plug-in {plugin.steps_per_s:.3g}, built-in {builtin.steps_per_s:.3g}")
    plugged = find("teleop-pp wall and hand batched, plug-ins")
    builtin = find("teleop-pp wall and hand batched, built-in")
    if plugged and builtin:
        ratio = plugged.steps_per_s / builtin.steps_per_s
        target(f"plug-in wall and hand >= {TARGET_PLUGIN_OF_BUILTIN:g} of the built-in ones, batched",
               ratio, ratio >= TARGET_PLUGIN_OF_BUILTIN, f"{ratio:.2f} of the built-in",
               f"plug-ins {plugged.steps_per_s:.3g}, built-in {builtin.steps_per_s:.3g}")
    if cli["available"]:
        above = cli["second_s"] - cli["import_s"]
        target(f"second `bilateral run` < {TARGET_CLI_S:g} s wall", cli["second_s"],
               cli["second_s"] < TARGET_CLI_S,
               f"{cli['second_s']:.2f} s = import {cli['import_s']:.2f} s + {above:.2f} s",
               f"beside it: `import bilateral` {cli['import_s']:.2f} s "
               f"({cli['second_s'] / cli['import_s']:.2f}x), figures in-process "
               f"{cli['in_process_figures_s']:.2f} s, --no-figures {cli['no_figures_s']:.2f} s, "
               f"first run {cli['first_s']:.2f} s")
    else:
        target(f"second `bilateral run` < {TARGET_CLI_S:g} s wall", None, None,
               "CLI not available", cli["detail"])
    return targets


def machine_info() -> dict:
    import numba

    info = {"python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "cpu_count": os.cpu_count(),
            "numba_threads": numba.config.NUMBA_NUM_THREADS,
            "machine": platform.machine(), "processor": platform.processor() or "",
            "bilateral": getattr(bilateral, "__version__", "?")}
    try:
        from llvmlite import binding

        info["cpu"] = binding.get_host_cpu_name()
    except Exception:  # only descriptive
        pass
    for mod in ("control", "bdsim"):
        try:
            info[mod] = importlib.metadata.version(mod)
        except Exception:
            info[mod] = "not installed"
    if hasattr(os, "getloadavg"):
        info["load_average_at_start"] = os.getloadavg()[0]
    return info


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="smoke test: 3 s horizons for the Python frameworks, batch of 256")
    parser.add_argument("--json", type=Path, default=None, metavar="PATH",
                        help="also write the results as JSON")
    parser.add_argument("--strict", action="store_true", help="exit 2 if a target is missed")
    parser.add_argument("--no-cli", action="store_true", help="skip the `bilateral run` timing")
    parser.add_argument("--single-rows", action="store_true",
                        help="only the single-run rows (engine, its kernel, hand-fused) and their "
                             "target: a few seconds")
    args = parser.parse_args(argv)

    t_start = time.perf_counter()
    bench = Bench(args.quick)
    info = machine_info()
    print(f"bilateral loop benchmark: scenario {SCENARIO}, {bench.n} samples "
          f"({bench.horizon(bench.n):g} s at {1 / bench.period:g} Hz), "
          f"{bench.c.n_sub} physics sub-steps per sample"
          f"{'  [--quick]' if args.quick else ''}")
    print(f"machine: {info.get('cpu', info['machine'])}, {info['cpu_count']} CPUs, "
          f"numba {info['numba']} with {info['numba_threads']} threads, python {info['python']}, "
          f"control {info['control']}, bdsim {info['bdsim']}")
    print("measuring (best of 3 samples, each at least 0.1 s of back-to-back calls with the "
          "garbage collector off, as timeit; the single-run rows: the best of "
          f"{bench.single_rounds * single_timing.BLOCK_CALLS} single calls each, in blocks taken "
          "in turn; numba compiles or loads caches first):")

    # the reference (everything else is checked against it), with the engine's kernel-only
    # and the hand-fused single rows timed in turn beside it
    bench.engine_single()
    if not args.single_rows:
        bench.guarded("engine batched", bench.engine_batch)
        bench.guarded("worlds batched", bench.worlds_batched)
        bench.guarded("hand-fused numba", bench.fused)
        bench.guarded("side by side", bench.batched_side_by_side)
        bench.guarded("pure Python", bench.pure_python)
        bench.python_control()
        bench.bdsim()

    if args.no_cli or args.single_rows:
        cli = {"available": False, "detail": "skipped (--no-cli)", "first_s": None,
               "second_s": None, "command": ""}
    else:
        print("  timing `bilateral run` (bench/cli_second_run.py) ...", flush=True)
        try:
            cli = bench.cli()
        except Exception as err:
            cli = {"available": False, "detail": f"{type(err).__name__}: {err}",
                   "first_s": None, "second_s": None, "command": ""}

    print()
    print(format_table(bench))
    print()
    targets = evaluate_targets(bench, cli)
    print("targets" + (" (--quick: smaller batch and horizons, indicative only)"
                       if args.quick else ""))
    for t in targets:
        info_text = f"   ({t['info']})" if t["info"] else ""
        print(f"  {t['status']:<5} {t['target']:<58} {t['shown']}{info_text}")

    disagree = [r for r in bench.rows if r.steps_per_s is not None and not r.agrees]
    failed = [r for r in bench.rows if r.steps_per_s is None]
    print()
    if failed:
        print("not measured: " + "; ".join(f"{r.name} ({r.note})" for r in failed))
    if disagree:
        print("DISAGREEMENT beyond tolerance: " + ", ".join(
            f"{r.name} (dx_s {r.dx:.2e} m > {r.tol_x:g} or df {r.df:.2e} N > {r.tol_f:g})"
            for r in disagree))
    else:
        print("agreement: every measured implementation is within its tolerance of the engine")
    print(f"total benchmark time {time.perf_counter() - t_start:.0f} s")

    if args.json:
        payload = {"scenario": SCENARIO, "quick": args.quick, "samples": bench.n,
                   "machine": info, "rows": [asdict(r) | {"agrees": r.agrees}
                                             for r in bench.rows],
                   "targets": targets, "cli": cli,
                   "tolerances": {"exact_x_m": TOL_EXACT_X, "exact_f_n": TOL_EXACT_F,
                                  "continuous_x_m": TOL_CONT_X, "continuous_f_n": TOL_CONT_F}}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(payload, indent=2, default=float))
        print(f"results written to {args.json}")

    if disagree or failed:  # a row that did not run has not shown that it agrees
        return 1
    if args.strict and any(t["status"] == "MISS" for t in targets):
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
