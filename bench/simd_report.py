"""Does the compiler vectorise the batched loops? Count packed vs scalar floating-point ops.

    python bench/simd_report.py

Compiles fresh (uncached) copies of the engine's ``run_bilateral`` and of the
hand-fused batch kernels and counts, in their machine code, the double
precision arithmetic instructions that work on whole vectors (``vmulpd``,
``vaddpd``, ... : SIMD across batch elements) and on single values (``vmulsd``,
...). A kernel whose arithmetic is all ``*sd`` runs one batch element at a time
whatever its loop order. Diagnostic only: it prints, it does not judge.
"""

from __future__ import annotations

import importlib
import re
import sys
from pathlib import Path

import numpy as np
from numba import njit

import bilateral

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


def engine_asm(sc) -> str:
    simulate_mod = importlib.import_module("bilateral.sim.simulate")
    engine = importlib.import_module("bilateral.sim.engine")
    a = simulate_mod.assemble(simulate_mod.expand_batch(sc, 4))
    fn = njit(parallel=True)(engine.run_bilateral.py_func)  # uncached: inspectable
    out = np.zeros((len(engine.SIGNALS), a["t"].shape[0], 4))
    z = np.zeros(4, dtype=np.int64)
    fn(a["P"], a["S"], a["intent_x"], a["intent_v"], a["intent_row"], sc.sim.period_s,
       sc.sim.substeps, 1, 1.0, 20.0, engine.RECORD_ROWS, out, z.copy(), z.copy(), np.zeros(4),
       z.copy(), 0, 2)
    return "\n".join(fn.inspect_asm().values())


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
    print(f"{'kernel':<48} {'packed (SIMD)':>14} {'scalar':>8}")
    for name, get in (("engine run_bilateral", lambda: engine_asm(sc)),
                      ("hand-fused run_batch_elements", lambda: fused_asm(sc,
                                                                          fz.run_batch_elements)),
                      ("hand-fused run_batch_inner", lambda: fused_asm(sc, fz.run_batch_inner))):
        try:
            packed, scalar = count(get())
            print(f"{name:<48} {packed:>14} {scalar:>8}")
        except Exception as err:  # diagnostic: report and go on
            print(f"{name:<48} failed: {type(err).__name__}: {err}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
