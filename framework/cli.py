"""The ``autobiopsy`` command line: run, validate, schema, plugins.

A mistake the user made (a bad profile, an unknown plugin, a missing file) is reported as a
short message with its file and line, never as a Python traceback; exit codes: 0 success,
1 the run failed, 2 invalid input.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from autobiopsy import __version__
from autobiopsy.errors import AutobiopsyError, ConfigError

out = Console()
err = Console(stderr=True)

EXAMPLES = {
    "run": "autobiopsy run profiles/sim-impedance.yaml --out runs/demo",
    "validate": "autobiopsy validate profiles/*.yaml",
    "schema": "autobiopsy schema --out profile.schema.json",
    "plugins": "autobiopsy plugins --kind detector",
}


def _fail_input(exc: AutobiopsyError) -> None:
    problems = exc.problems if isinstance(exc, ConfigError) else [str(exc)]
    for p in problems:
        err.print(f"[red]error[/red]: {p}", highlight=False, markup=True, soft_wrap=True)
    sys.exit(2)


def _brief(summary: dict[str, object]) -> str:
    """A one-line rendering of a step summary, floats to 3 significant digits."""
    def fmt(v: object) -> str:
        if isinstance(v, float):
            return f"{v:.3g}"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k}: {fmt(x)}" for k, x in v.items()) + "}"
        if isinstance(v, list):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return str(v)

    text = ", ".join(f"{k}={fmt(v)}" for k, v in summary.items() if k != "components")
    return text if len(text) <= 120 else text[:117] + "..."


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="autobiopsy")
def main() -> None:
    """Autonomous ultrasound-guided needle placement: select a profile and run it."""


@main.command(epilog=f"Example:\n\n  {EXAMPLES['run']}")
@click.argument("profile")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Run folder (default runs/<profile>-<timestamp>).")
@click.option("--seed", type=int, default=None, help="Override the profile's seed.")
def run(profile: str, out_dir: str | None, seed: int | None) -> None:
    """Run the whole procedure of PROFILE (a path, or a name in profiles/)."""
    from autobiopsy.engine import Engine
    from autobiopsy.profiles import load_profile

    try:
        prof = load_profile(profile)
        if seed is not None:
            prof = prof.model_copy(update={"seed": seed})
        engine = Engine(prof, out_dir=out_dir)
        with out.status(f"running {prof.name} (seed {prof.seed})"):
            report = engine.run()
    except AutobiopsyError as exc:
        _fail_input(exc)
        return
    table = Table(title=f"{prof.name}: {report.status}", show_lines=False)
    for col in ("step", "status", "wall s", "robot s", "summary"):
        table.add_column(col)
    for rec in report.steps:
        summary = rec.error if rec.error else _brief(rec.summary)
        table.add_row(rec.step, rec.status, f"{rec.wall_s:.2f}",
                      "" if rec.device_s is None else f"{rec.device_s:.2f}", escape(summary))
    out.print(table)
    for res in report.results:
        out.print(f"lesion {res.lesion_label}: targeting error {res.error_m * 1e3:.2f} mm "
                  f"({'hit' if res.hit else 'miss'})")
    out.print(f"run folder: {engine.run_dir}")
    if report.status in ("failed", "interrupted"):
        err.print(f"[red]{report.status}[/red] in step {report.failed_step}: "
                  f"{report.error_type}: {escape(report.error or '')}")
        if report.safe_actions:
            err.print("safe actions: " + "; ".join(report.safe_actions))
        sys.exit(1)


@main.command(epilog=f"Example:\n\n  {EXAMPLES['validate']}")
@click.argument("profiles", nargs=-1, required=True)
def validate(profiles: tuple[str, ...]) -> None:
    """Check PROFILES; print every problem as FILE:LINE: key: message."""
    from autobiopsy.profiles import validate_files

    try:
        problems = validate_files(list(profiles))
    except AutobiopsyError as exc:
        _fail_input(exc)
        return
    for p in problems:
        err.print(p, highlight=False, markup=False, soft_wrap=True)
    if problems:
        sys.exit(2)
    out.print(f"{len(profiles)} profile(s) valid")


@main.command(epilog=f"Example:\n\n  {EXAMPLES['schema']}")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None,
              help="Write to this file instead of standard output.")
def schema(out_file: str | None) -> None:
    """Write the JSON Schema of the profile format (with every installed plugin's params)."""
    from autobiopsy.profiles.jsonschema import profile_schema

    text = json.dumps(profile_schema(), indent=2)
    if out_file:
        Path(out_file).write_text(text + "\n", encoding="utf-8")
        out.print(f"wrote {out_file}")
    else:
        click.echo(text)


@main.command(epilog=f"Example:\n\n  {EXAMPLES['plugins']}")
@click.option("--kind", default=None, help="Only this kind (detector, arm, ...).")
def plugins(kind: str | None) -> None:
    """List every installed component: kind, name, distribution, version."""
    from autobiopsy.components import KINDS, default_registry

    try:
        reg = default_registry()
    except AutobiopsyError as exc:
        _fail_input(exc)
        return
    if kind is not None and kind not in KINDS:
        err.print(f"error: unknown kind {kind!r}; kinds: {', '.join(KINDS)}")
        sys.exit(2)
    table = Table()
    for col in ("kind", "name", "distribution", "version", "summary"):
        table.add_column(col)
    for c in reg.components(kind):
        table.add_row(c.spec.kind, c.spec.name, c.distribution, c.version, c.spec.summary)
    out.print(table)


if __name__ == "__main__":  # pragma: no cover
    main()
