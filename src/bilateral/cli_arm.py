"""``bilateral stability|transparency ARM [--at q0] [--map N]``: the arm's analysis commands.

The numbers come from :mod:`bilateral.analysis.arm_transparency` and
:mod:`bilateral.analysis.arm_loop`; this module writes them (figures, JSON), so that the
analysis layer never imports :mod:`bilateral.plot`.
"""

from __future__ import annotations

import numpy as np

from .analysis.transparency import to_json


def print_arm_transparency(scenario, at, freq_hz, folder, as_json: bool) -> int:
    """``bilateral transparency ARM [--at q0]``: the report, its figure and transparency.json."""
    import json
    from pathlib import Path

    from .analysis.arm_transparency import arm_transparency_report, format_arm_report
    from .plot.arm_two_port_figures import save_arm_hybrid_bode

    rep = arm_transparency_report(scenario, at, freq_hz)
    folder = Path(folder)
    path = save_arm_hybrid_bode(rep, folder / "arm_hybrid_bode.png")
    payload = to_json(rep)
    payload["figures"] = [str(path)]
    (folder / "transparency.json").write_text(json.dumps(payload) + "\n", encoding="utf-8")
    if as_json:
        print(json.dumps(payload))
        return 0
    print(format_arm_report(rep))
    print(f"figure and transparency.json in {folder}/: {path.name}")
    return 0


def print_arm_map(scenario, n: int, folder, as_json: bool, kind: str) -> int:
    """``--map N`` of ``bilateral stability`` (``kind = "margin"``) or ``transparency``
    (``kind = "merit"``) for an arm: the grid over the slave's first two joints, a PNG and JSON."""
    import json
    from pathlib import Path

    from .analysis.arm_loop import arm_margin_map
    from .analysis.arm_transparency import merit_map
    from .analysis.arm_two_port import workspace_grid
    from .plot.arm_two_port_figures import save_arm_workspace_map

    q1, q2 = workspace_grid(scenario, n)
    if kind == "margin":
        maps = {"force_gain_margin": arm_margin_map(scenario, q1, q2, progress=not as_json)}
        name = "arm_margin_map"
    else:
        maps = merit_map(scenario, q1, q2, progress=not as_json)
        name = "arm_transparency_map"
    folder = Path(folder)
    path = save_arm_workspace_map(scenario, q1, q2, maps, folder / f"{name}.png")
    payload = to_json({"scenario": scenario.name, "world": scenario.world, "q1_rad": q1, "q2_rad": q2,
                       "other_joints_rad": list(scenario.slave.initial_angles_rad[2:]),
                       "index": "[i_q2][i_q1]", **maps, "figure": str(path)})
    (folder / f"{name}.json").write_text(json.dumps(payload) + "\n", encoding="utf-8")
    if as_json:
        print(json.dumps(payload))
        return 0
    for key, grid in maps.items():
        ok = np.isfinite(grid)
        text = (f"min {grid[ok].min():.4g}, max {grid[ok].max():.4g}" if ok.any() else "no finite value")
        print(f"{scenario.name}: {key} over {n} x {n} slave configurations: {text}")
    print(f"figure and {name}.json in {folder}/: {path.name}")
    return 0
