"""Out-of-line compiled phases: a big per-sample phase as a function of its own.

A world's chunk inlines every kernel into one compiled function, and LLVM's time on a
function grows faster than linearly with its size. A phase that is a large share of it
(an arm's plant sub-step, its kinematics, its actuation) can instead be its own compiled
function, called once per sample, holding its own lane loop over the chunk's private
``(rows, LANES)`` arrays: numba types and lowers it once per signature and LLVM optimises
it alone (``bench/README.md``, "Cold compile").

Such a function receives the chunk's arrays as arguments, so LLVM no longer sees that
they are distinct allocations and guards each vector loop with run-time overlap checks
(or gives it up when the rows are many); :func:`outlined` compiles it with numba's
``noalias`` flag (LLVM's ``noalias`` on every pointer argument), true here since ``p``
and ``s`` are the chunk's two private copies, so its lane loops vectorise as the inlined
ones did. The arithmetic per element is unchanged (no fast-math), so every result keeps
its bits (``tests/test_golden.py``).
"""

from __future__ import annotations

from numba import njit
from numba.core.compiler import Compiler
from numpy.lib.stride_tricks import as_strided


class _NoAliasCompiler(Compiler):
    """numba's default pipeline with ``flags.noalias`` set (not a ``jit`` option of its own)."""

    def __init__(self, typingctx, targetctx, library, args, return_type, flags, locals):
        flags = flags.copy()
        flags.noalias = True
        super().__init__(typingctx, targetctx, library, args, return_type, flags, locals)


def outlined(fn):
    """``fn`` as an out-of-line compiled function whose array arguments do not overlap.

    The flags of the sample loops' entries (``error_model="numpy"``: a division by zero is
    IEEE's, not an exception, as in the inlined phase; ``nogil``). Every array ``fn`` takes
    must be distinct from the others it takes (the chunk's ``p`` and ``s``).
    """
    return njit(error_model="numpy", nogil=True, pipeline_class=_NoAliasCompiler)(fn)


def _views(lanes: int):
    """``views(p, s)``: ``p`` and ``s`` as ``(rows, lanes)`` arrays of constant strides.

    Inside an out-of-line function the chunk's arrays have run-time shapes, so every row's
    address is ``base + row * stride`` with a run-time stride, held across the lane loop: in
    a phase of many rows (an arm's plant) that measured about 30 % slower than the inlined
    phase, whose strides LLVM knew. The same C-ordered memory seen with the literal
    ``(rows, lanes)`` shape and strides makes each row's address a constant offset again.
    """
    stride = 8 * lanes  # float64 rows of ``lanes`` elements, C order (sim._shared.chunk_copy)

    @njit(inline="always")
    def views(p, s):
        # the views below are only those arrays if they are C-ordered (rows, lanes) float64
        if (p.shape[1] != lanes or s.shape[1] != lanes or p.strides[0] != stride or p.strides[1] != 8
                or s.strides[0] != stride or s.strides[1] != 8):
            raise ValueError("out-of-line phase: the chunk's arrays are not C-ordered (rows, lanes)")
        return (as_strided(p, shape=(p.shape[0], lanes), strides=(stride, 8)),
                as_strided(s, shape=(s.shape[0], lanes), strides=(stride, 8)))

    return views


def outlined_lanes(step, lanes: int):
    """``step(p, s, lanes)`` (a phase with its own lane loop) out of line, for chunks of ``lanes``.

    Returns an inlinable ``step(p, s, lanes)`` that calls the out-of-line function; its
    ``lanes`` argument must equal the ``lanes`` given here (the chunk runner of one path:
    ``LANES`` for the vector path, 1 for the one-lane path).
    """
    views = _views(lanes)

    @outlined
    def run(p, s):
        pv, sv = views(p, s)
        step(pv, sv, lanes)

    @njit(inline="always")
    def call(p, s, n):
        run(p, s)

    return call


def outlined_physics(physics, lanes: int):
    """A physics phase ``physics(p, s, lanes, n_sub, dt, rows)`` out of line, as :func:`outlined_lanes`."""
    views = _views(lanes)

    @outlined
    def run(p, s, n_sub, dt):
        pv, sv = views(p, s)
        physics(pv, sv, lanes, n_sub, dt, ())

    @njit(inline="always")
    def call(p, s, n, n_sub, dt, rows):
        run(p, s, n_sub, dt)

    return call
