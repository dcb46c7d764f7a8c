"""Regenerate the figures shown in README.md and docs/ (run from the repository root).

    python docs/make_figures.py
"""

from __future__ import annotations

from pathlib import Path

import bilateral as bl
from bilateral.plot import save_bilateral_figures

HERE = Path(__file__).parent / "figures"


def main() -> None:
    sc = bl.load_scenario("bilateral-free-contact")
    traj = bl.simulate(sc)
    for path in save_bilateral_figures(traj, HERE, sc.environment.position_m):
        print(path)


if __name__ == "__main__":
    main()
