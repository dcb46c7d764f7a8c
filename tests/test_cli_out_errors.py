"""One line, exit 2, never a traceback: an --out that cannot be written, keygen under a file,
an identify range that bounds nothing (issue 28). Each is refused before any work."""

from __future__ import annotations

import pytest

from bilateral.cli import main


def _bad_outs(tmp_path):
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    return {"proc": "/proc/bilateral-x", "file": str(a_file), "under_file": str(a_file / "sub")}


@pytest.mark.parametrize("where", ["proc", "file", "under_file"])
@pytest.mark.parametrize("argv", [
    ["run", "bilateral-free-contact", "--set", "sim.duration_s=0.01"],
    ["demo"],
    ["report"],
    ["compare", "bilateral-free-contact"],
    ["sweep", "bilateral-free-contact", "--grid", "sim.seed=0:1:2"],
    ["stability", "delay-step", "--map", "controller.position_gain_a_per_m=1:2",
     "controller.velocity_gain_a_s_per_m=1:2"],
    ["transparency", "bilateral-free-contact"],
], ids=lambda a: a[0] if isinstance(a, list) else a)
def test_an_unwritable_out_is_one_line_exit_2(tmp_path, capsys, argv, where):
    code = main([*argv, "--out", _bad_outs(tmp_path)[where]])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--out" in lines[0], err


def test_keygen_into_a_path_under_a_file_is_one_line(tmp_path, capsys):
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    assert main(["rt", "keygen", str(a_file / "key")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "key_file" in err, err


@pytest.mark.parametrize("value", ["inf", "1e9", "nan"])
def test_identify_refuses_a_range_that_bounds_nothing(capsys, value):
    code = main(["rt", "identify", "bilateral-free-contact", "--device",
                 "dynamixel:/dev/null?ids=1&axis_kind=linear", "--range", value])
    err = capsys.readouterr().err
    assert code == 2 and "--range" in err and len(err.strip().splitlines()) == 1, err
