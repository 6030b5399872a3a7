"""``autobiopsy calibrate KIND PROFILE``: one calibration of the rig (hand-eye, probe, guide,
time-offset), its residuals before and after, merged into the calibration file.

Top-level imports: click, rich and the standard library only (the command is listed by
``autobiopsy --help`` without importing the framework's heavy parts).
"""

from __future__ import annotations

import sys

import click
from rich.console import Console
from rich.markup import escape
from rich.table import Table

EXAMPLE = "autobiopsy calibrate probe profiles/sim-impedance.yaml --out calibration.yaml"


@click.command(epilog=f"Example:\n\n  {EXAMPLE}")
@click.argument("kind", metavar="KIND")
@click.argument("profile")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None,
              help="Calibration file to write or update (other kinds kept); default: the "
                   "profile's `calibration:` file, else calibration-<profile name>.yaml.")
@click.option("--method", default=None, metavar="NAME",
              help="The calibration plugin to use (default: the one named KIND).")
@click.option("--seed", type=int, default=None, help="Override the profile's seed.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="Override a profile key (dotted path), as `autobiopsy run --set`.")
def calibrate(kind: str, profile: str, out_file: str | None, method: str | None,
              seed: int | None, sets: tuple[str, ...]) -> None:
    """Calibrate KIND (hand-eye, probe, guide or time-offset) on the devices of PROFILE.

    Prints the residuals with the nominal (CAD) values and with the calibrated ones, and
    writes the result into the calibration file a profile points to with
    `calibration: FILE` (docs/calibration.md)."""
    from autobiopsy.calibration.run import calibrate as run_calibration
    from autobiopsy.errors import AutobiopsyError, CalibrationError, ConfigError
    from autobiopsy.profiles import load_profile

    out, err = Console(), Console(stderr=True)
    overrides = list(sets) + ([f"seed={seed}"] if seed is not None else [])
    try:
        prof = load_profile(profile, overrides=overrides)
        done = run_calibration(prof, kind, out_file, method=method)
    except (ConfigError, CalibrationError) as exc:
        problems = exc.problems if isinstance(exc, ConfigError) else [str(exc)]
        for p in problems:
            err.print(f"[red]error[/red]: {escape(p)}", highlight=False, soft_wrap=True)
        sys.exit(2 if isinstance(exc, ConfigError) else 1)
    except AutobiopsyError as exc:
        err.print(f"[red]error[/red]: {escape(f'{type(exc).__name__}: {exc}')}",
                  highlight=False, soft_wrap=True)
        sys.exit(1)
    r = done.result
    table = Table(title=f"{prof.name}: {kind} ({r.method})")
    for col in ("residual", "before (nominal)", "after (calibrated)"):
        table.add_column(col)
    for key in sorted(set(r.residual_before) | set(r.residual_after)):
        before, after = r.residual_before.get(key), r.residual_after.get(key)
        table.add_row(key, "-" if before is None else f"{before:.3f}",
                      "-" if after is None else f"{after:.3f}")
    out.print(table)
    out.print(f"views: {r.views.used} used, {r.views.rejected} rejected")
    for reason in r.views.reasons:
        out.print(f"  {escape(reason)}", highlight=False)
    out.print(f"written: {escape(str(done.out))} (kinds: {', '.join(done.file.results)})",
              highlight=False)
