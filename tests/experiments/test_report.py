"""The reproduction report and the README's deviations section."""

import re
from pathlib import Path

from pkmctl.experiments import report

ROOT = Path(__file__).resolve().parents[2]


def test_readme_deviations_section_is_the_reports():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Deviations from the paper\n", 1)[1].strip()
    assert section == report.deviations().strip()


def test_html_converts_tables_lists_and_embeds_figures(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1])
    fig.savefig(tmp_path / "f.png")
    md = ("# Title\n\nSome **bold** and `code`.\n\n| a | b |\n|---|---|\n| 1 | 2 |\n\n- one\n- two\n"
          "  continued\n\n![A figure](f.png)\n")
    html = report.to_html(md, tmp_path)
    assert "<h1>Title</h1>" in html and "<strong>bold</strong>" in html
    assert re.search(r"<table>.*<th>a</th>.*<td>2</td>", html)
    assert "<li>two continued</li>" in html
    assert 'src="data:image/png;base64,' in html and "<figcaption>A figure</figcaption>" in html
