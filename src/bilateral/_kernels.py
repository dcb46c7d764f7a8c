"""Small numeric kernels shared by the blocks.

Written as selects (``a if cond else b``) rather than ``min``/``max``: numba lowers
the builtins to calls with branches that keep LLVM from vectorising the batch loop;
selects become packed compare-and-blend instructions. For finite arguments the
results are those of ``min(max(x, lo), hi)``.
"""

from __future__ import annotations

from numba import njit


@njit(inline="always", cache=True)
def clip(x: float, lo: float, hi: float) -> float:
    """``x`` limited to ``[lo, hi]`` (``lo <= hi``)."""
    x = lo if x < lo else x
    return hi if x > hi else x


@njit(inline="always", cache=True)
def smaller(a: float, b: float) -> float:
    """``min(a, b)`` as a select."""
    return a if a < b else b
