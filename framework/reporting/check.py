"""Checks that an HTML page is self-contained: every embedded image decodes and nothing refers
outside the file.

:func:`page_problems` parses the page with :mod:`html.parser`, decodes every ``<img>`` data URI
(base64 PNG/JPEG through OpenCV) and reports any reference to the outside: an ``http(s)://``,
protocol-relative ``//`` or ``file:`` address in ``src``/``href``/``srcset``/``poster``/
``data``/``action``, a ``url(...)`` or ``@import`` in CSS that is not a ``data:`` URI, and any
``<script>`` or ``<link>`` (the pages need neither). In-page anchors (``href="#s2"``) are fine.
"""

from __future__ import annotations

import base64
import binascii
import re
from dataclasses import dataclass, field
from html.parser import HTMLParser
from pathlib import Path

URL_ATTRS = ("src", "href", "srcset", "poster", "data", "action", "formaction", "background")
_CSS_URL = re.compile(r"url\(\s*(['\"]?)(.*?)\1\s*\)", re.IGNORECASE | re.DOTALL)
_CSS_IMPORT = re.compile(r"@import", re.IGNORECASE)


@dataclass
class PageScan:
    """What :func:`scan_page` found: images (their decoded width × height in pixels) and
    problems (one line each, with the page's line number)."""

    images: list[tuple[int, int]] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


def _decode_image(uri: str) -> tuple[int, int]:
    """Width and height of a base64 ``data:image/...`` URI; ValueError when it does not
    decode."""
    import cv2
    import numpy as np

    head, sep, payload = uri.partition(",")
    if not sep or not head.startswith("data:image/") or not head.endswith(";base64"):
        raise ValueError(f"not a base64 image data URI ({head[:40]!r})")
    try:
        raw = base64.b64decode(payload, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise ValueError(f"bad base64: {exc}") from None
    img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise ValueError(f"{len(raw)} bytes that do not decode as an image")
    return int(img.shape[1]), int(img.shape[0])


def _external(value: str) -> bool:
    v = value.strip().lower()
    return v.startswith(("http://", "https://", "//", "file:", "ftp:")) or (
        "://" in v and not v.startswith("data:"))


def _css_problems(css: str, where: str) -> list[str]:
    out = [f"{where}: CSS url({m.group(2)[:60]}) is not embedded"
           for m in _CSS_URL.finditer(css) if not m.group(2).strip().lower().startswith("data:")]
    if _CSS_IMPORT.search(css):
        out.append(f"{where}: CSS @import")
    return out


class _Scanner(HTMLParser):
    def __init__(self, name: str) -> None:
        super().__init__(convert_charrefs=True)
        self.name = name
        self.scan = PageScan()
        self._in_style = False

    def _where(self) -> str:
        return f"{self.name}:{self.getpos()[0]}"

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        where = self._where()
        if tag in ("script", "link", "iframe", "object", "embed", "base"):
            self.scan.problems.append(f"{where}: <{tag}> element (a self-contained page has none)")
        if tag == "style":
            self._in_style = True
        for key, value in attrs:
            if value is None:
                continue
            if key in URL_ATTRS and _external(value):
                self.scan.problems.append(f"{where}: <{tag} {key}={value[:80]!r}> is external")
            if key == "style":
                self.scan.problems.extend(_css_problems(value, where))
        if tag == "img":
            src = dict(attrs).get("src") or ""
            if not src.startswith("data:"):
                if not _external(src):  # an external one is reported above
                    self.scan.problems.append(f"{where}: <img src={src[:80]!r}> is not "
                                              "embedded")
                return
            try:
                self.scan.images.append(_decode_image(src))
            except ValueError as exc:
                self.scan.problems.append(f"{where}: <img> does not decode: {exc}")

    def handle_endtag(self, tag: str) -> None:
        if tag == "style":
            self._in_style = False

    def handle_data(self, data: str) -> None:
        if self._in_style:
            self.scan.problems.extend(_css_problems(data, self._where()))


def scan_page(path: str | Path) -> PageScan:
    """Parse the page at ``path``: its decoded images and its problems (see the module)."""
    p = Path(path)
    scanner = _Scanner(p.name)
    scanner.feed(p.read_text(encoding="utf-8"))
    scanner.close()
    return scanner.scan


def page_problems(path: str | Path) -> list[str]:
    """Every reason the page at ``path`` is not self-contained (empty when it is)."""
    return scan_page(path).problems
