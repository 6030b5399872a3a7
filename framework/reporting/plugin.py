"""The built-in observer that writes ``report_data.npz`` and ``report.html`` at the end of
every run (entry point ``report`` of ``autobiopsy.plugins``; ``Registry(blocked=["report"])``
turns it off).

It acts in :func:`autobiopsy_run_finished`, once ``report.json`` is final, whatever the run's
status. It never raises: a failure is a log warning (and, for a figure, a note in the page), so
a report can never fail the run it describes.
"""

from __future__ import annotations

import logging
import time
from typing import Any

from autobiopsy.hookspecs import hookimpl

log = logging.getLogger(__name__)


@hookimpl
def autobiopsy_run_finished(report: Any, run_dir: str, extra: dict[str, Any]) -> None:
    """Keep the run's geometry (``report_data.npz``) and write ``report.html``."""
    from autobiopsy.reporting import run_data
    from autobiopsy.reporting.run_report import write_run_report

    t0 = time.perf_counter()
    data = extra.get("data")
    if isinstance(data, dict):
        organ = None
        try:
            organ = str(data["patch"].organ) if "patch" in data else None
        except Exception:  # an odd patch only loses the organ layer
            organ = None
        try:
            run_data.save(run_dir, data, organ or _profile_organ(run_dir))
        except Exception as exc:
            log.warning("report_data.npz not written: %s: %s", type(exc).__name__, exc)
    try:
        path = write_run_report(run_dir)
    except Exception as exc:
        log.warning("report.html not written: %s: %s", type(exc).__name__, exc)
        return
    log.info("wrote %s in %.2f s", path, time.perf_counter() - t0)


def _profile_organ(run_dir: str) -> str | None:
    from pathlib import Path

    import yaml

    try:
        prof = yaml.safe_load((Path(run_dir) / "profile.yaml").read_text(encoding="utf-8"))
        return str(prof["workflow"]["organ"])
    except Exception:
        return None
