"""The page builder: escaped text, embedded figures, failed figures as notes, and the
self-containment check catching every kind of outside reference."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from autobiopsy.reporting import Page, page_problems, scan_page
from tests.reporting.browser import assert_page_loads, load_page


def _line_figure() -> Figure:
    fig = Figure(figsize=(3, 2))
    ax = fig.add_subplot()
    ax.plot(np.arange(10), np.arange(10) ** 2)
    return fig


def _page(tmp_path: Path) -> Path:
    page = Page("a <b>page</b> & more", subtitle="seed 7")
    s = page.section("Steps")
    s.table(["step", "wall s", "ok"], [["scan<1>", 1.23456, True], ["needles", 3, None]])
    s.paragraph("x < y & z")
    f = page.section("Figures")
    assert f.figure(_line_figure, "a line")
    page.section("Third")
    return page.write(tmp_path / "page.html")


def test_page_escapes_text_and_embeds_figures(tmp_path: Path) -> None:
    path = _page(tmp_path)
    text = path.read_text()
    assert "<b>page</b>" not in text and "a &lt;b&gt;page&lt;/b&gt; &amp; more" in text
    assert "scan&lt;1&gt;" in text and "x &lt; y &amp; z" in text
    assert '<td class="num">1.235</td>' in text
    scan = scan_page(path)
    assert scan.problems == []
    assert scan.images == [(240, 160)]  # 3 x 2 in at 80 dpi
    assert '<a href="#s2">Figures</a>' in text  # table of contents for > 2 sections


def test_a_figure_that_fails_is_a_note_and_a_warning(tmp_path: Path,
                                                     caplog: pytest.LogCaptureFixture) -> None:
    def broken() -> Figure:
        raise RuntimeError("no data <here>")

    page = Page("p")
    s = page.section("s")
    with caplog.at_level(logging.WARNING, logger="autobiopsy.reporting.page"):
        assert not s.figure(broken, "force over time")
        assert not s.figure(lambda: b"not a png", "bytes")
    text = page.render()
    assert "force over time: not drawn (RuntimeError: no data &lt;here&gt;)" in text
    assert "bytes: not drawn (ValueError: not a PNG image)" in text
    assert page.figures == 0
    assert [r.message.split(":")[0] for r in caplog.records] == [
        "report figure 'force over time' not drawn", "report figure 'bytes' not drawn"]


@pytest.mark.parametrize("snippet", [
    '<img src="https://example.org/a.png" alt="x">',
    '<img src="//cdn.example.org/a.png" alt="x">',
    '<img src="a.png" alt="x">',
    '<a href="http://example.org">x</a>',
    '<script>1</script>',
    '<link rel="stylesheet" href="style.css">',
    '<div style="background: url(http://example.org/a.png)">x</div>',
    "<style>body{background:url('bg.png')}</style>",
    "<style>@import 'x.css';</style>",
    '<img src="data:image/png;base64,AAAA" alt="x">',
])
def test_page_check_finds_outside_references_and_broken_images(tmp_path: Path,
                                                                snippet: str) -> None:
    path = tmp_path / "bad.html"
    path.write_text(f"<!DOCTYPE html><html><body>\n{snippet}\n</body></html>")
    problems = page_problems(path)
    assert len(problems) == 1 and problems[0].startswith("bad.html:2: "), problems


def test_browser_check_sees_a_broken_image_and_a_console_error(tmp_path: Path) -> None:
    path = tmp_path / "broken.html"
    path.write_text('<!DOCTYPE html><html><head><title>t</title></head><body>'
                    '<img alt="bad" src="data:image/png;base64,iVBORw0KGgoAAAA">'
                    '<img alt="missing" src="nothing-here.png"></body></html>')
    seen = load_page(path)
    assert sorted(w for _, w, _ in seen.images) == [0, 0]
    assert any("nothing-here.png" in e for e in seen.console_errors), seen.console_errors
    with pytest.raises(AssertionError, match="did not load"):
        assert_page_loads(path)
