"""A small builder of self-contained HTML pages: sections of headings, paragraphs, notes,
tables and figures, rendered to one file that a browser opens offline.

Everything is in the file: the CSS is inline, figures are PNG ``data:`` URIs, and no element
refers to anything outside it (no script, no external URL), so a page can be mailed, archived
with its run folder or opened from a USB stick. Text is always HTML-escaped.

A figure is drawn by a callable returning a matplotlib ``Figure`` (or PNG bytes);
:meth:`Section.figure` calls it and, when drawing fails, puts a note in the page and logs a
warning instead of raising — a report must never fail the run it describes.

Usage::

    page = Page("sim-impedance: completed")
    s = page.section("Steps")
    s.table(["step", "status"], [["scan", "ok"]])
    s.figure(lambda: draw_force(...), "Contact force over the scan")
    page.write(run_dir / "report.html")

This module imports only the standard library; matplotlib is needed only by the callables that
draw figures (see :func:`figure_png`).
"""

from __future__ import annotations

import base64
import html
import logging
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

log = logging.getLogger(__name__)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;
max-width:1100px;padding:1em 1.5em;color:#222;background:#fff;line-height:1.4}
h1{font-size:1.6em;border-bottom:2px solid #446;padding-bottom:.2em}
h2{font-size:1.25em;margin-top:1.6em;border-bottom:1px solid #ccd}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}
th,td{border:1px solid #ccd;padding:.25em .6em;text-align:left;vertical-align:top}
th{background:#eef}
tr:nth-child(even) td{background:#f8f8fc}
td.num{text-align:right;font-variant-numeric:tabular-nums}
figure{margin:.8em 0;display:inline-block;vertical-align:top}
figure img{max-width:100%;height:auto;border:1px solid #ddd}
figcaption{font-size:.85em;color:#555}
p.note{background:#fff6e0;border-left:4px solid #e0a000;padding:.4em .8em}
p.meta{color:#555;font-size:.9em}
""".strip()


class _SavesPng(Protocol):
    def savefig(self, fname: Any, **kwargs: Any) -> None: ...


def png_data_uri(png: bytes) -> str:
    """``data:image/png;base64,...`` for PNG bytes.

    Raises:
        ValueError: ``png`` is not a PNG file.
    """
    if not png.startswith(PNG_MAGIC):
        raise ValueError("not a PNG image")
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def figure_png(fig: _SavesPng, dpi: float = 80.0) -> bytes:
    """Render a matplotlib ``Figure`` to PNG bytes and release it.

    Build figures with ``matplotlib.figure.Figure(...)`` (not pyplot): they render with the
    Agg canvas, hold no global state and need no display. ``dpi`` bounds the size in the page
    (a 6 × 4 in figure at 80 dpi is 480 × 320 px, typically 20–60 kB).
    """
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    clear = getattr(fig, "clear", None)
    if callable(clear):
        clear()
    return buf.getvalue()


def esc(value: object) -> str:
    """``value`` as escaped HTML text (``<``, ``&``, quotes)."""
    return html.escape(str(value), quote=True)


def _cell(value: object) -> tuple[str, bool]:
    """A table cell's text and whether it is numeric (floats to 4 significant digits)."""
    if isinstance(value, bool) or value is None:
        return ("" if value is None else str(value).lower()), False
    if isinstance(value, float):
        return f"{value:.4g}", True
    if isinstance(value, int):
        return str(value), True
    return str(value), False


@dataclass
class Section:
    """One ``<h2>`` section of a :class:`Page`; blocks appear in the order added."""

    title: str
    anchor: str
    blocks: list[str] = field(default_factory=list)
    figures: int = 0
    image_bytes: int = 0

    def paragraph(self, text: str, css_class: str | None = None) -> Section:
        """A paragraph of plain text (escaped)."""
        cls = f' class="{esc(css_class)}"' if css_class else ""
        self.blocks.append(f"<p{cls}>{esc(text)}</p>")
        return self

    def note(self, text: str) -> Section:
        """A highlighted remark: a figure that could not be drawn, missing data."""
        return self.paragraph(text, "note")

    def table(self, header: Sequence[str], rows: Sequence[Sequence[object]],
              caption: str | None = None) -> Section:
        """A table; cells are escaped, floats shown to 4 significant digits and right
        aligned, ``None`` as an empty cell."""
        out = ["<table>"]
        if caption:
            out.append(f"<caption>{esc(caption)}</caption>")
        out.append("<tr>" + "".join(f"<th>{esc(h)}</th>" for h in header) + "</tr>")
        for row in rows:
            cells = []
            for v in row:
                text, num = _cell(v)
                cls = ' class="num"' if num else ""
                cells.append(f"<td{cls}>{esc(text)}</td>")
            out.append("<tr>" + "".join(cells) + "</tr>")
        out.append("</table>")
        self.blocks.append("".join(out))
        return self

    def image(self, png: bytes, caption: str, alt: str | None = None) -> Section:
        """An embedded PNG with a caption.

        Raises:
            ValueError: ``png`` is not a PNG file.
        """
        uri = png_data_uri(png)
        self.blocks.append(
            f'<figure><img src="{uri}" alt="{esc(alt or caption)}">'
            f"<figcaption>{esc(caption)}</figcaption></figure>")
        self.figures += 1
        self.image_bytes += len(png)
        return self

    def figure(self, draw: Callable[[], _SavesPng | bytes], caption: str,
               alt: str | None = None, dpi: float = 80.0) -> bool:
        """Draw a figure with ``draw()`` (a matplotlib ``Figure`` or PNG bytes) and embed it.

        Never raises for a failed drawing: the exception becomes a note in the page
        (``caption: not drawn (Error: message)``) and a log warning. Returns whether the
        figure was embedded.
        """
        try:
            made = draw()
            png = made if isinstance(made, bytes) else figure_png(made, dpi=dpi)
            self.image(png, caption, alt)
        except Exception as exc:  # a report must not fail the run it describes
            log.warning("report figure %r not drawn: %s: %s", caption, type(exc).__name__, exc)
            self.note(f"{caption}: not drawn ({type(exc).__name__}: {exc})")
            return False
        return True

    def html(self) -> str:
        """The section as HTML."""
        return f'<section id="{esc(self.anchor)}"><h2>{esc(self.title)}</h2>' + \
            "\n".join(self.blocks) + "</section>"


@dataclass
class Page:
    """A self-contained HTML page: a title, an optional line under it and sections.

    :meth:`render` gives the document; :meth:`write` writes it atomically (a reader never
    sees half a page). A table of contents links the sections when there are more than two.
    """

    title: str
    subtitle: str | None = None
    sections: list[Section] = field(default_factory=list)

    def section(self, title: str) -> Section:
        """Append a new section and return it."""
        s = Section(title, f"s{len(self.sections) + 1}")
        self.sections.append(s)
        return s

    @property
    def figures(self) -> int:
        """Figures embedded so far."""
        return sum(s.figures for s in self.sections)

    def render(self) -> str:
        """The whole document (HTML5, UTF-8, inline CSS, no script, no external reference)."""
        head = (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
                f'<meta name="viewport" content="width=device-width, initial-scale=1">'
                f"<title>{esc(self.title)}</title><style>{CSS}</style></head><body>")
        parts = [head, f"<h1>{esc(self.title)}</h1>"]
        if self.subtitle:
            parts.append(f'<p class="meta">{esc(self.subtitle)}</p>')
        if len(self.sections) > 2:
            parts.append("<nav><ul>" + "".join(
                f'<li><a href="#{esc(s.anchor)}">{esc(s.title)}</a></li>'
                for s in self.sections) + "</ul></nav>")
        parts.extend(s.html() for s in self.sections)
        parts.append("</body></html>\n")
        return "\n".join(parts)

    def write(self, path: str | Path) -> Path:
        """Write the page to ``path`` atomically (through ``path.tmp``); returns the path."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(self.render(), encoding="utf-8")
        os.replace(tmp, path)
        return path
