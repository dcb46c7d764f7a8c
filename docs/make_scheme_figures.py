"""Regenerate the figures and tables of docs/schemes.md (run from the repository root).

    python docs/make_scheme_figures.py

Runs ``bilateral compare`` on compare-wall and compare-free, writes the compare-wall
overlays into docs/figures/ and prints both tables and the stability verdicts quoted in
docs/schemes.md.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import bilateral as bl
from bilateral.analysis.teleop_loop import teleop_verdicts
from bilateral.compare import ALL_SCHEMES, format_table, run_compare, write_outputs
from bilateral.controllers.teleop.params import SCHEMES

HERE = Path(__file__).parent / "figures"


def main() -> None:
    for name in ("compare-wall", "compare-free"):
        scen, trajs, metrics = run_compare(name, list(ALL_SCHEMES), {})
        print(f"## {name}\n{format_table(metrics)}\n")
        if name == "compare-wall":
            with tempfile.TemporaryDirectory() as tmp:
                write_outputs(Path(tmp), scen, trajs, metrics)
                for fig, target in (("compare_forces.png", "compare_wall_forces.png"),
                                    ("compare_perceived_force.png", "compare_wall_perceived_force.png")):
                    shutil.copy(Path(tmp) / fig, HERE / target)
    for scheme in SCHEMES:
        for v in teleop_verdicts(bl.load_scenario(f"teleop-{scheme}")):
            print(f"{v.test:<16} {v.summary()}")


if __name__ == "__main__":
    main()
