"""The compiled SeedSequence + PCG64 are NumPy's, bit for bit (bilateral.network.pcg64)."""

from __future__ import annotations

import numpy as np
import pytest

from bilateral.network import pcg64

ENTROPIES = [
    ((5, 1), (0,)),  # a run's channel seed (sim.seed, stream), child 0
    ((0, 2), (2,)),
    (2**40 + 3, ()),  # two words, no spawn key (no padding)
    ((2**33, 7, 9, 11, 13), (1,)),  # longer than the pool
    (12345, (1, 2)),  # a grandchild
    (0, (0,)),
]


@pytest.mark.parametrize(("entropy", "spawn_key"), ENTROPIES)
def test_seeding_and_raw_words_equal_numpys(entropy, spawn_key):
    ss = np.random.SeedSequence(entropy, spawn_key=spawn_key)
    words = pcg64.entropy_words(entropy, spawn_key)
    state = np.random.PCG64(ss).state["state"]
    # seeded in a batch of rows with other entropies of other lengths (vectorised per length)
    table = np.zeros((3, pcg64.MAX_WORDS), dtype=np.uint32)
    table[1, :words.shape[0]] = words
    table[0, :3] = table[2, :6] = 7
    seeded = pcg64.seeded_states(table, np.array([3, words.shape[0], 6]))
    hi, lo, inc_hi, inc_lo = (int(w) for w in seeded[1])
    assert (hi << 64 | lo) == state["state"]
    assert (inc_hi << 64 | inc_lo) == state["inc"]
    np.testing.assert_array_equal(pcg64.raw_words(seeded[1], 2000),
                                  np.random.PCG64(ss).random_raw(2000))
    other = np.random.PCG64(np.random.SeedSequence([7] * 6)).state["state"]["state"]
    assert (int(seeded[2, 0]) << 64 | int(seeded[2, 1])) == other


@pytest.mark.parametrize("entropy", [-1, 1.5, "7", True, (3, -2), 2**600])
def test_entropy_it_does_not_handle_is_left_to_numpy(entropy):
    # None sends the schedule to NumPy's own generators (channel.delivery_plan)
    assert pcg64.entropy_words(entropy, (0,)) is None


def test_a_table_of_seeds_is_their_entropy_words_row_by_row():
    # the one-array path (tuples of one length of 32-bit ints) and the seed-by-seed path
    # (anything else, some of it not handled) give every row entropy_words gives
    for seeds in ([(b, 1) for b in range(5)] + [(0xFFFFFFFF, 2)],
                  [(3, 1), 7, (1, 2, 3, 4, 5), -1, (2**40, 1), (True, 1), 1.5]):
        words, n_words, handled = pcg64.entropy_rows(seeds, (0,))
        for r, seed in enumerate(seeds):
            want = pcg64.entropy_words(seed, (0,))
            assert handled[r] == (want is not None)
            if want is None:
                assert n_words[r] == 0 and not words[r].any()
            else:
                np.testing.assert_array_equal(words[r, :n_words[r]], want)
                assert not words[r, n_words[r]:].any()
