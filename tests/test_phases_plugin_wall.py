"""The physics phase with a plug-in environment law: which body a chunk runs, and its bits.

A wall with plug-in laws (:attr:`bilateral.sim.phases.Wall.laws`) selects a law's force per
lane in every body of :func:`~bilateral.sim.phases.physics_phase`, the linear one included:
a chunk whose lanes are linear walls or plug-ins runs the linear body (no power function),
and only a built-in non-linear model (Hunt-Crossley, layered, a table) on some lane sends the
chunk to the contact models' body. Both bodies must give a plug-in lane the same bits: the
law's force, kept push-only, through the same motor sub-step. Built here on the teleop
world's roster with a law of this file's own (a linear spring-damper with its own band), so
that one small phase compiles (no world loop): the checks are exact (equal bits), no
tolerance to choose.
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

import bilateral as bl
from bilateral.plants.environment import MODEL_HUNT_CROSSLEY, MODEL_LINEAR, MODEL_TABLE
from bilateral.sim import phases
from bilateral.worlds import teleop as world

LANES = 4
N_SUB, DT = 10, 1e-4
# the plug-in's code in the wall's model row (after the built-in models' 0..3) and its band
CODE = 4.0
K_ROW, D_ROW = world.N_P, world.N_P + 1


@njit(inline="always")
def spring_damper(p, c, i, penetration_m, velocity_m_s):
    """``k p + d ṗ`` from the law's own band (rows ``c``, ``c + 1``): the linear wall again."""
    return p[c, i] * penetration_m + p[c + 1, i] * velocity_m_s


LAWS = ((world.WALL_P.model, CODE, spring_damper, K_ROW),)
_HAND = phases.Hand(world.OPER_P.start, world.X_INT, world.V_INT, world.F_OP_SUM)
_PLUGGED = phases.physics_phase((world.MASTER, world.SLAVE),
                                (_HAND, phases.Wall(world.WALL_P.start, world.F_ENV_SUM, LAWS)))
_NONLINEAR = phases._wall_nonlinear(phases.Wall(world.WALL_P.start, world.F_ENV_SUM, LAWS))


@njit
def _physics(p, s):
    _PLUGGED(p, s, LANES, N_SUB, DT, ())


@njit
def _nonlinear(p):
    return _NONLINEAR(p, LANES)


@pytest.fixture(scope="module")
def chunk():
    """``(p, s)`` of four equal lanes of teleop-pp, the slave 1 mm into its wall and moving in."""
    sc = bl.load_scenario("teleop-pp").with_changes({"environment.position_m": 0.0})
    a = world.assemble_teleop([sc])
    p = np.zeros((world.N_P + 2, LANES))
    p[:world.N_P] = a["P"][:, :1]
    p[K_ROW], p[D_ROW] = p[world.WALL_P.stiffness], p[world.WALL_P.damping]
    s = np.repeat(a["S"][:, :1], LANES, axis=1)
    s[world.X_S], s[world.V_S] = 1e-3, 0.01
    s[world.SLAVE.dev_s.i_prev] = 0.5
    return p, s


def _models(p, models):
    q = p.copy()
    q[world.WALL_P.model] = models
    return q


def _run(p, s):
    s = s.copy()
    _physics(p, s)
    return s


@pytest.mark.parametrize("models, expected", [
    ((MODEL_LINEAR,) * 4, False),
    ((MODEL_LINEAR, CODE, CODE, MODEL_LINEAR), False),  # plug-ins count as linear
    ((CODE, MODEL_HUNT_CROSSLEY, MODEL_LINEAR, CODE), True),
    ((CODE, CODE, MODEL_TABLE, CODE), True)])
def test_only_a_builtin_nonlinear_model_sends_a_chunk_to_the_contact_body(chunk, models, expected):
    p, _ = chunk
    assert _nonlinear(_models(p, np.array(models))) is expected


def test_a_plugin_lane_has_the_linear_walls_bits_in_either_body(chunk):
    p, s = chunk
    linear = _run(_models(p, np.full(LANES, MODEL_LINEAR)), s)
    rows = (world.X_S, world.V_S, world.F_ENV_SUM)
    # the wall pushed: the check compares forces, not two zeros
    assert np.all(linear[world.F_ENV_SUM] > 1.0)
    # linear body: plug-in lanes beside linear ones
    mixed = _run(_models(p, np.array([MODEL_LINEAR, CODE, MODEL_LINEAR, CODE])), s)
    # contact body: a Hunt-Crossley lane in the chunk
    contact = _run(_models(p, np.array([CODE, MODEL_HUNT_CROSSLEY, MODEL_LINEAR, CODE])), s)
    for r in rows:
        np.testing.assert_array_equal(mixed[r], linear[r])
        np.testing.assert_array_equal(contact[r][[0, 2, 3]], linear[r][[0, 2, 3]])
    assert contact[world.F_ENV_SUM, 1] != linear[world.F_ENV_SUM, 1]  # Hunt-Crossley's own force


def test_the_linear_body_reads_the_laws_own_band(chunk):
    p, s = chunk
    q = _models(p, np.array([MODEL_LINEAR, CODE, MODEL_LINEAR, CODE]))
    q[K_ROW, 3] *= 2.0  # lane 3's law: twice the stiffness (a force the linear wall cannot give)
    out = _run(q, s)
    np.testing.assert_array_equal(out[world.F_ENV_SUM, 1], out[world.F_ENV_SUM, 0])
    assert out[world.F_ENV_SUM, 3] > out[world.F_ENV_SUM, 1]
