"""The live view of an n-peer run (``bilateral rt DEVICE multilateral-2m1s --view``): the
page shows every other device's position and force as this side received it (issue 27).

The three sides of ``multilateral-2m1s`` tick in lockstep (``tests/test_rt_multilateral.py``:
one period of delay on every link, so the payload a side uses at tick ``k`` is the one its
sender wrote at ``k - 1``), each writing its view's ring (``view/feed.py``) as the loop of
``bilateral rt`` does; the page's source reads master.1's ring.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_rt_multilateral import Lockstep, _config

from bilateral.realtime.worlds import PAYLOAD_KINDS
from bilateral.view.feed import CH, RING0, block_floats, n_channels
from bilateral.view.launch import live_meta, make_feed
from bilateral.view.sources import LiveSource

TICKS = 400


@pytest.fixture(scope="module")
def run():
    cfg = _config("multilateral-2m1s")
    steps = Lockstep(cfg)
    try:
        metas, blocks = {}, {}
        for name, side in steps.sides.items():
            metas[name] = live_meta(cfg, name)
            extra = metas[name]["extra_peers"]
            blocks[name] = np.zeros(block_floats(extra_peers=len(extra)))
            side.feed = make_feed(cfg, name, metas[name], blocks[name])  # as start_live
            assert side.feed.extra == tuple(tuple(e) for e in extra)
        steps.step(TICKS)
    finally:
        steps.close()
    return metas, blocks


def _ring(block, extra):
    n_ch = n_channels(len(extra))
    return block[RING0:].reshape(-1, n_ch)[:TICKS]


def test_every_other_device_is_a_series_of_its_own(run):
    metas, _ = run
    meta = metas["master.1"]
    assert [e[0] for e in meta["extra_peers"]] == ["master.2", "slave.1"]
    kinds = PAYLOAD_KINDS[("multilateral", "master")]
    # a roster device's payload is its role's: (x_enc, v_hat, f_hat)
    assert meta["extra_peers"][0][1:] == [kinds.index("position"), kinds.index("force")]
    charts = {c["id"]: [s["name"] for s in c["series"]] for c in LiveSource(
        np.zeros(block_floats(extra_peers=2)), meta).meta["charts"]}
    assert charts["position"] == ["x", "x_true", "x@master.2", "x@slave.1"]
    assert charts["force"] == ["f_hat", "f_true", "f@master.2", "f@slave.1"]


def test_each_peer_series_is_what_that_peer_sent_one_tick_before(run):
    metas, blocks = run
    extra = metas["master.1"]["extra_peers"]
    mine = _ring(blocks["master.1"], extra)
    source = LiveSource(blocks["master.1"], metas["master.1"])
    source.update()
    head, data = source.frame(2000)  # more columns than ticks: every sample is a column
    assert "x@slave.1" in head["series"] and data.shape[1] > 0
    for j, (name, _, _) in enumerate(extra):
        theirs = _ring(blocks[name], metas[name]["extra_peers"])
        x_col, f_col = len(CH) + 2 * j, len(CH) + 2 * j + 1
        got = ~np.isnan(mine[:, x_col])
        assert got.sum() > TICKS // 2, name  # the peer's data arrived and was shown
        k = np.flatnonzero(got)
        k = k[k >= 1]
        # one period of delay on every link: tick k shows the encoder position and the
        # force estimate the peer had at tick k - 1, bit for bit
        np.testing.assert_array_equal(mine[k, x_col], theirs[k - 1, CH["x"]])
        np.testing.assert_array_equal(mine[k, f_col], theirs[k - 1, CH["f_hat"]])
        # and the page's frame carries the series (min/max per column of the same values)
        row = data[1 + head["series"].index(f"x@{name}")]
        assert np.nanmax(row) == np.nanmax(mine[:, x_col]) and np.nanmin(row) == np.nanmin(mine[:, x_col])
