"""``autobiopsy compare``: the command line of :mod:`autobiopsy.compare` (imports only click,
rich and the standard library at module level)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.markup import escape

EXAMPLE = ("autobiopsy compare profiles/sim-position.yaml profiles/sim-impedance.yaml "
           "--attempts 10 --workers 2 --out runs/compare")


@click.command(epilog=f"Example:\n\n  {EXAMPLE}\n\nSee docs/compare.md.")
@click.argument("profiles", nargs=-1, required=True)
@click.option("--attempts", type=int, required=True,
              help="Attempts per profile; attempt i runs with seed i (plus --seed-base) under "
                   "every profile.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Comparison folder (default runs/compare-<profiles>); a rerun into it "
                   "skips the attempts already ended.")
@click.option("--workers", type=int, default=1, show_default=True,
              help="Local worker processes (local executor).")
@click.option("--executor", type=click.Choice(["local", "ray"]), default="local",
              show_default=True, help="Where attempts run.")
@click.option("--address", default=None, metavar="HOST:PORT",
              help="Ray cluster head (with --executor ray; default: start a local Ray).")
@click.option("--phantoms", type=int, default=None, metavar="M",
              help="Run attempt i on the randomised phantom i mod M "
                   "(world.params.phantom_seed), the same under every profile.")
@click.option("--seed-base", type=int, default=0, show_default=True,
              help="Run seed of attempt 0.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="Override a key of every profile (repeatable), as autobiopsy run --set.")
@click.option("--run-reports", is_flag=True,
              help="Also write each attempt's report.html (several seconds per attempt).")
@click.option("--report-only", is_flag=True,
              help="Run nothing: write the outputs from the attempts ended so far (also "
                   "while another compare runs into --out).")
def compare(profiles: tuple[str, ...], attempts: int, out_dir: str | None, workers: int,
            executor: str, address: str | None, phantoms: int | None, seed_base: int,
            sets: tuple[str, ...], run_reports: bool, report_only: bool) -> None:
    """Run PROFILE... the same ATTEMPTS times each and compare them like the paper's Table I:
    summary.json, table.md, attempts.csv, errors.png, force.png and compare.html in --out."""
    from autobiopsy.compare.plan import CompareOptions, folder_name
    from autobiopsy.compare.run import compare as run_compare
    from autobiopsy.errors import AutobiopsyError, ConfigError, Interrupted

    out, err = Console(), Console(stderr=True)
    folder = Path(out_dir) if out_dir is not None else Path("runs") / (
        "compare-" + "-vs-".join(folder_name(Path(p).stem) for p in profiles))[:120]
    options = CompareOptions(profiles=profiles, attempts=attempts, out_dir=folder,
                             phantoms=phantoms, seed_base=seed_base, sets=sets,
                             run_reports=run_reports)
    bar = _Bar(out)
    try:
        result = run_compare(options, workers=workers, executor=executor,  # type: ignore[arg-type]
                             address=address, progress=bar.advance, on_plan=bar.start,
                             report_only=report_only)
    except Interrupted as exc:
        bar.stop()
        err.print(f"[red]interrupted[/red]: {escape(str(exc))}")
        sys.exit(1)
    except ConfigError as exc:
        bar.stop()
        for p in exc.problems:
            err.print(f"[red]error[/red]: {escape(p)}", highlight=False, soft_wrap=True)
        sys.exit(2)
    except AutobiopsyError as exc:
        bar.stop()
        err.print(f"[red]error[/red]: {escape(str(exc))}", highlight=False, soft_wrap=True)
        sys.exit(2)
    except KeyboardInterrupt:
        bar.stop()
        err.print("[red]interrupted[/red]: run the same compare again to finish")
        sys.exit(1)
    bar.stop()
    _print_summary(out, result.summary)
    out.print(f"{result.ran} attempt(s) run, {result.skipped} already ended; outputs in "
              f"{folder}: {', '.join(p.name for p in result.outputs.values())}")
    if not report_only and any(p["attempts_not_run"] for p in result.summary["profiles"]):
        sys.exit(1)


class _Bar:
    """A rich progress bar with ETA over the attempts to run (quiet when not a terminal)."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.progress: Any = None
        self.task: Any = None
        self.failed = 0

    def start(self, todo: int, skipped: int) -> None:
        if skipped:
            self.console.print(f"{skipped} attempt(s) already ended: skipped")
        if not todo or not self.console.is_terminal:
            return
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.progress = Progress(TextColumn("attempts"), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("{task.fields[failed]} failed"),
                                 TimeElapsedColumn(), TextColumn("ETA"),
                                 TimeRemainingColumn(), console=self.console)
        self.task = self.progress.add_task("attempts", total=todo, failed=0)
        self.progress.start()

    def advance(self, outcome: dict[str, Any]) -> None:
        if outcome.get("status") in ("failed", "error"):
            self.failed += 1
            self.console.print(f"{escape(outcome['name'])} attempt {outcome['index']}: "
                               f"{outcome['status']}"
                               + (f" in {outcome['failed_step']}" if outcome.get("failed_step")
                                  else "")
                               + f": {escape(str(outcome.get('error_type')))}", highlight=False)
        if self.progress is not None:
            self.progress.update(self.task, advance=1, failed=self.failed)

    def stop(self) -> None:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None


def _print_summary(console: Console, summary: dict[str, Any]) -> None:
    from rich.table import Table

    table = Table(title="comparison")
    for col in ("profile", "attempts (failed)", "successes", "error mm", "time s",
                "out of contact %", "force N"):
        table.add_column(col)

    def f(v: Any, d: int = 2) -> str:
        return "-" if v is None else f"{v:.{d}f}"

    for p in summary["profiles"]:
        table.add_row(escape(p["profile"]), f"{p['attempts_ended']} ({p['attempts_failed']})",
                      f"{p['successes']}/{p['true_targets']}",
                      f"{f(p['mean_error_mm'])} ± {f(p['sd_error_mm'])}", f(p["mean_time_s"], 1),
                      f(p["out_of_contact_pct"], 1),
                      f"{f(p['force_mean_n'])} ± {f(p['force_sd_n'])}")
    console.print(table)
