"""Self-contained HTML reports: the page builder (:mod:`.page`), the self-containment check
(:mod:`.check`) and the per-run ``report.html`` (:mod:`.run_report`).

Importing this package imports only the standard library; matplotlib and the run's data are
loaded by the functions that draw.
"""

from __future__ import annotations

from autobiopsy.reporting.check import PageScan, page_problems, scan_page
from autobiopsy.reporting.page import Page, Section, esc, figure_png, png_data_uri

__all__ = ["Page", "PageScan", "Section", "esc", "figure_png", "page_problems",
           "png_data_uri", "scan_page"]
