"""The Dask paths of bilateral.sweep: a local cluster of 2 processes, and an existing scheduler.

Both must give the in-process dataset bit for bit. Wall time: about 10-20 s, mostly
starting the two worker processes and loading their compiled kernels from the cache.
"""

from __future__ import annotations

import numpy as np
import pytest

import bilateral as bl
from bilateral.cli import main

pytest.importorskip("distributed")
pytest.importorskip("xarray")

from test_sweep import CHANGES, METRICS, SET_ARGS, bitwise_equal  # noqa: E402

G = "controller.network_observer_cutoff_rad_s"
D = "control_channel.constant_s"
M = "slave.mass_kg"
GRID = {G: "log:10:1000:3", D: "0.02:0.1:2"}


@pytest.fixture(scope="module")
def in_process():
    base = bl.load_scenario("delay-step").with_changes(CHANGES)
    return bl.sweep(base, grid=GRID, random={M: "±20%"}, samples=2, metrics=METRICS, stability=True,
                    chunk=5)


def test_local_cluster_of_two_processes_equals_in_process(in_process):
    base = bl.load_scenario("delay-step").with_changes(CHANGES)
    lines = []
    ds = bl.sweep(base, grid=GRID, random={M: "±20%"}, samples=2, metrics=METRICS, stability=True,
                  chunk=2, workers=2, announce=lines.append)
    assert any("a local Dask cluster of 2 processes" in line for line in lines)
    assert (ds["status"].values == 1).any() and (ds["status"].values == 0).any()
    assert bitwise_equal(ds, in_process)


def test_existing_scheduler_from_the_command_line(in_process, tmp_path, capsys):
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None,
                      protocol="tcp://", host="127.0.0.1") as cluster:
        out = tmp_path / "s"
        assert main(["sweep", "delay-step", *SET_ARGS, "--grid", f"{G}=log:10:1000:3",
                     "--grid", f"{D}=0.02:0.1:2", "--random", f"{M}=±20%", "--samples", "2",
                     "--metrics", ",".join(METRICS), "--stability", "--chunk", "3",
                     "--scheduler", cluster.scheduler_address, "--out", str(out)]) == 0
    assert f"the Dask cluster at {cluster.scheduler_address}" in capsys.readouterr().out
    import xarray as xr

    ds = xr.open_zarr(out / "sweep.zarr", consolidated=False).load()
    assert bitwise_equal(ds, in_process)
    assert np.isfinite(ds["tracking_error_rms_m"].values).any()
    assert (out / "heatmap_tracking_error_rms_m.png").stat().st_size > 1000
