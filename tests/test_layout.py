"""The row layouts: blocks declare their rows, a layout assembles the bands (bilateral.layout)."""

from __future__ import annotations

import numpy as np
import pytest

from bilateral import devices
from bilateral.layout import Layout, declare, span
from bilateral.worlds import bilateral as bilateral_world
from bilateral.worlds import fobs as fobs_world
from bilateral.worlds import grasp as grasp_world
from bilateral.worlds import network as network_world
from bilateral.worlds import teleop as teleop_world

WORLDS = (bilateral_world, grasp_world, fobs_world, network_world, teleop_world)


def test_add_returns_absolute_rows_and_the_band():
    L = Layout("test parameters")
    a = L.add("a", declare("block a", "x", "y"))
    b = L.add("b", declare("block b", "p", ("q", 3), "r"))
    assert (a.x, a.y, a.start, a.stop) == (0, 1, 0, 2)
    assert (b.p, b.q, b.r, b.start, b.stop) == (2, 3, 6, 2, 7)
    assert L.size == 7
    assert L.table() == [("a", 0, 2), ("b", 2, 7)]
    assert span(b) == slice(2, 7)
    with pytest.raises(AttributeError):
        a.x = 5  # a band is immutable


def test_scalars_are_the_rows_of_a_band_in_order():
    L = Layout("test state")
    L.add("dev", devices.STATE)
    assert L.scalars("sample", "u", "v", "w") == (13, 14, 15)
    assert L.bands["sample"].stop == L.size == 16


@pytest.mark.parametrize("rows, message", [
    (("x", "x"), "row 'x' declared twice"),
    (("start",), "reserved"),
    (("stop",), "reserved"),
    (("_x",), "not a plain identifier"),
    (("lambda",), "not a plain identifier"),
    (("x-y",), "not a plain identifier"),
    ((("x", 0),), "width 0"),
    ((), "at least one row"),
])
def test_bad_declarations_are_refused_with_the_name(rows, message):
    with pytest.raises(ValueError, match=message) as info:
        declare("my block", *rows)
    assert str(info.value).startswith("my block: ")


def test_a_band_added_twice_is_refused():
    L = Layout("test parameters")
    L.add("motor", declare("motor", "k"))
    with pytest.raises(ValueError, match="test parameters: band 'motor' added twice"):
        L.add("motor", declare("motor", "k"))


def test_block_offsets_follow_the_declaration():
    # the block-relative constants the kernels use are the declaration's offsets
    assert devices.N_PARAMS == devices.PARAMS.size
    assert devices.P_FO_D0 - devices.P_FO_V0 == devices.PARAMS.widths[-2]
    band = devices.STATE.at(40)
    assert band.i_prev == 40 + devices.S_I_PREV and band.stop == 40 + devices.N_STATE


@pytest.mark.parametrize("world", WORLDS, ids=lambda m: m.__name__.rsplit(".", 1)[1])
def test_every_world_layout_is_contiguous_without_overlap(world):
    for layout, size in ((world.P_LAYOUT, world.N_P), (world.S_LAYOUT, world.N_S)):
        table = layout.table()
        assert table[0][1] == 0 and table[-1][2] == size == layout.size
        for (_, _, stop), (_, start, _) in zip(table[:-1], table[1:], strict=True):
            assert start == stop
        # every row belongs to exactly one band and every declared row lies inside its band
        owner = np.zeros(size, dtype=int)
        for band in layout.bands.values():
            owner[band.start:band.stop] += 1
            assert all(band.start <= r < band.stop for r in band[:-2])
        assert (owner == 1).all()


@pytest.mark.parametrize("world", WORLDS, ids=lambda m: m.__name__.rsplit(".", 1)[1])
def test_recorded_and_checked_rows_are_distinct_state_rows(world):
    rows = list(world.RECORD_ROWS)
    assert len(rows) == len(world.SIGNALS) == len(set(rows))
    assert all(0 <= r < world.N_S for r in rows)
    assert all(0 <= r < world.N_S for r in world._HEALTH_ROWS)


def test_the_two_device_worlds_share_the_prefix():
    for w in (grasp_world, network_world, teleop_world):
        assert w.P_LAYOUT.table()[:4] == bilateral_world.P_LAYOUT.table()[:4]
        assert w.S_LAYOUT.table()[:3] == bilateral_world.S_LAYOUT.table()[:3]
    for w in (network_world, teleop_world):
        assert (w.MASTER, w.SLAVE) == (bilateral_world.MASTER, bilateral_world.SLAVE)
