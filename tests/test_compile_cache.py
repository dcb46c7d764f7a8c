"""The compiled loops are never stale: a kernel edit invalidates every loop that inlines it.

numba keys its cache on a function's own file; the loops inline kernels from other
files. ``bilateral._compile_cache`` keys the cache directory on every kernel source.
This test edits one constant of the DOB (``observers/dob.py``, inlined into the
``fobs`` world's loop) in a temporary copy of the package and runs the same scenario
before and after, sharing one cache folder, with no manual clearing.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import bilateral

SCRIPT = """
import json, os, bilateral as bl
from bilateral.worlds import fobs as fobs_world
sc = bl.load_scenario("fobs-disturbance").with_changes({"sim.duration_s": 0.05})
traj = bl.simulate(sc)
hits = sum(sum(f.stats.cache_hits.values()) for f in (fobs_world._one_lane,))
print(json.dumps({"d_dob": float(traj["d_dob"].sum()), "hits": hits,
                  "cache": os.environ["NUMBA_CACHE_DIR"], "file": bl.__file__}))
"""

ORIGINAL = "return pole * d_prev + (1.0 - pole) * d_raw"
EDITED = "return pole * d_prev + (1.0 - pole) * 2.0 * d_raw"


def _run(pkg_root: Path, cache: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(pkg_root), "NUMBA_CACHE_DIR": str(cache)}
    env.pop("BILATERAL_CACHE_DIR", None)
    done = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True,
                          timeout=300, check=True)
    result = json.loads(done.stdout.strip().splitlines()[-1])
    result["notices"] = [line for line in done.stderr.splitlines() if "compiling" in line]
    return result


def test_kernel_edit_recompiles_without_clearing_the_cache(tmp_path):
    pkg = tmp_path / "pkg"
    shutil.copytree(Path(bilateral.__file__).parent, pkg / "bilateral",
                    ignore=shutil.ignore_patterns("__pycache__"))
    cache = tmp_path / "cache"
    first = _run(pkg, cache)
    assert Path(first["file"]).is_relative_to(pkg), "the copy, not the installed package, ran"
    # the first compile says so, in one line, with an estimate
    assert len(first["notices"]) == 1
    assert "fobs world's single-run loop" in first["notices"][0] and " s on 2 cores" in first["notices"][0]
    again = _run(pkg, cache)
    assert again["notices"] == [], "a cached loop is loaded silently"
    assert again["d_dob"] == first["d_dob"]
    assert again["hits"] >= 1, "an unchanged package must reuse its compiled loop"
    assert again["cache"] == first["cache"]

    dob = pkg / "bilateral" / "observers" / "dob.py"
    text = dob.read_text()
    assert text.count(ORIGINAL) == 1
    dob.write_text(text.replace(ORIGINAL, EDITED))
    edited = _run(pkg, cache)
    assert edited["cache"] != first["cache"], "the edit must select a new cache directory"
    assert edited["hits"] == 0
    assert len(edited["notices"]) == 1, "a new cache compiles again, and says so"
    # the disturbance is estimated twice as large: the new kernel ran, not the cached one
    assert edited["d_dob"] != first["d_dob"]
    assert abs(edited["d_dob"] - 2.0 * first["d_dob"]) < 1e-6 * abs(first["d_dob"]) + 1e-9


def test_cache_key_ignores_the_command_line_layer(tmp_path):
    from bilateral import _compile_cache

    pkg = tmp_path / "bilateral"
    shutil.copytree(Path(bilateral.__file__).parent, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    key = _compile_cache.source_key(pkg)
    (pkg / "cli.py").write_text((pkg / "cli.py").read_text() + "\n# edited\n")
    assert _compile_cache.source_key(pkg) == key
    (pkg / "filters.py").write_text((pkg / "filters.py").read_text() + "\n# edited\n")
    assert _compile_cache.source_key(pkg) != key


def test_the_inliner_patch_is_applied_to_this_numba():
    # the shared-memo block copy (bilateral._numba_inline) halves cold compiles; if a numba
    # release changes the inliner, the patch is skipped and this test says so, so that
    # someone looks at the compile times (the golden test keeps the results either way)
    from numba.core import inline_closurecall

    from bilateral import _numba_inline

    assert _numba_inline.INSTALLED
    assert getattr(inline_closurecall.InlineWorker.inline_ir, "_bilateral_shared_memo", False)
    assert _numba_inline.install() is True  # idempotent
