"""bilateral.sweep and `bilateral sweep`: points, chunk invariance, resume, bad input, figures."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import bilateral as bl
from bilateral.cli import main
from bilateral.errors import ConfigError
from bilateral.sweeps.execute import estimate_s
from bilateral.sweeps.plan import draw_values, make_plan, parse_draw

pytest.importorskip("xarray")
pytest.importorskip("zarr")

G = "controller.network_observer_cutoff_rad_s"
D = "control_channel.constant_s"
M = "slave.mass_kg"
# a step 0.05 s after the start and 50 ms delays: 0.6 s shows the step, its settling and,
# at g = 5 and 20 rad/s (below the p0-Hurwitz bound 99.5 rad/s), a run that goes unstable
CHANGES = {"sim.duration_s": 0.6, "operator.waypoint_times_s": [0.0, 0.05, 0.1],
           "control_channel.constant_s": 0.05, "measurement_channel.constant_s": 0.05}
GRID = {G: [5.0, 20.0, 300.0, 1000.0], D: "0.02:0.1:3"}
SET_ARGS = ["--set", "sim.duration_s=0.6", "--set", "operator.waypoint_times_s=[0.0,0.05,0.1]",
            "--set", "control_channel.constant_s=0.05", "--set", "measurement_channel.constant_s=0.05"]
METRICS = ("tracking_error_rms_m", "settling_time_s", "mean_age_control_s")


@pytest.fixture(scope="module")
def base():
    return bl.load_scenario("delay-step").with_changes(CHANGES)


@pytest.fixture(scope="module")
def reference(base):
    """The 24-point sweep in one chunk (grid x 2 random masses), with stability."""
    return bl.sweep(base, grid=GRID, random={M: "±20%"}, samples=2, metrics=METRICS, stability=True,
                    chunk=1000)


def bitwise_equal(a, b) -> bool:
    """Same variables, coordinates and bytes (NaN included); strings compared as text."""
    if set(a.variables) != set(b.variables) or a.sizes != b.sizes:
        return False
    for name in a.variables:
        x, y = np.asarray(a[name].values), np.asarray(b[name].values)
        if x.dtype.kind in "OUT" or y.dtype.kind in "OUT" or str(x.dtype).startswith("Str"):
            if [str(v) for v in x.ravel()] != [str(v) for v in y.ravel()]:
                return False
        elif x.dtype != y.dtype or x.tobytes() != y.tobytes():
            return False
    return True


# -- plan ------------------------------------------------------------------------------------
def test_grid_values_and_point_order(base):
    plan = make_plan(base, grid={G: "log:10:1000:3", D: "0:0.1:2"}, values={"control_channel.variable":
                                                                           "none,uniform"})
    assert plan.axes[0].values == pytest.approx((10.0, 100.0, 1000.0), rel=1e-15)
    assert plan.axes[1].values == (0.0, 0.1)
    assert plan.axes[2].values == ("none", "uniform")
    assert plan.shape == (3, 2, 2) and plan.n_points == 12
    ch = plan.changes(0, 12)   # C order: the last key varies fastest
    assert list(ch["control_channel.variable"][:4]) == ["none", "uniform", "none", "uniform"]
    assert list(ch[G][:4]) == [10.0, 10.0, 10.0, 10.0] and ch[G][4] == pytest.approx(100.0)


def test_draws_follow_their_distributions(base):
    n = 20_000
    mass = base.get(M)
    u = draw_values(parse_draw(base, M, "±20%"), n, 1)
    assert u.min() >= 0.8 * mass and u.max() <= 1.2 * mass
    # mean of a uniform on [0.8, 1.2] m: standard error 0.4 m / sqrt(12 n); 5 sigma
    assert abs(u.mean() - mass) < 5 * 0.4 * mass / np.sqrt(12 * n)
    z = draw_values(parse_draw(base, M, "normal:0.01"), n, 1)
    assert abs(z.mean() - mass) < 5 * 0.01 / np.sqrt(n)
    assert abs(z.std() / 0.01 - 1) < 5 * np.sqrt(0.5 / n)       # se of s/sigma: 1/sqrt(2n)
    ln = draw_values(parse_draw(base, M, "lognormal:0.1"), n, 1)
    assert abs(np.log(ln / mass).mean()) < 5 * 0.1 / np.sqrt(n)  # median = the scenario's value
    # one stream per key: adding a key does not change another key's draws
    a = make_plan(base, random={M: "±20%"}, samples=50, seed=3)
    b = make_plan(base, random={M: "±20%", "master.mass_kg": "±5%"}, samples=50, seed=3)
    assert np.array_equal(a.drawn[M], b.drawn[M])


@pytest.mark.parametrize("kwargs, key", [
    ({"grid": {"controller.bogus": "0:1:3"}}, "controller.bogus"),
    ({"grid": {"control_channel.variable": "0:1:3"}}, "control_channel.variable"),
    ({"grid": {G: "0:1:0"}}, "--grid"),
    ({"grid": {G: "0:1"}}, "--grid"),
    ({"grid": {G: "a:1:3"}}, "--grid"),
    ({"grid": {G: "log:0:10:3"}}, "--grid"),
    ({"grid": {G: "-10:10:3"}}, G),                                # below the key's range
    ({"grid": {"sim.substeps": "10:15:3"}}, "sim.substeps"),       # not integers
    ({"random": {M: "normal:0.3"}, "samples": 200}, M),           # draws below 0 kg: refused
    ({"random": {M: "cauchy:1"}, "samples": 5}, "--random"),
    ({"random": {M: "±20%"}}, "--samples"),
    ({"grid": {G: "1:10:3"}, "metrics": ["nope"]}, "--metrics"),
    ({"grid": {G: "1:10:3"}, "values": {G: "1,2"}}, G),
])
def test_bad_plans_name_the_field(base, kwargs, key):
    with pytest.raises(ConfigError) as err:
        make_plan(base, **kwargs)
    assert err.value.key == key


# -- results ---------------------------------------------------------------------------------
def test_points_are_the_scenarios_they_claim(base, reference):
    """Each point's numbers are those of simulating its scenario alone."""
    ds = reference
    assert ds["status"].shape == (4, 3, 2)
    assert (ds["status"].values[:2] == 1).all() and (ds["status"].values[2:] == 0).all()
    sc = base.with_changes({G: 300.0, D: 0.06, M: float(ds[M].values[1])})
    traj = bl.simulate(sc)
    m = sc.spec.entry("metrics")(traj, [sc])
    point = ds.sel({G: 300.0, D: 0.06}).isel(sample=1)
    for name in METRICS:
        assert np.array_equal(point[name].values, m[name][0], equal_nan=True), name
    with pytest.raises(bl.SimulationUnstable) as err:
        bl.simulate(base.with_changes({G: 20.0, D: 0.1, M: float(ds[M].values[0])}))
    bad = ds.sel({G: 20.0, D: 0.1}).isel(sample=0)
    assert str(bad["unstable_signal"].values) == err.value.signal
    assert float(bad["unstable_time_s"]) == err.value.time_s
    assert np.isnan(bad["tracking_error_rms_m"])


