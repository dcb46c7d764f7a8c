"""``bilateral report``: every shipped scenario in one Markdown file, through the world registry."""

from __future__ import annotations

import re

from bilateral.cli import main
from bilateral.report import cited_errata, figure_key, section_errata, write_report


def test_figure_order_and_errata_citations():
    assert figure_key("Fig 2.5, Fig 2.6 (thesis §2.2.4)") == (2, 5)
    assert figure_key("Figs 3.8-3.9") == (3, 8)
    assert figure_key("") > figure_key("Fig 3.13")
    assert figure_key("Fig 3.6") < figure_key("Fig 3.13")     # numerically, not as text
    assert cited_errata("corrected recursion (E17); eq 83 as E19, not E190", "E17 again") == [
        "E17", "E19"]


def test_report_has_a_section_table_and_embedded_figures_per_scenario(tmp_path):
    path = write_report(tmp_path, ["bilateral-free-contact"], progress=False,
                        changes={"sim.duration_s": 0.3})
    text = path.read_text(encoding="utf-8")
    assert "## bilateral-free-contact" in text
    assert "`sim.duration_s = 0.3`" in text
    rows = re.findall(r"^\| `(\w+)` \| ([^|]+) \|", text, flags=re.M)
    assert {"position_error_rms_m", "peak_environment_force_n"} <= {name for name, _ in rows}
    assert text.count("](data:image/png;base64,") == 2          # Fig 2.5 and Fig 2.6, self-contained
    assert (tmp_path / "bilateral-free-contact" / "fig_2_5_tracking.png").is_file()


def test_cli_report_links_figures_on_request(tmp_path, capsys):
    assert main(["report", "--out", str(tmp_path), "--only", "bilateral-free-contact",
                 "--set", "sim.duration_s=0.2", "--link-figures"]) == 0
    text = (tmp_path / "report.md").read_text(encoding="utf-8")
    assert "](bilateral-free-contact/fig_2_5_tracking.png)" in text
    assert "report:" in capsys.readouterr().out



def test_table_cells_escape_the_pipe():
    from bilateral.report import _cell

    assert _cell("max |x_s - x_m|") == "max \\|x_s - x_m\\|"


def test_errata_of_the_thesis_section_a_figure_names():
    assert section_errata("Fig 3.3 (thesis §3.1.3)") == ["E12", "E13", "E14", "E15", "E16"]
    assert "E17" in section_errata("Fig 3.8 (thesis §3.1.5)")
    assert section_errata("Fig 3.11 (thesis §3.2.1)") == ["E20"]
    assert section_errata("no section") == []
