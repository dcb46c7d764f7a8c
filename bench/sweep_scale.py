"""Measure a 10^4-point sweep of `delay-step`: in-process and on a local Dask cluster.

    python bench/sweep_scale.py [--points-per-axis 100] [--workers 2] [--json OUT.json]

Prints (and writes as JSON): points/s in-process and on the cluster (whole run, and the
chunk loop after warm-up and calibration), the overhead per chunk (time in the loop not
spent computing chunks, per chunk), points/s against the chunk size, the calibrated
estimate against the measured time, and the resident memory of this process and of
each worker. docs/sweeps.md quotes one run of it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import time

import bilateral as bl
from bilateral.sweeps.execute import run_plan
from bilateral.sweeps.plan import make_plan

GAIN = "controller.position_gain_a_per_m"
DELAY = "control_channel.constant_s"


def _peak_rss_mb() -> float:
    """Peak resident memory of this process: VmHWM on Linux (ru_maxrss would carry over the
    parent's peak into a worker started by fork + exec), else ru_maxrss (KiB on Linux)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


LOOP = {"wall_s": 0.0, "compute_s": 0.0}


def _instrument() -> None:
    """Time the chunk loop (after warm-up and calibration) and the compute inside it."""
    from bilateral.sweeps import execute
    from bilateral.sweeps.dask_exec import DaskExecutor

    inner = execute.run_chunk

    def timed_chunk(*args):
        t0 = time.perf_counter()
        try:
            return inner(*args)
        finally:
            LOOP["compute_s"] += time.perf_counter() - t0

    execute.run_chunk = timed_chunk
    for cls in (execute.InProcess, DaskExecutor):
        original = cls.map_chunks

        def wrapped(self, *args, _original=original):
            LOOP["compute_s"] = 0.0   # not the calibration before the loop
            LOOP["epoch_start"] = time.time()
            t0 = time.perf_counter()
            yield from _original(self, *args)
            LOOP["wall_s"] = time.perf_counter() - t0

        cls.map_chunks = wrapped


def timed(plan, **kwargs) -> tuple[float, list[str]]:
    """Run with an output folder (per-chunk writes included), removed afterwards."""
    import tempfile

    lines: list[str] = []
    LOOP.update(wall_s=0.0, compute_s=0.0)
    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        run_plan(plan, announce=lines.append, out=os.path.join(tmp, "sweep"), **kwargs)
        return time.perf_counter() - started, lines


def estimate_of(lines: list[str]) -> str:
    return next((line for line in lines if "estimated" in line), "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points-per-axis", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=None)
    ap.add_argument("--cluster-only", action="store_true", help="skip the in-process runs")
    args = ap.parse_args()
    n = args.points_per_axis
    sc = bl.load_scenario("delay-step")
    grid = {GAIN: f"log:100:3000:{n}", DELAY: f"0:0.5:{n}"}
    plan = make_plan(sc, grid=grid)
    report: dict = {"points": plan.n_points, "simulated_s_per_point": sc.sim.duration_s,
                    "chunk": plan.chunk, "machine": f"{platform.machine()}, {os.cpu_count()} cores",
                    "metrics_per_point": len(plan.metrics),
                    "load_average_at_start": os.getloadavg()}

    _instrument()
    if not args.cluster_only:
        in_process(sc, plan, report)
    cluster(plan, args.workers, report)
    report["load_average_at_end"] = os.getloadavg()
    print(json.dumps(report, indent=2))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(report, fh, indent=2)


def in_process(sc, plan, report: dict) -> None:
    # in-process (a first small sweep loads the kernels; timed separately)
    t0 = time.perf_counter()
    run_plan(make_plan(sc, grid={GAIN: "100:200:2"}), calibrate=False)
    report["in_process_warm_s"] = time.perf_counter() - t0
    wall, lines = timed(plan)
    report["in_process"] = {
        "wall_s": wall, "points_per_s": plan.n_points / wall, "estimate": estimate_of(lines),
        "loop_wall_s": LOOP["wall_s"], "loop_points_per_s": plan.n_points / LOOP["wall_s"],
        "overhead_per_chunk_s": (LOOP["wall_s"] - LOOP["compute_s"]) / plan.n_chunks,
        "peak_rss_mb": _peak_rss_mb()}
    print("in-process:", report["in_process"], flush=True)

    # throughput against chunk size: the same 1024 points in chunks of 16 .. 1024
    sub = {GAIN: "log:100:3000:32", DELAY: "0:0.5:32"}
    rows = []
    for chunk in (16, 64, 128, 256, 1024):
        p = make_plan(sc, grid=sub, chunk=chunk)
        timed(p, calibrate=False)
        rows.append({"chunk": chunk, "points_per_s": p.n_points / LOOP["wall_s"],
                     "overhead_per_chunk_s": (LOOP["wall_s"] - LOOP["compute_s"]) / p.n_chunks})
        print(rows[-1], flush=True)
    report["chunk_sizes_in_process"] = rows



def cluster(plan, workers: int, report: dict) -> None:
    """A local cluster, built as --workers N builds it, so that its memory can be read."""
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    threads = max(1, (os.cpu_count() or 1) // workers)
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=None, env={"NUMBA_NUM_THREADS": str(threads)}) as cluster, \
            Client(cluster) as client:
        report["cluster_start_s"] = time.perf_counter() - t0
        from distributed import get_task_stream

        with get_task_stream(client) as stream:
            wall, lines = timed(plan, client=client)
        peak = client.run(_peak_rss_mb)
        # the chunks of the loop, not the calibration runs before it
        spans = [(ss["start"], ss["stop"]) for task in stream.data if "run_chunk" in str(task["key"])
                 for ss in task["startstops"] if ss["action"] == "compute"
                 and ss["start"] >= LOOP["epoch_start"]]
        compute = sum(b - a for a, b in spans)
        n_tasks = len(spans)
        report["cluster"] = {
            "workers": workers, "wall_s": wall, "points_per_s": plan.n_points / wall,
            "estimate": estimate_of(lines), "loop_wall_s": LOOP["wall_s"],
            "loop_points_per_s": plan.n_points / LOOP["wall_s"], "tasks": n_tasks,
            # worker time in the loop not spent computing a chunk, per chunk
            "overhead_per_chunk_s": (LOOP["wall_s"] * workers - compute) / plan.n_chunks,
            "peak_rss_mb_per_worker": sorted(peak.values())}
    print("cluster:", report["cluster"], flush=True)


if __name__ == "__main__":
    main()
