"""Out-of-line phases (``sim/outline.py``) compute what the inlined phase computes, bit for bit.

The wrapper only changes how the chunk's arrays reach the phase (out of line, seen with
literal strides); the arithmetic per element is the phase's own, so the results are equal
as bytes, on the vector path (``LANES`` lanes) and the one-lane path. A wrong lane count
is refused in one line instead of a strided view past the array's end.
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from bilateral.sim._shared import LANES
from bilateral.sim.outline import outlined_lanes, outlined_physics


@njit(inline="always")
def _step(p, s, lanes):
    # a division and a square root: IEEE results, the same inlined or out of line
    for i in range(lanes):
        s[2, i] = np.sqrt(p[0, i] * s[0, i] * s[0, i] + 1.0) / (p[1, i] - s[1, i])


@njit(inline="always")
def _physics(p, s, lanes, n_sub, dt, rows):
    for _ in range(n_sub):
        for i in range(lanes):
            s[1, i] += dt * (p[0, i] - p[1, i] * s[0, i])
            s[0, i] += dt * s[1, i]


# one per path, as the arm world builds them (a compiled function reads globals, not a dict)
_STEP_V, _STEP_1 = outlined_lanes(_step, LANES), outlined_lanes(_step, 1)
_PHYS_V, _PHYS_1 = outlined_physics(_physics, LANES), outlined_physics(_physics, 1)


@njit(error_model="numpy")  # as the sample loops' entries
def _both_out(p, s, n_sub, dt, lanes):
    if lanes == LANES:
        _STEP_V(p, s, LANES)
        _PHYS_V(p, s, LANES, n_sub, dt, ())
    else:
        _STEP_1(p, s, 1)
        _PHYS_1(p, s, 1, n_sub, dt, ())


@njit(error_model="numpy")  # as the sample loops' entries
def _both_in(p, s, n_sub, dt, lanes):
    _step(p, s, lanes)
    _physics(p, s, lanes, n_sub, dt, ())


def _arrays(lanes):
    rng = np.random.default_rng(7)
    p = rng.uniform(0.5, 2.0, (2, lanes))
    s = rng.uniform(-1.0, 1.0, (3, lanes))
    s[1, 0] = p[1, 0]  # a division by zero: inf, as the inlined phase gives
    return p, s


@pytest.mark.parametrize("lanes", [LANES, 1])
def test_out_of_line_phase_equals_the_inlined_bit_for_bit(lanes):
    p, s_in = _arrays(lanes)
    s_out = s_in.copy()
    _both_in(p, s_in, 5, 1e-3, lanes)
    _both_out(p, s_out, 5, 1e-3, lanes)
    assert np.isinf(s_out[2, 0])
    assert s_out.tobytes() == s_in.tobytes()


def test_a_chunk_of_another_lane_count_is_refused():
    p, s = _arrays(LANES - 1)
    with pytest.raises(ValueError, match="lanes"):
        _STEP_V(p, s, LANES)
