"""Regenerate the sweep figure of README.md and docs/sweeps.md (run from the repository root).

    python docs/make_sweep_figures.py

Runs the README's sweep (525 points of delay-step: network-observer cut-off x one-way
delay) with the command line, prints its summary, and copies its tracking-error heat
map to docs/figures/sweep_heatmap.png.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from bilateral.cli import main

HERE = Path(__file__).parent / "figures"
COMMAND = ["sweep", "delay-step",
           "--grid", "controller.network_observer_cutoff_rad_s=log:30:3000:25",
           "--grid", "control_channel.constant_s=0:0.5:21",
           "--metrics", "tracking_error_rms_m,settling_time_s", "--stability"]

if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sweep"
        assert main([*COMMAND, "--out", str(out)]) == 0
        print((out / "summary.md").read_text(encoding="utf-8"))
        shutil.copy(out / "heatmap_tracking_error_rms_m.png", HERE / "sweep_heatmap.png")
        print(HERE / "sweep_heatmap.png")
