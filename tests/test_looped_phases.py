"""The run-time loops that replace unrolled copies (issue 22: the cold compile) keep their rows.

The looped sensing (:func:`bilateral.sim.phases.sense_phase` ``looped=True``) and the
multilateral world's per-device and per-link loops (:mod:`bilateral.worlds.multilateral_loops`)
compute each device's rows from the loop index; these tests check that arithmetic against
the rows the layouts placed, for every shape the world allows (no compile), and the looped
sensing against the unrolled one with the functional observer on (one small compile). That the
looped chunks give the same bits as the unrolled ones is ``tests/test_golden.py`` (every
multilateral preset, single and batched).
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit
from test_roster import _filled, _trio_world

import bilateral as bl
from bilateral import devices
from bilateral.layout import Layout
from bilateral.sim.phases import evenly_spaced, sense_phase
from bilateral.sim.roster import PAIR, Device, Roster
from bilateral.worlds import multilateral as ml
from bilateral.worlds.multilateral_loops import _rows, link_ends


def _placed(*devices: Device):
    return Roster(*devices).place(Layout("p"), Layout("s"))


def _joints(devs):
    return [j for d in devs for j in d.joints]


def test_a_rosters_joints_are_evenly_spaced_and_the_loop_reproduces_every_joints_rows():
    devs = _placed(Device("master", joints=2), Device("slave", joints=3))
    joints = _joints(devs)
    first, step = evenly_spaced(joints)
    assert [tuple(f + m * d for f, d in zip(first, step, strict=True)) for m in range(len(joints))] \
        == [j.sense_rows for j in joints]
    # x and v interleave per joint (x_0, v_0, x_1, ...): the true-motion rows step by 2
    assert step[2] == step[3] == 2


def test_the_looped_sensing_is_the_unrolled_sensing_bit_for_bit_functional_observer_included():
    """Two devices, the second with the functional observer as its velocity and disturbance
    source on every lane (the arm and multilateral presets of the golden test select none)."""
    P, S, rows, oper, wall, _ = _trio_world()
    p, s = _filled(P, S, rows, oper, wall)
    pair = rows[:2]
    p[pair[1].dev_p.start + devices.P_FOBS_VELOCITY] = 1.0
    p[pair[1].dev_p.start + devices.P_FOBS_DISTURBANCE] = 1.0
    unrolled, looped = sense_phase(pair), sense_phase(pair, looped=True)

    @njit
    def both(p, s_unrolled, s_looped):
        for _ in range(3):  # three samples: the observers' filters carry state between them
            unrolled(p, s_unrolled, 4, True)
            looped(p, s_looped, 4, True)

    a, b = s.copy(), s.copy()
    both(p, a, b)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, s), "sensing changed nothing: the test checks nothing"


def test_uneven_rows_fall_back_to_the_unrolled_form():
    joints = _joints(PAIR.place(Layout("p"), Layout("s")))
    assert evenly_spaced(joints) is not None
    assert evenly_spaced(joints[:1]) is None  # one joint: nothing to loop over
    assert evenly_spaced([joints[1], joints[0]]) is not None  # reversed: still a constant step
    assert evenly_spaced([joints[0], joints[1], joints[1]]) is None


@pytest.mark.parametrize("n", range(2, ml.MAX_DEVICES + 1))
def test_link_ends_decode_every_link_of_the_shapes_order(n):
    masters = n // 2
    sh = ml.shape(masters, n - masters)
    assert [link_ends.py_func(link, n) for link in range(len(sh.link_pairs))] == list(sh.link_pairs)


@pytest.mark.parametrize(("masters", "slaves", "held"), [(1, 1, False), (2, 1, False), (1, 2, True),
                                                        (3, 3, False)])
def test_the_loops_rows_are_each_devices_placed_rows(masters, slaves, held):
    sh = ml.shape(masters, slaves, held)
    r = _rows(sh)
    n = sh.n
    for d, dev in enumerate(sh.devs):
        assert r["ds0"] + d * r["ds_step"] == dev.dev_s.start
        assert r["dp0"] + d * r["dp_step"] == dev.dev_p.start
        assert r["view0"] + d * 3 * n == sh.view[d].x
        assert r["a0"] + d == sh.a_ref[d]
    assert [r["seq0"] + link for link in range(len(sh.link_pairs))] == list(sh.seq)


def test_a_shape_whose_rows_are_not_evenly_spaced_is_refused_in_one_line():
    sh = ml.shape(2, 1)

    class Moved:  # the shape with its second view moved by a row
        def __getattr__(self, name):
            return getattr(sh, name)

        view = (sh.view[0], sh.view[1]._replace(x=sh.view[1].x + 1), sh.view[2])

    with pytest.raises(ValueError, match=r"^multilateral: the view rows .* are not 9 apart$"):
        _rows(Moved())


def test_a_batch_of_linear_walls_runs_the_loop_without_the_contact_models():
    sc = bl.load_scenario("multilateral-2m1s")
    assert ml.loop_for([sc]).variant == "linear walls"
    assert ml.loop_for([sc]).vector_tasks is ml._vector_chunk_linear
    soft = sc.with_changes({"environment.1.model": "hunt-crossley"})
    assert ml.loop_for([sc, soft]).variant == ""
    assert ml.loop_for([sc, soft]).vector_tasks is ml._vector_chunk
    held = ml.shape(1, 2, True)
    assert ml.loop(1, 2, True, True).vector_tasks is ml._vector_chunk_12h  # no walls: one loop
    assert held.run_chunk_linear is None