def test_stability_is_the_exact_verdict(base, reference):
    from bilateral.analysis.stability import check_real_loop

    for g in (20.0, 1000.0):
        v = check_real_loop(base.with_changes({G: g, D: 0.1}))
        point = reference.sel({G: g, D: 0.1}).isel(sample=0)
        assert bool(point["delay_independent"]) == v.delay_independent
        assert bool(point["stable_predicted"]) == v.stable
        if np.isfinite(v.delay_margin_s):
            assert float(point["delay_margin_s"]) == pytest.approx(v.delay_margin_s, rel=1e-9)


@pytest.mark.parametrize("chunk", [1, 7])
def test_dataset_does_not_depend_on_chunk(base, reference, chunk):
    ds = bl.sweep(base, grid=GRID, random={M: "±20%"}, samples=2, metrics=METRICS, stability=True,
                  chunk=chunk)
    assert bitwise_equal(ds, reference)


def test_large_chunks_run_as_bounded_batches(base, reference, monkeypatch):
    """A chunk above the memory bound is split into batches; the dataset stays the same."""
    from bilateral.sweeps import plan as plan_module

    monkeypatch.setattr(plan_module, "MAX_RECORDED_PER_CHUNK", 4 * 601)   # batches of 4 points
    assert plan_module.default_chunk(base) == 4
    ds = bl.sweep(base, grid=GRID, random={M: "±20%"}, samples=2, metrics=METRICS, stability=True,
                  chunk=1000)
    assert bitwise_equal(ds, reference)


def test_resume_after_interruption_equals_uninterrupted(base, reference, tmp_path):
    from bilateral.sweeps.execute import run_plan
    from bilateral.sweeps.store import SweepStore

    plan = make_plan(base, grid=GRID, random={M: "±20%"}, samples=2, metrics=METRICS, stability=True,
                     chunk=5)

    class Stop(Exception):
        pass

    def stop_after_two(c):
        if c == 1:
            raise Stop

    with pytest.raises(Stop):
        run_plan(plan, out=tmp_path, on_chunk=stop_after_two)
    store = SweepStore(tmp_path, plan)
    assert store.done_chunks() == {0, 1} and not store.finished()
    # a chunk whose data reached the disk without its marker is recomputed: spoil chunk 2
    import zarr

    zarr.open_group(str(tmp_path / "points.zarr"), mode="r+")["numbers"][10:15] = 7.0
    with pytest.raises(ConfigError, match="already holds a sweep"):
        run_plan(plan, out=tmp_path)
    ds = run_plan(plan, out=tmp_path, resume=True)
    assert bitwise_equal(ds, reference)
    assert not (tmp_path / "points.zarr").exists() and (tmp_path / "sweep.zarr").exists()


