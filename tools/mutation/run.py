"""Mutation harness: apply one physically meaningful change at a time and run the tests that should catch it.

Each mutant (``mutants.py``) is applied to a fresh copy of ``src/`` in a temporary
directory (the working tree is never touched), then the mutant's test files (from a snapshot
of tests/ taken when the run starts) run
against that copy (``PYTHONPATH`` points at it) with a fresh ``NUMBA_CACHE_DIR``:
numba's cache is keyed on the file that holds a compiled loop, not on the files it
inlines, so a cache shared between mutants would test old compiled code.

A mutant is *killed* when pytest fails, *survived* when it passes. The golden digests
(``tests/test_golden.py``) fail on any change of a simulation, right or wrong, so they
never count as a kill: they are left out of the first run, and run only for a mutant
that survived it (where the mutant names them, or every survivor with
``--probe-golden``); a mutant that only they kill is *killed by digest only*, and
counts as a survivor. An edit whose original text is not found exactly once stops the
harness with an error (a mutant that silently did not apply would read as "survived"
or, worse, as "killed" for an unrelated reason).

Usage (from the repository root)::

    python tools/mutation/run.py                  # every mutant, sequentially
    python tools/mutation/run.py dob-sign rfob-friction
    python tools/mutation/run.py --list
    python tools/mutation/run.py --check          # only verify that every edit applies
    python tools/mutation/run.py --table docs/mutation-table.md
    python tools/mutation/run.py rfob-friction --tests tests/test_transparency.py::test_x
    python tools/mutation/run.py --probe-golden   # survivors also against the digests
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from mutants import MUTANTS, Mutant  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


class MutantDoesNotApply(RuntimeError):
    """An edit's original text is not in its file exactly once."""


def apply(mutant: Mutant, src: Path) -> None:
    """Apply every edit of ``mutant`` to the copy of the package under ``src``."""
    for edit in mutant.edits:
        path = src / edit.file
        text = path.read_text()
        count = text.count(edit.original)
        if count != 1:
            raise MutantDoesNotApply(
                f"mutant {mutant.name!r}: the original text occurs {count} times in {edit.file} "
                f"(must be exactly once): {edit.original!r}")
        path.write_text(text.replace(edit.original, edit.replacement))


# what a test run needs besides the package: a snapshot, so that editing the working tree
# while a long run is under way cannot change what the later mutants are run against
SNAPSHOT = ("tests", "examples", "pyproject.toml")


