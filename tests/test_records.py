"""Records reused across runs (sim/records.py): never one that something still reads, same bits."""

from __future__ import annotations

import gc
import mmap
import threading

import numpy as np
import pytest

import bilateral as bl
from bilateral.sim import loop, recording, records

# a short batched run of the bilateral world: its record is small, so the size floor is lifted
BASE = bl.load_scenario("bilateral-free-contact").with_changes({"sim.duration_s": 0.3})
SWEEP = {"controller.force_gain": [1.0, 1.5, 2.0]}


@pytest.fixture(autouse=True)
def pool(monkeypatch):
    monkeypatch.setattr(records, "MIN_BYTES", 0)
    records.release()
    yield
    records.release()


def _address(array: np.ndarray) -> int:
    return array.__array_interface__["data"][0]


def _kept_addresses() -> set[int]:
    return {_address(kept) for kept in records._KEPT}


def _run(sc=BASE, sweep=SWEEP) -> bl.Trajectory:
    return bl.simulate(sc, sweep=sweep)


def test_a_record_in_use_is_never_handed_out_and_a_dropped_one_is():
    first = _run()
    copy = {name: first[name].copy() for name in first.names}
    second = _run(sweep={"controller.force_gain": [3.0, 0.5, 1.0]})
    assert not np.shares_memory(first["x_s"], second["x_s"])
    for name in first.names:  # the second run wrote nothing into the first's record
        np.testing.assert_array_equal(first[name], copy[name], err_msg=name)
    kept = _kept_addresses()
    assert len(kept) == records.KEEP == 2
    old = _address(records._KEPT[0])
    del first, copy
    third = _run()
    assert _address(records._KEPT[-1]) == old  # the first run's memory, not fresh memory
    assert np.shares_memory(third["x_s"], records._KEPT[-1])
    assert not np.shares_memory(third["x_s"], second["x_s"])


@pytest.mark.parametrize("allocation", ["numpy", "map"])
@pytest.mark.parametrize("hold", ["signal", "view of a view", "trajectory", "memoryview"])
def test_any_view_of_a_record_keeps_it_from_reuse(hold, allocation, monkeypatch):
    if allocation == "map":  # the anonymous map of records from 4 MiB on (sim/loop.py)
        monkeypatch.setattr(loop, "_HUGE_PAGES_FROM", 0)
    first = _run()
    assert isinstance(records._KEPT[0].base, mmap.mmap) == (allocation == "map")
    held = {"signal": lambda t: t["f_env"], "view of a view": lambda t: t["x_s"][1:, ::3],
            "trajectory": lambda t: t, "memoryview": lambda t: memoryview(t["x_m"])}[hold](first)
    address = _address(records._KEPT[0])
    del first
    for _ in range(3):  # each later run gets other memory while the view lives
        later = _run()
        assert _address(records._KEPT[-1]) != address
        del later
    del held
    _run()
    assert address in _kept_addresses()


def test_a_record_whose_views_would_not_refer_to_it_is_not_kept():
    # a reshaped view's views refer to the array under it, so its count would read "free"
    # while a signal is read: such a record is handed out once and never kept
    def reshaped(*shape):
        return np.empty(int(np.prod(shape))).reshape(shape)

    first = records.record_array((2, 3, 4), reshaped)
    assert records._KEPT == [] and first.shape == (2, 3, 4)
    assert records.record_array((2, 3, 4), lambda *shape: np.empty(shape)) is records._KEPT[0]


def test_a_large_record_is_a_private_writable_map_that_its_views_refer_to():
    record = loop.allocate_record(3, 1000, 200)  # 4.8 MB: mapped
    assert isinstance(record.base, mmap.mmap) and record.flags.writeable
    assert record.shape == (3, 1000, 200) and record.flags.c_contiguous
    record[...] = 2.5
    assert record[1, 10:20, ::7].base is record and float(record.sum()) == 2.5 * record.size
    assert not isinstance(loop.allocate_record(3, 100, 200).base, mmap.mmap)  # 480 kB: NumPy's


def test_a_map_the_kernel_refuses_is_a_memory_error_that_names_the_record(monkeypatch):
    def refused(*args, **kwargs):
        raise OSError(12, "Cannot allocate memory")

    monkeypatch.setattr(loop.mmap, "mmap", refused)
    with pytest.raises(MemoryError, match=r"cannot map 5 MiB for a record of shape \(3, 1000, 200\): Cannot"):
        loop.allocate_record(3, 1000, 200)


