"""Does the compiler vectorise the batched loops? Count packed vs scalar floating-point ops.

    python bench/simd_report.py

Compiles every world's vector-chunk function (in a fresh, empty numba cache, so
that the functions are compiled in this process and can be inspected) and fresh
copies of the hand-fused batch kernels, and counts, in their machine code, the double
precision arithmetic instructions that work on whole vectors (``vmulpd``,
``vaddpd``, ... : SIMD across batch elements) and on single values (``vmulsd``,
...), and the packed share of the two. A kernel whose arithmetic is all ``*sd``
runs one batch element at a time whatever its loop order. Diagnostic only: it prints, it does not judge.
"""

from __future__ import annotations

import importlib
import os
import re
import sys
import tempfile
from pathlib import Path

# an empty cache: the world loops must compile in this process to be inspected (both names:
# bilateral's cache folder wins over numba's, and a set BILATERAL_CACHE_DIR hid the code)
os.environ["NUMBA_CACHE_DIR"] = os.environ["BILATERAL_CACHE_DIR"] = tempfile.mkdtemp(prefix="simd-report-")

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

import bilateral  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from baselines import common  # noqa: E402
from baselines import fused_numba as fz  # noqa: E402

OPS = ("add", "sub", "mul", "div", "max", "min")


def count(asm: str) -> tuple[int, int]:
    """(packed, scalar) double-precision arithmetic instructions in ``asm``."""
    packed = sum(len(re.findall(rf"\bv{op}pd\b", asm)) for op in OPS)
    scalar = sum(len(re.findall(rf"\bv{op}sd\b", asm)) for op in OPS)
    packed += len(re.findall(r"\bvfn?m(add|sub)\d+pd\b", asm))
    scalar += len(re.findall(r"\bvfn?m(add|sub)\d+sd\b", asm))
    return packed, scalar


WORLD_PRESETS = {"bilateral": "bilateral-free-contact", "grasp": "grasp-step-force",
                 "fobs": "fobs-disturbance", "network": "teleop-delay", "teleop": "compare-wall",
                 "multilateral": "multilateral-2m1s", "arm": "arm-free-contact"}
# a world with several compiled shapes names its entries per shape (the arm's: per slave joint count)
VECTOR_ENTRY = {"arm": "_vector_chunk2"}


# the worlds with a loop variant without the non-linear contact models (sim.loop.LoopSpec.variant):
# their presets run it; the whole loop is counted too, on a batch with a Hunt-Crossley wall
WHOLE_LOOP_CHANGES = {"environment.model": "hunt-crossley"}
# (a world whose walls are numbered sections: its first wall)
WHOLE_LOOP_WORLD_CHANGES = {"multilateral": {"environment.1.model": "hunt-crossley"}}


def world_asm(world: str, whole: bool = False) -> str:
    """Machine code of ``world``'s vector-chunk function, after a batch of ``LANES`` ran.

    ``whole``: the world's whole loop (a batch that needs the contact models), else the
    loop its preset runs (:func:`bilateral.sim.loop.loop_of`).
    """
    from bilateral.sim.loop import loop_of
    from bilateral.sim.simulate import expand_batch

    engine = importlib.import_module(f"bilateral.worlds.{world}")
    sc = bilateral.load_scenario(WORLD_PRESETS[world]).with_changes(
        {"sim.duration_s": 0.01,
         **(WHOLE_LOOP_WORLD_CHANGES.get(world, WHOLE_LOOP_CHANGES) if whole else {})})
    bilateral.simulate(sc, batch=engine.LANES)
    if world in VECTOR_ENTRY or not hasattr(engine, "loop_for"):
        entry = getattr(engine, VECTOR_ENTRY.get(world, "_vector_chunk"))
    else:
        entry = loop_of(engine, expand_batch(sc, engine.LANES)).vector_tasks
    sigs = entry.signatures
    if not sigs:
        raise RuntimeError("the vector chunk was loaded from a cache, not compiled here")
    return "\n".join(entry.inspect_asm(sig) for sig in sigs)


def fused_asm(sc, kernel) -> str:
    c = common.loop_constants(sc)
    P = fz.pack_batch(c, 4)
    ix, iv = common.intent(sc, 3)
    fn = njit(parallel=True)(kernel.py_func)
    out = np.zeros((len(fz.SIGNALS), 3, 4))
    fn(P, ix[None].copy(), iv[None].copy(), np.zeros(4, dtype=np.int64), 1, out,
       np.zeros(4, dtype=np.int64))
    return "\n".join(fn.inspect_asm().values())


def main() -> int:
    sc = bilateral.load_scenario("bilateral-free-contact")
    # the share of packed arithmetic, beside the counts: a kernel that loses copies of a body
    # (a run-time loop over devices where the body was unrolled) has fewer packed instructions
    # in its code without being less vectorised; the share says whether it is
    print(f"{'kernel':<48} {'packed (SIMD)':>14} {'scalar':>8} {'packed share':>13}")
    worlds = []
    for w in WORLD_PRESETS:
        has_variant = hasattr(importlib.import_module(f"bilateral.worlds.{w}"), "LOOP_LINEAR")
        worlds.append((f"world {w}: _vector_chunk" + (" (linear walls)" if has_variant else ""),
                       lambda w=w: world_asm(w)))
        if has_variant:
            worlds.append((f"world {w}: _vector_chunk (whole loop)", lambda w=w: world_asm(w, True)))
    for name, get in (*worlds,
                      ("hand-fused run_batch_elements", lambda: fused_asm(sc,
                                                                          fz.run_batch_elements)),
                      ("hand-fused run_batch_inner", lambda: fused_asm(sc, fz.run_batch_inner))):
        try:
            packed, scalar = count(get())
            share = packed / (packed + scalar) if packed + scalar else 0.0
            print(f"{name:<48} {packed:>14} {scalar:>8} {share:>12.0%}")
        except Exception as err:  # diagnostic: report and go on
            print(f"{name:<48} failed: {type(err).__name__}: {err}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
