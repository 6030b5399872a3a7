"""``autobiopsy report RUN_DIR``: write the run folder's ``report.html`` again.

Top-level imports are click, rich and the standard library only (the command list must load
fast); the report's modules load when the command runs.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click
from rich.console import Console
from rich.markup import escape

EXAMPLE = "autobiopsy report runs/sim-impedance-20261215-103000"


@click.command("report", epilog=f"Example:\n\n  {EXAMPLE}")
@click.argument("run_dir", type=click.Path(file_okay=False, path_type=Path))
def report_command(run_dir: Path) -> None:
    """Write RUN_DIR/report.html (a self-contained page: steps, figures) from the run folder.

    Every run writes it when it ends; this draws it again, e.g. after a crash or an upgrade.
    """
    from autobiopsy.errors import AutobiopsyError
    from autobiopsy.reporting.run_report import write_run_report

    err = Console(stderr=True)
    if not run_dir.is_dir():
        err.print(f"[red]error[/red]: {escape(str(run_dir))}: no such folder", highlight=False,
                  soft_wrap=True)
        sys.exit(2)
    t0 = time.perf_counter()
    try:
        path = write_run_report(run_dir)
    except AutobiopsyError as exc:
        for p in getattr(exc, "problems", None) or [str(exc)]:
            err.print(f"[red]error[/red]: {escape(p)}", highlight=False, soft_wrap=True)
        sys.exit(2)
    except OSError as exc:
        err.print(f"[red]error[/red]: {escape(str(run_dir))}: cannot write report.html: "
                  f"{escape(exc.strerror or str(exc))}", highlight=False, soft_wrap=True)
        sys.exit(1)
    size_kb = path.stat().st_size / 1024
    click.echo(f"wrote {path} ({size_kb:.0f} kB, {time.perf_counter() - t0:.1f} s)")
