"""NumPy's ``SeedSequence`` and ``PCG64`` for many seeds at once, bit for bit.

Why: a batched network run draws one delay schedule per channel and element
(2000 for a batch of 1000). In NumPy each costs a ``SeedSequence``, its
``spawn``, a ``Generator`` and its draws, about 65 µs of which 45 µs are Python:
more than the whole sample loop of the batch took. Here the seeding is done for
all schedules at once in NumPy array operations (:func:`seeded_states`), and the
draws in compiled code (:func:`next_double`), in the worker threads that build
the delivery plans (:mod:`bilateral.network.channel`), so a seed gives the same
delays as :func:`bilateral.network.delay.raw_delays` (tested against NumPy for
the seeded state, the raw words and every model drawn this way).

The algorithms, as NumPy implements them (``numpy/random/bit_generator.pyx``,
``numpy/random/src/pcg64``):

* ``SeedSequence``: the entropy words (each non-negative integer as 32-bit
  words, least significant first; the run entropy padded with zeros to the pool
  size when there is a spawn key) are hashed into a pool of four 32-bit words
  (``hashmix`` / ``mix``), and ``generate_state`` hashes the pool cyclically into
  output words (two 32-bit words per 64-bit word, little end first);
* ``PCG64`` (PCG XSL-RR 128/64): the 128-bit state ``s <- s * M + inc`` (mod
  2**128), output ``rotr64(hi(s) ^ lo(s), hi(s) >> 58)`` of the state after the
  step; seeded from ``generate_state(4, uint64) = (s_hi, s_lo, i_hi, i_lo)`` by
  ``inc = (i << 1) | 1``, ``s = 0``, step, ``s += seed``, step;
* ``random()``: ``(next64 >> 11) * 2**-53``; ``uniform(low, high)``:
  ``low + (high - low) * random()``.

Only non-negative integer entropy of at most :data:`MAX_WORDS` words is taken
(the seeds of a scenario are that); anything else is drawn by NumPy itself.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic
from numpy import uint64

POOL_SIZE = 4
#: longest entropy (run entropy padded, plus the spawn key) in 32-bit words handled here
MAX_WORDS = 16

_MASK32 = uint64(0xFFFFFFFF)
_INIT_A = uint64(0x43B0D7E5)
_MULT_A = uint64(0x931E8875)
_INIT_B = uint64(0x8B51F9DD)
_MULT_B = uint64(0x58F38DED)
_MIX_MULT_L = uint64(0xCA01F9DD)
_MIX_MULT_R = uint64(0x4973F715)
_XSHIFT = uint64(16)
# PCG's default 128-bit multiplier, high and low words
_MULT_HI = uint64(0x2360ED051FC65DA4)
_MULT_LO = uint64(0x4385DF649FCCF645)
_TO_DOUBLE = 1.0 / 9007199254740992.0  # 2**-53


def entropy_words(entropy, spawn_key: Sequence[int]) -> np.ndarray | None:
    """The assembled entropy of ``SeedSequence(entropy, spawn_key=spawn_key)`` as uint32 words.

    ``None`` where this module does not handle the entropy (not a non-negative
    integer or a sequence of them, or longer than :data:`MAX_WORDS` words).
    """
    run = _int_words(entropy)
    spawn = _int_words(tuple(spawn_key))
    if run is None or spawn is None:
        return None
    if spawn and len(run) < POOL_SIZE:
        run = run + [0] * (POOL_SIZE - len(run))
    words = run + spawn
    return np.array(words, dtype=np.uint32) if len(words) <= MAX_WORDS else None


def entropy_rows(seeds: Sequence, spawn_key: Sequence[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`entropy_words` of many seeds as one table of rows.

    Returns
    -------
    words : ndarray of uint32, shape (R, MAX_WORDS)
        Row ``r``'s words are ``words[r, :n_words[r]]`` (zeros after them).
    n_words : ndarray of int64, shape (R,)
    handled : ndarray of bool, shape (R,)
        False where :func:`entropy_words` gives ``None`` (that row is all zeros).

    Notes
    -----
    Seeds that are all tuples of one length of 32-bit non-negative ``int`` (a batch's
    ``(sim.seed, stream)``) take one array operation; anything else goes seed by seed.
    (Seed by seed, a batch of 1000 cost about 6 ms of Python per channel.)
    """
    n_rows = len(seeds)
    words = np.zeros((n_rows, MAX_WORDS), dtype=np.uint32)
    spawn = _int_words(tuple(spawn_key))
    width = len(seeds[0]) if n_rows and type(seeds[0]) is tuple else -1
    run_width = max(width, POOL_SIZE) if spawn else width
    if (spawn is not None and 0 < width and run_width + len(spawn) <= MAX_WORDS
            and all(type(s) is tuple and len(s) == width for s in seeds)
            and all(type(v) is int for s in seeds for v in s)):
        table = np.array(seeds, dtype=object)
        if ((table >= 0) & (table <= 0xFFFFFFFF)).all():
            words[:, :width] = table.astype(np.uint32)
            words[:, run_width:run_width + len(spawn)] = spawn
            n = run_width + len(spawn)
            return words, np.full(n_rows, n, dtype=np.int64), np.ones(n_rows, dtype=bool)
    n_words = np.zeros(n_rows, dtype=np.int64)
    handled = np.zeros(n_rows, dtype=bool)
    for r, seed in enumerate(seeds):
        row = entropy_words(seed, spawn_key)
        if row is not None:
            words[r, :row.shape[0]] = row
            n_words[r], handled[r] = row.shape[0], True
    return words, n_words, handled