def test_kill_9_loses_only_chunks_in_flight(base, tmp_path):
    """A CLI sweep killed with SIGKILL mid-run resumes to the uninterrupted dataset."""
    # 200 sub-steps make a one-point chunk take ~0.1 s, so the kill lands mid-sweep
    slow = base.with_changes({"sim.substeps": 200})
    reference = bl.sweep(slow, grid=GRID, random={M: "±20%"}, samples=2, metrics=METRICS)
    out = tmp_path / "run"
    args = ["sweep", "delay-step", *SET_ARGS, "--set", "sim.substeps=200",
            "--values", f"{G}=5,20,300,1000", "--grid", f"{D}=0.02:0.1:3", "--random", f"{M}=±20%",
            "--samples", "2", "--metrics", ",".join(METRICS), "--chunk", "1", "--out", str(out),
            "--no-figures"]
    env = {**os.environ, "PYTHONPATH": str(Path(bl.__file__).parents[1])}
    proc = subprocess.Popen([sys.executable, "-m", "bilateral", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / "done").exists() and len(list((out / "done").glob("[0-9]*"))) >= 3:
            break
        time.sleep(0.01)
    if proc.poll() is not None:
        pytest.fail(f"the sweep ended before it could be killed (rc {proc.returncode})")
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(list((out / "done").glob("[0-9]*")))
    assert 3 <= done < 24 and not (out / "sweep.zarr").exists()
    assert main([*args, "--resume"]) == 0
    import xarray as xr

    assert bitwise_equal(xr.open_zarr(out / "sweep.zarr", consolidated=False).load(), reference)


def test_sweep_toml_reruns_exactly(tmp_path, capsys):
    first, second = tmp_path / "a", tmp_path / "b"
    assert main(["sweep", "delay-step", *SET_ARGS, "--grid", f"{G}=log:100:1000:3",
                 "--random", f"{M}=normal:2%", "--samples", "2", "--seed", "4",
                 "--metrics", "tracking_error_rms_m", "--out", str(first), "--no-figures"]) == 0
    assert "6 points" in capsys.readouterr().out
    assert main(["sweep", str(first / "sweep.toml"), "--out", str(second), "--chunk", "1",
                 "--no-figures"]) == 0
    import xarray as xr

    a = xr.open_zarr(first / "sweep.zarr", consolidated=False).load()
    b = xr.open_zarr(second / "sweep.zarr", consolidated=False).load()
    assert bitwise_equal(a, b) and a.attrs == b.attrs


def test_figures_follow_the_number_of_keys(base, tmp_path):
    from bilateral.plot.sweep_figures import sweep_figures

    one = bl.sweep(base, grid={G: "log:100:1000:3"}, metrics=(), stability=True)
    two = bl.sweep(base, grid={G: "log:10:1000:4", D: "0:0.2:3"}, metrics=(), stability=True)
    three = bl.sweep(base, grid={G: "100:1000:2", D: "0:0.2:2", "control_channel.variable_s": "0:0.01:2"},
                     metrics=(), stability=True)
    assert {p.name for p in sweep_figures(one, tmp_path / "1")} == {"summary.md", "sweep_line.png"}
    assert {p.name for p in sweep_figures(two, tmp_path / "2")} == {"summary.md",
                                                                     "heatmap_delay_margin_s.png"}
    assert {p.name for p in sweep_figures(three, tmp_path / "3")} == {"summary.md"}
    assert "| delay_margin_s |" in (tmp_path / "3" / "summary.md").read_text()


def test_calibration_is_a_line_through_two_short_runs():
    from bilateral.sweeps.execute import calibration_durations, extrapolate_s

    assert calibration_durations(4.0) == (0.5, 1.0)
    assert calibration_durations(60.0) == (6.0, 12.0)
    assert calibration_durations(0.8) == (0.8,)      # short runs calibrate on themselves
    # a chunk costing 0.3 s + 0.6 s per simulated second: the line gives t(4 s) = 2.7 s
    assert extrapolate_s((0.5, 1.0), [0.6, 0.9], 4.0) == pytest.approx(2.7)
    assert extrapolate_s((0.5, 1.0), [0.9, 0.8], 4.0) == 0.9    # noise never makes it shrink
    assert extrapolate_s((0.8,), [1.2], 0.8) == 1.2


def test_progress_bar_and_announcements(base, capsys):
    lines = []
    bl.sweep(base, grid={G: "log:100:1000:4"}, metrics=("tracking_error_rms_m",), chunk=2,
             progress=True, announce=lines.append)
    assert lines[0].startswith("4 points in 2 chunks of 2 on in-process: estimated ")
    assert lines[-1].startswith("4 points in ") and lines[-1].endswith("points/s)")
    err = capsys.readouterr().err
    assert "4/4" in err and "point/s" in err


def test_estimate_counts_rounds_of_parallel_chunks():
    assert estimate_s(2.0, 10, 1) == 20.0
    assert estimate_s(2.0, 10, 4) == 6.0     # 3 rounds: 4 + 4 + 2 chunks
    assert estimate_s(2.0, 0, 4) == 0.0


# -- the command line: bad input is one line, exit 2, nothing written ------------------------
@pytest.mark.parametrize("extra, needle", [
    (["--grid", "controller.bogus=0:1:3"], "controller.bogus"),
    (["--grid", "control_channel.variable=0:1:3"], "not a number field"),
    (["--grid", f"{G}=1:10:0"], "N = '0'"),
    (["--grid", f"{G}=1:10"], "is not KEY=LO:HI:N"),
    (["--random", f"{M}=normal:0.3", "--samples", "100"], "refused, not clipped"),
    (["--grid", f"{G}=1:1000:400", "--grid", f"{D}=0:0.5:400"], "add --yes"),
    (["--grid", f"{G}=1:10:3", "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "1"],
     "cannot reach"),
    (["--grid", f"{G}=1:10:3", "--scheduler", "127.0.0.1:9"], "not an address"),
])
def test_cli_bad_input(tmp_path, capsys, extra, needle):
    out = tmp_path / "never"
    assert main(["sweep", "delay-step", *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_cli_resume_of_another_sweep_is_refused(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sweep", "delay-step", *SET_ARGS, "--grid", f"{G}=100:1000:2", "--metrics", "none",
                 "--stability", "--out", str(out), "--no-figures"]) == 0
    before = sorted(p.name for p in out.rglob("*"))
    assert main(["sweep", "delay-step", *SET_ARGS, "--grid", f"{G}=100:1000:3", "--metrics", "none",
                 "--stability", "--out", str(out), "--resume"]) == 2
    assert "different sweep" in capsys.readouterr().err
    assert sorted(p.name for p in out.rglob("*")) == before


def test_cli_word_values_make_a_heat_map_and_portable_zarr(tmp_path):
    """Words as an axis: stored as variable-length strings (no zarr warning), plotted as ticks."""
    import warnings

    out = tmp_path / "w"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["sweep", "delay-step", "--grid", f"{G}=100:1000:2",
                     "--values", "control_channel.variable=none,uniform", "--metrics", "none",
                     "--stability", "--out", str(out)]) == 0
    assert not [w for w in caught if "Zarr V3 specification" in str(w.message)]
    assert (out / "heatmap_delay_margin_s.png").stat().st_size > 1000
    import xarray as xr

    ds = xr.open_zarr(out / "sweep.zarr", consolidated=False).load()
    assert [str(v) for v in ds["control_channel.variable"].values] == ["none", "uniform"]


def test_a_chunk_records_only_what_its_metrics_read_and_keeps_their_values(monkeypatch):
    """The chunk asks ``simulate`` for the kept metrics' signals only; the values do not change."""
    from bilateral.sweeps import chunk

    sc = bl.load_scenario("delay-step").with_changes({"sim.duration_s": 0.6})
    kept = ("tracking_error_rms_m", "prediction_error_rms_m")
    _, signals = chunk._measurement(sc, kept)
    assert set(signals) == {"age_ctrl", "x_m", "x_s", "x_hat"}
    changes = {"controller.position_gain_a_per_m": np.array([20.0, 25.0, 30.0])}
    asked = []
    real = bl.sim.simulate

    def spy(batch, signals=None, **kw):
        asked.append(signals)
        return real(batch, signals=signals, **kw)

    monkeypatch.setattr(bl.sim, "simulate", spy)
    got = chunk.run_chunk(sc.to_toml(), changes, kept, False)
    assert asked and all(sorted(a) == sorted(signals) for a in asked)
    for i, gain in enumerate(changes["controller.position_gain_a_per_m"]):
        point = sc.with_changes({"controller.position_gain_a_per_m": float(gain)})
        full = point.spec.entry("metrics")(real(point), [point])
        for m in kept:
            assert got[m][i] == float(np.asarray(full[m]).reshape(-1)[0])