def copy_package(tmp: Path) -> Path:
    """A copy of ``src/`` under ``tmp`` without compiled caches."""
    dest = tmp / "src"
    shutil.copytree(ROOT / "src", dest, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    return dest


def snapshot_tests(dest: Path) -> Path:
    """Copy the tests, examples and pytest configuration to ``dest`` (the root the mutants run in)."""
    for name in SNAPSHOT:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(src, dest / name)
    return dest


GOLDEN = "tests/test_golden.py"
DIGEST_ONLY = "killed by digest only"


def _is_golden(node: str) -> bool:
    return node.split("::")[0].rstrip("/") == GOLDEN


def _pytest(python: str, nodes, tests_root: Path, env: dict, timeout_s: float) -> tuple[int, str]:
    """One pytest run (stop at the first failure); its exit code (-1: timeout) and output."""
    cmd = [python, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "--no-header", "-rf", *nodes]
    try:
        proc = subprocess.run(cmd, cwd=tests_root, env=env, capture_output=True, text=True,
                              timeout=timeout_s)
        return proc.returncode, proc.stdout + proc.stderr
    except subprocess.TimeoutExpired as exc:
        return -1, (exc.stdout or "") if isinstance(exc.stdout, str) else ""


def run_one(mutant: Mutant, python: str, timeout_s: float, tests_root: Path,
            probe_golden: bool = False) -> dict:
    """Apply ``mutant`` to a temporary copy and run its tests; the outcome and wall time.

    The mutant's tests other than the golden digests run first (``--ignore`` keeps the
    digests out of a folder named whole); only if they all pass do the digests run
    (those the mutant names, or the whole file with ``probe_golden``), and a failure there
    is :data:`DIGEST_ONLY`, not a kill.
    """
    physics = [t for t in mutant.tests if not _is_golden(t)]
    golden = [t for t in mutant.tests if _is_golden(t)] or ([GOLDEN] if probe_golden else [])
    with tempfile.TemporaryDirectory(prefix="bilateral-mutant-") as tmp_name:
        tmp = Path(tmp_name)
        src = copy_package(tmp)
        apply(mutant, src)
        env = dict(os.environ)
        env["PYTHONPATH"] = str(src)
        env["NUMBA_CACHE_DIR"] = str(tmp / "numba-cache")
        env["BILATERAL_CACHE_DIR"] = str(tmp / "numba-cache")   # the package's own cache root, if it has one
        env["MPLBACKEND"] = "Agg"
        start = time.monotonic()
        code, out = 0, ""
        if physics:
            code, out = _pytest(python, [*physics, f"--ignore={GOLDEN}"], tests_root, env, timeout_s)
        digest = False
        if code == 0 and golden:
            code, out = _pytest(python, golden, tests_root, env, timeout_s)
            digest = code == 1
        wall = time.monotonic() - start
    failed = re.findall(r"^FAILED (\S+)", out, flags=re.M)
    if code == 0:
        outcome = "survived"
    elif code == 1:
        outcome = DIGEST_ONLY if digest else "killed"
    elif code == -1:
        outcome = "timeout"
    else:  # collection errors, usage errors: the mutant broke the import, not a test
        outcome = f"error (pytest exit {code})"
    return {"name": mutant.name, "outcome": outcome, "wall_s": wall,
            "killed_by": failed[0] if failed else "", "tail": out[-2000:]}


def table(results: list[dict]) -> str:
    rows = ["| mutant | file | change | why it is wrong | result | killed by | wall s |",
            "|---|---|---|---|---|---|---|"]
    by_name = {m.name: m for m in MUTANTS}
    for r in results:
        m = by_name[r["name"]]
        files = ", ".join(sorted({e.file for e in m.edits}))
        killer = r["killed_by"].replace("|", "\\|") or m.equivalent or ""
        rows.append(f"| `{m.name}` | {files} | {m.change} | {m.why} | {r['outcome']} | {killer} "
                    f"| {r['wall_s']:.0f} |")
    return "\n".join(rows) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="mutants to run (default: all)")
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    parser.add_argument("--check", action="store_true",
                        help="only check that every edit applies exactly once")
    parser.add_argument("--table", type=Path, help="also write the result table (Markdown) here")
    parser.add_argument("--timeout-s", type=float, default=900.0, help="per mutant")
    parser.add_argument("--probe-golden", action="store_true",
                        help="run the golden digests on every survivor (a kill there is reported "
                             "as 'killed by digest only', still a survivor)")
    parser.add_argument("--tests", nargs="+", metavar="NODE",
                        help="run these tests instead of each mutant's own (e.g. to see whether "
                             "one particular test kills it)")
    args = parser.parse_args(argv)
    known = {m.name for m in MUTANTS}
    unknown = [n for n in args.names if n not in known]
    if unknown:
        print(f"unknown mutant(s): {', '.join(unknown)}; --list shows them", file=sys.stderr)
        return 2
    chosen = [m for m in MUTANTS if not args.names or m.name in args.names]
    if args.tests:
        chosen = [dataclasses.replace(m, tests=tuple(args.tests)) for m in chosen]
    if args.list:
        for m in chosen:
            print(f"{m.name:28s} {m.change}")
        return 0
    with tempfile.TemporaryDirectory(prefix="bilateral-mutant-check-") as tmp:
        for m in chosen:                        # fail loudly before spending any time
            apply(m, copy_package(Path(tmp) / m.name))
    if args.check:
        print(f"all {len(chosen)} mutants apply")
        return 0
    results = []
    total = time.monotonic()
    tests_dir = tempfile.TemporaryDirectory(prefix="bilateral-mutant-tests-")
    tests_root = snapshot_tests(Path(tests_dir.name))
    for m in chosen:
        r = run_one(m, sys.executable, args.timeout_s, tests_root, args.probe_golden)
        results.append(r)
        print(f"{r['outcome']:9s} {r['wall_s']:6.0f} s  {m.name:30s} {r['killed_by']}", flush=True)
        if args.table:                          # after every mutant: a long run cut short keeps its rows
            args.table.write_text(table(results))
        if r["outcome"].startswith(("error", "timeout")):
            print(r["tail"], flush=True)
    tests_dir.cleanup()
    # a mutant only the digests kill survived the tests that name the physics; an equivalence
    # argument cannot cover it (the digests saw it change a run)
    digest_only = [r["name"] for r in results if r["outcome"] == DIGEST_ONLY]
    survivors = [r["name"] for r in results if r["outcome"] == "survived"] + digest_only
    unexplained = [n for n in survivors
                   if n in digest_only or not next(m for m in MUTANTS if m.name == n).equivalent]
    print(f"{len(results)} mutants, {sum(r['outcome'] == 'killed' for r in results)} killed, "
          f"{len(survivors)} survived ({len(digest_only)} of them killed by digest only; "
          f"{len(unexplained)} unexplained), {time.monotonic() - total:.0f} s")
    if args.table:
        args.table.write_text(table(results))
    return 1 if unexplained or any(r["outcome"].startswith(("error", "timeout")) for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