def _int_words(value) -> list[int] | None:
    if type(value) is tuple and all(type(v) is int and 0 <= v <= 0xFFFFFFFF for v in value):
        return list(value)  # the common case, a seed (sim.seed, stream): one word each
    if isinstance(value, bool | np.bool_):
        return None
    if isinstance(value, int | np.integer):
        value = int(value)
        if value < 0:
            return None
        words = [value & 0xFFFFFFFF]
        value >>= 32
        while value:
            words.append(value & 0xFFFFFFFF)
            value >>= 32
        return words
    if isinstance(value, tuple | list | np.ndarray):
        out: list[int] = []
        for v in np.asarray(value, dtype=object).ravel().tolist() if isinstance(value, np.ndarray) else value:
            w = _int_words(v)
            if w is None:
                return None
            out.extend(w)
        return out
    return None


def seeded_states(words: np.ndarray, n_words: np.ndarray) -> np.ndarray:
    """PCG64's seeded ``(state_hi, state_lo, inc_hi, inc_lo)`` for each row of entropy words.

    Parameters
    ----------
    words : ndarray of uint32, shape (R, W)
        Row ``r``'s assembled entropy is ``words[r, :n_words[r]]`` (:func:`entropy_words`).
    n_words : ndarray of int, shape (R,)

    Returns
    -------
    ndarray of uint64, shape (R, 4)

    Notes
    -----
    In NumPy, vectorised over the rows: the hash constants of ``SeedSequence``
    follow the same sequence for every entropy, so each step is one array
    operation. (Compiled, this seeding cost 0.45 s of every cold start.)
    """
    out = np.empty((words.shape[0], 4), dtype=np.uint64)
    for n in np.unique(n_words):
        rows = np.flatnonzero(n_words == n)
        out[rows] = _seed_rows(words[rows, :n].astype(np.uint64))
    return out


