"""The examples run headless and print what they promise."""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize("script", sorted(EXAMPLES.glob("*.py")), ids=lambda p: p.name)
def test_example_runs(script, capsys):
    runpy.run_path(str(script), run_name="__main__")
    assert capsys.readouterr().out.strip()


def test_quickstart_prints_one_row_per_gain_with_the_metrics(capsys):
    # the promise of its docstring: a force-gain sweep compared on transparency; each row
    # is K_f, the position error RMS in µm and the force sum RMS in contact in N
    import bilateral as bl
    from bilateral.analysis import scenario_metrics

    runpy.run_path(str(EXAMPLES / "quickstart.py"), run_name="__main__")
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("K_f")
    rows = np.array([[float(x) for x in line.split()] for line in lines[1:]])
    assert rows[:, 0].tolist() == [0.5, 1.0, 2.0]
    # the figures printed are the metrics of the runs, to the digits printed
    base = bl.load_scenario("bilateral-free-contact")
    sc = base.with_changes({"controller.force_gain": 2.0, "sim.seed": base.sim.seed + 2})
    m = scenario_metrics(bl.simulate(sc), [sc])
    assert rows[2, 1] == pytest.approx(1e6 * m["position_error_rms_m"][0], abs=0.005)
    assert rows[2, 2] == pytest.approx(m["force_sum_contact_rms_n"][0], abs=0.0005)