def test_a_reused_record_gives_the_fresh_bits_also_where_an_unstable_element_stopped():
    # element 1 goes unstable: the samples after its stop are NaN in a fresh record; in a
    # reused one they held the finite values of the run before, and must be NaN again
    sc = BASE.with_changes({"master.max_force_n": 1e6, "slave.max_force_n": 1e6,
                            "sim.duration_s": 4.0})
    sweep = {"controller.force_gain": [1.0, 30.0]}
    with pytest.raises(bl.SimulationUnstable) as fresh:
        _run(sc, sweep)
    fresh_signals = {n: fresh.value.trajectory[n].copy() for n in fresh.value.trajectory.names}
    address = _address(records._KEPT[0])
    # the error's trajectory and its traceback's frames held the record (a cycle: the collector)
    del fresh
    gc.collect()
    stable = _run(sc, {"controller.force_gain": [1.0, 1.0]})  # finite values into that record
    assert np.isfinite(stable["x_s"]).all() and _address(records._KEPT[-1]) == address
    del stable
    with pytest.raises(bl.SimulationUnstable) as again:
        _run(sc, sweep)
    traj = again.value.trajectory
    assert _address(records._KEPT[-1]) == address
    assert np.shares_memory(traj["x_s"], records._KEPT[-1])
    for name, values in fresh_signals.items():
        np.testing.assert_array_equal(traj[name], values, err_msg=name)
    assert np.isnan(traj["x_s"][1][-1])


def test_another_shape_lets_the_free_records_go_first():
    _run()
    assert len(records._KEPT) == 1
    held = _run(BASE.with_changes({"sim.duration_s": 0.2}))
    assert len(records._KEPT) == 1 and np.shares_memory(held["x_s"], records._KEPT[0])


def test_the_memory_check_counts_free_kept_records_as_available(monkeypatch):
    monkeypatch.delenv(recording.LIMIT_ENV, raising=False)
    monkeypatch.setattr(recording, "available_bytes", lambda: 1000)
    _run()
    free = records.kept_free_bytes()
    assert free == records._KEPT[0].nbytes > 0
    limit, source = recording.memory_limit()
    assert limit == int(recording.DEFAULT_FRACTION * (1000 + free))
    assert "kept for reuse" in source
    held = _run()  # the same record again, now in use: no longer available
    assert records.kept_free_bytes() == 0 and len(records._KEPT) == 1
    _run()  # a second record, dropped at once
    assert records.kept_free_bytes() == records._KEPT[1].nbytes
    del held
    assert records.kept_free_bytes() == records._KEPT[0].nbytes + records._KEPT[1].nbytes


def test_a_large_record_is_kept_only_within_the_bounds(monkeypatch):
    monkeypatch.setattr(records, "MAX_BYTES", 1)
    _run()
    assert records._KEPT == []


def test_threads_running_at_once_never_share_a_record():
    # each thread checks its own runs against a reference: a record handed to two runs at once
    # would mix their values (the gains differ per thread)
    gains = (1.0, 2.0, 3.0)
    want = {g: _run(sweep={"controller.force_gain": [g, g, g]})["x_s"].copy() for g in gains}
    records.release()
    failures = []

    def work(g):
        for _ in range(6):
            got = _run(sweep={"controller.force_gain": [g, g, g]})["x_s"]
            if not np.array_equal(got, want[g]):
                failures.append(g)

    threads = [threading.Thread(target=work, args=(g,)) for g in gains]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not failures


def test_section_columns_and_structural_checks_follow_each_element():
    # the per-section shortcuts of a batch's assembly (sim/assembly.py): with_seed copies share
    # their sections; an element with its own section gets its own column, in its place
    from bilateral.controllers.force_delay import initial_stiffness_state
    from bilateral.sim import assembly

    sc = bl.load_scenario("delay-step")
    other = sc.with_changes({"adaptation.initial_stiffness_n_per_m": 123.0})
    batch = [sc.with_seed(1), other, sc.with_seed(2), other.with_seed(5)]
    got = assembly.section_columns(batch, "adaptation", initial_stiffness_state)
    want = np.concatenate([initial_stiffness_state(e.adaptation) for e in batch], axis=1)
    np.testing.assert_array_equal(got, want)
    assert got.shape == (want.shape[0], 4) and not np.array_equal(got[:, 0], got[:, 1])
    assembly.check_structural([sc.with_seed(b) for b in range(3)])  # seeds differ: fine
    with pytest.raises(bl.ConfigError, match="sim.duration_s"):
        assembly.check_structural([sc.with_seed(1), sc.with_changes({"sim.duration_s": 1.0}),
                                   sc.with_seed(3)])
    with pytest.raises(bl.ConfigError, match="sim.seed"):
        assembly.check_structural([sc.with_seed(1), sc.with_seed(2)], keys=("sim.seed",))
