"""cosim.workflows.html_report: a report's Markdown as one self-contained HTML file."""
import numpy as np
from matplotlib.figure import Figure

from cosim.workflows.html_report import write_html
from support.html_pages import check_self_contained
from traces.files import save_figure


def test_a_report_becomes_one_self_contained_page(tmp_path):
    fig = Figure()
    fig.add_subplot().plot(np.arange(10), np.arange(10) ** 2)
    save_figure(fig, tmp_path / "vector.png", svg=True)
    save_figure(fig, tmp_path / "raster.png")
    (tmp_path / "report.md").write_text(
        "# A title\n\nSome `code` and **bold** text,\nover two lines.\n\n"
        "| a | b |\n|---|---|\n| 1 | x < y |\n\n- one\n- two\n  continued\n\n"
        "![vector](vector.png)\n\n![raster](raster.png)\n\n```\ncosim run x\n```\n")
    page = write_html(tmp_path / "report.md")
    text = page.read_text()
    assert check_self_contained(page) == 2
    assert "<title>A title</title>" in text and "<code>code</code>" in text
    assert "<strong>bold</strong>" in text and "<td>x &lt; y</td>" in text
    assert "<li>two continued</li>" in text and "<pre><code>cosim run x</code></pre>" in text
    assert "<svg" in text and "data:image/png;base64," in text
    assert "<?xml" not in text


def test_a_missing_figure_is_said_not_dropped(tmp_path):
    (tmp_path / "report.md").write_text("# R\n\n![gone](gone.png)\n")
    assert "gone.png is missing" in write_html(tmp_path / "report.md").read_text()


def test_headings_code_in_tables_and_the_title(tmp_path):
    (tmp_path / "report.md").write_text(
        "```\n# not the title\n```\n\n# The `real` title\n\n####### deep\n\n"
        "| a | b |\n|---|---|\n| `x|y` | z |\n")
    text = write_html(tmp_path / "report.md").read_text()
    assert "<title>The real title</title>" in text
    assert "<h6>deep</h6>" in text and "<h7>" not in text
    assert "<td><code>x|y</code></td><td>z</td>" in text