def _seed_rows(words: np.ndarray) -> np.ndarray:
    """:func:`seeded_states` of rows that all have ``words.shape[1]`` words (as uint64)."""
    n_rows, n = words.shape
    zero = np.zeros(n_rows, dtype=np.uint64)
    hash_const = [_INIT_A]

    def hashmix(value):
        value = (value ^ hash_const[0]) & _MASK32
        hash_const[0] = (hash_const[0] * _MULT_A) & _MASK32
        value = (value * hash_const[0]) & _MASK32
        return value ^ (value >> _XSHIFT)

    def mix(x, y):
        result = (_MIX_MULT_L * x - _MIX_MULT_R * y) & _MASK32
        return result ^ (result >> _XSHIFT)

    with np.errstate(over="ignore"):
        pool = [hashmix(words[:, i] if i < n else zero) for i in range(POOL_SIZE)]
        for i_src in range(POOL_SIZE):
            for i_dst in range(POOL_SIZE):
                if i_src != i_dst:
                    pool[i_dst] = mix(pool[i_dst], hashmix(pool[i_src]))
        for i_src in range(POOL_SIZE, n):
            for i_dst in range(POOL_SIZE):
                pool[i_dst] = mix(pool[i_dst], hashmix(words[:, i_src]))
        # generate_state(4, uint64): eight 32-bit words, little end first in each 64-bit word
        const = _INIT_B
        state = np.zeros((n_rows, 4), dtype=np.uint64)
        for i in range(8):
            data = pool[i % POOL_SIZE] ^ const
            const = (const * _MULT_B) & _MASK32
            data = (data * const) & _MASK32
            data = data ^ (data >> _XSHIFT)
            state[:, i // 2] |= data << np.uint64(32 * (i % 2))
        seed_hi, seed_lo, inc_hi, inc_lo = state.T
        inc_hi = (inc_hi << np.uint64(1)) | (inc_lo >> np.uint64(63))
        inc_lo = (inc_lo << np.uint64(1)) | np.uint64(1)
        hi, lo = _step(zero, zero, inc_hi, inc_lo)
        lo2 = lo + seed_lo
        hi = hi + seed_hi + (lo2 < lo).astype(np.uint64)
        hi, lo = _step(hi, lo2, inc_hi, inc_lo)
    return np.stack([hi, lo, inc_hi, inc_lo], axis=1)


def _step(hi, lo, inc_hi, inc_lo):
    """``s * M + inc`` modulo 2**128, as (high, low) words of uint64 arrays (for :func:`_seed_rows`;
    compiled code steps with :func:`_lcg_step`)."""
    # the high word of lo * M_lo (64 x 64 -> 128 bits) from 32-bit halves
    a_lo, a_hi = lo & _MASK32, lo >> uint64(32)
    b_lo, b_hi = _MULT_LO & _MASK32, _MULT_LO >> uint64(32)
    lh = a_lo * b_hi
    hl = a_hi * b_lo
    mid = ((a_lo * b_lo) >> uint64(32)) + (lh & _MASK32) + (hl & _MASK32)
    mulhi = a_hi * b_hi + (lh >> uint64(32)) + (hl >> uint64(32)) + (mid >> uint64(32))
    new_hi = mulhi + lo * _MULT_HI + hi * _MULT_LO
    new_lo = lo * _MULT_LO
    out_lo = new_lo + inc_lo
    return new_hi + inc_hi + uint64(out_lo < new_lo), out_lo


_MULT_128 = (int(_MULT_HI) << 64) | int(_MULT_LO)


@intrinsic
def _lcg_step(typingctx, hi, lo, inc_hi, inc_lo):
    """``s * M + inc`` modulo 2**128 in compiled code, as ``(high, low)`` words.

    The state as LLVM's 128-bit integer: one 64 x 64 -> 128-bit multiply and two 64-bit
    ones, where :func:`_step`'s 32-bit halves take a dozen operations in a chain (the
    draws of the delivery plans ran about twice as fast; and numba types and lowers one
    call instead of those operations at every cold compile). Equal to :func:`_step`
    (tested through :func:`raw_words` against NumPy's PCG64).
    """
    if not all(t == types.uint64 for t in (hi, lo, inc_hi, inc_lo)):
        return None
    sig = types.UniTuple(types.uint64, 2)(types.uint64, types.uint64, types.uint64, types.uint64)

    def codegen(context, builder, signature, args):
        wide, word = ir.IntType(128), ir.IntType(64)
        shift = ir.Constant(wide, 64)

        def join(high, low):
            return builder.or_(builder.shl(builder.zext(high, wide), shift), builder.zext(low, wide))

        state = builder.add(builder.mul(join(args[0], args[1]), ir.Constant(wide, _MULT_128)),
                            join(args[2], args[3]))
        high = builder.trunc(builder.lshr(state, shift), word)
        return context.make_tuple(builder, signature.return_type, (high, builder.trunc(state, word)))

    return sig, codegen


@njit(inline="always", cache=True)
def next64(hi, lo, inc_hi, inc_lo):
    """One step and its 64-bit output: ``(word, hi, lo)`` (XSL-RR of the new state)."""
    hi, lo = _lcg_step(hi, lo, inc_hi, inc_lo)
    x = hi ^ lo
    rot = hi >> uint64(58)
    return (x >> rot) | (x << ((uint64(64) - rot) & uint64(63))), hi, lo


@njit(inline="always", cache=True)
def next_double(hi, lo, inc_hi, inc_lo):
    """``Generator.random()``: ``(next64 >> 11) * 2**-53`` in [0, 1); ``(u, hi, lo)``."""
    word, hi, lo = next64(hi, lo, inc_hi, inc_lo)
    return float(word >> uint64(11)) * _TO_DOUBLE, hi, lo


@njit(cache=True)
def raw_words(state, n):
    """The first ``n`` outputs of a PCG64 seeded as ``state`` (:func:`seeded_states`; for tests)."""
    hi, lo, inc_hi, inc_lo = state[0], state[1], state[2], state[3]
    out = np.empty(n, dtype=np.uint64)
    for i in range(n):
        out[i], hi, lo = next64(hi, lo, inc_hi, inc_lo)
    return out
