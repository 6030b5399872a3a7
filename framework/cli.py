"""The ``autobiopsy`` command line: run, validate, schema, plugins, devices.

A mistake the user made (a bad profile, an unknown plugin, a missing file) is reported as a
short message with its file and line, never as a Python traceback; exit codes: 0 success,
1 the run failed, 2 invalid input.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click
import pluggy
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from autobiopsy import __version__
from autobiopsy.errors import AutobiopsyError, ConfigError
from autobiopsy.reporting.text import brief_summary

out = Console()
err = Console(stderr=True)

EXAMPLES = {
    "run": "autobiopsy run profiles/sim-impedance.yaml --out runs/demo "
           "--set stages.detector.params.delta_px=4",
    "validate": "autobiopsy validate profiles/*.yaml",
    "schema": "autobiopsy schema --out profile.schema.json",
    "plugins": "autobiopsy plugins --kind detector  (or --hooks)",
    "devices": "autobiopsy devices profiles/lab-iiwa.yaml  (or --json)",
}


def _fail_input(exc: AutobiopsyError) -> None:
    problems = exc.problems if isinstance(exc, ConfigError) else [str(exc)]
    for p in problems:
        err.print(f"[red]error[/red]: {escape(p)}", highlight=False, markup=True,
                  soft_wrap=True)
    sys.exit(2)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="autobiopsy")
def main() -> None:
    """Autonomous ultrasound-guided needle placement: select a profile and run it."""


@main.command(epilog=f"Example:\n\n  {EXAMPLES['run']}")
@click.argument("profile")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Run folder (default runs/<profile>-<timestamp>); refused if it holds a "
                   "run, unless --force.")
@click.option("--force", is_flag=True, help="Clear a run folder that already holds a run.")
@click.option("--seed", type=int, default=None,
              help="Override the profile's seed (0 .. 2**64-1); same as --set seed=N.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="Override a profile key after extends: merging (repeatable); VALUE is "
                   "YAML: --set stages.detector.params.delta_px=4, "
                   "--set 'safety.workspace.lower=[0.2, -0.3, 0.0]'.")
@click.option("--dry-run", is_flag=True,
              help="Play the profile's plan on its simulated twin (every device and the world "
                   "replaced by the simulated rig's); nothing real is connected or moved.")
@click.option("--slicer", "slicer", metavar="[HOST:]PORT", default=None,
              help="Serve the run live over OpenIGTLink for 3D Slicer's OpenIGTLinkIF "
                   "(US frames, probe and needle, lesions, scan path, step); binds "
                   "127.0.0.1 unless HOST is given. See docs/slicer.md.")
@click.option("--record", is_flag=True,
              help="Keep the raw device streams in RUN/recording (US frames as a Slicer "
                   ".seq.nrrd, RGB-D as .db3, arm states as JSON lines) for replay: "
                   "profiles/replay.yaml. See docs/recording.md.")
def run(profile: str, out_dir: str | None, force: bool, seed: int | None,
        sets: tuple[str, ...], dry_run: bool, slicer: str | None, record: bool) -> None:
    """Run the whole procedure of PROFILE (a path, or a name in profiles/)."""
    from autobiopsy.engine import Engine
    from autobiopsy.profiles import load_profile
    from autobiopsy.profiles.loader import Override

    overrides: list[str | Override] = list(sets)
    if seed is not None:
        overrides.append(Override("seed", seed, place="--seed"))
    try:
        prof = load_profile(profile, overrides=overrides)
        if dry_run:
            from autobiopsy.preflight.twin import twin_overrides

            twin, changes = twin_overrides(prof)
            prof = load_profile(profile, overrides=[*twin, *overrides])
            out.print("dry run on the simulated twin (nothing real is connected or moved): "
                      + ("; ".join(changes) or "already simulated"))
        from autobiopsy.components import default_registry

        registry = default_registry()
        live_view = _live_view(slicer) if slicer is not None else None
        recorder = _installed("recorders", "streams", "--record")() if record else None
        if recorder is not None:
            registry.pm.register(recorder, name="stream-recorder")
        try:
            if live_view is not None:  # an observer on the registry the run uses
                registry.pm.register(live_view, name="slicer-live-view")
                out.print(f"live view for 3D Slicer (OpenIGTLink) on {live_view.address}")
            try:
                engine = Engine(prof, out_dir=out_dir, force=force, registry=registry)
            except OSError as exc:  # the engine reports these as ConfigError; belt and braces
                raise ConfigError([f"--out: cannot create the run folder {out_dir or ''}: "
                                   f"{exc.strerror or exc}"]) from None
            from autobiopsy.reporting.progress import RunProgress

            # live progress on stderr, only when the output is a terminal
            progress = RunProgress(err if out.is_terminal else None,
                                   title=f"{prof.name} (seed {prof.seed})",
                                   max_lesions=prof.workflow.max_lesions,
                                   min_support_frames=prof.workflow.min_support_frames)
            registry.pm.register(progress, name="run-progress")
            try:
                with progress:
                    report = engine.run()
            finally:
                registry.pm.unregister(progress)
        finally:
            if live_view is not None:
                registry.pm.unregister(live_view)
                live_view.close()
            if recorder is not None:
                registry.pm.unregister(recorder)
    except AutobiopsyError as exc:
        _fail_input(exc)
        return
    table = Table(title=f"{prof.name}: {report.status}", show_lines=False)
    for col in ("step", "status", "wall s", "robot s", "summary"):
        table.add_column(col)
    for rec in report.steps:
        summary = rec.error if rec.error else brief_summary(rec.summary)
        table.add_row(rec.step, rec.status, f"{rec.wall_s:.2f}",
                      "" if rec.device_s is None else f"{rec.device_s:.2f}", escape(summary))
    out.print(table)
    for res in report.results:
        by = escape(f" [{res.evaluator}]") if res.evaluator else ""
        if res.error_m is None:
            out.print(f"lesion {res.lesion_label}{by}: not measured ({res.note or 'no line'})")
            continue
        out.print(f"lesion {res.lesion_label}{by}: targeting error {res.error_m * 1e3:.2f} mm "
                  f"({'hit' if res.hit else 'miss'})")
    out.print(f"run folder: {engine.run_dir}")
    if (engine.run_dir / "report.html").is_file():
        out.print(f"run page: {engine.run_dir / 'report.html'} (open it in a browser)",
                  soft_wrap=True, highlight=False)
    if report.status in ("failed", "interrupted"):
        err.print(f"[red]{report.status}[/red] in step {report.failed_step}: "
                  f"{report.error_type}: {escape(report.error or '')}")
        if report.safe_actions:
            err.print("safe actions: " + "; ".join(report.safe_actions))
        sys.exit(1)


def _live_view(address: str) -> Any:
    """The installed live view (entry point ``autobiopsy.live_views``: ``slicer``), started on
    ``address``; it raises ConfigError for a bad address or a port in use."""
    from importlib import metadata

    eps = metadata.entry_points(group="autobiopsy.live_views", name="slicer")
    if not eps:
        raise ConfigError(["--slicer: no live view is installed (entry point "
                           "autobiopsy.live_views: slicer, in autobiopsy[hardware])"])
    return next(iter(eps)).load()(address)


def _installed(group: str, name: str, option: str) -> Any:
    """The object of entry point ``name`` in group ``autobiopsy.<group>``, loaded; a
    ConfigError naming ``option`` when it is not installed."""
    from importlib import metadata

    eps = metadata.entry_points(group=f"autobiopsy.{group}", name=name)
    if not eps:
        raise ConfigError([f"{option}: not installed (entry point autobiopsy.{group}: "
                           f"{name}, in autobiopsy[hardware])"])
    return next(iter(eps)).load()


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
        try:
            Path(out_file).write_text(text + "\n", encoding="utf-8")
        except OSError as exc:
            _fail_input(ConfigError([f"--out: cannot write {out_file}: "
                                     f"{exc.strerror or exc}"]))
            return
        out.print(f"wrote {out_file}")
    else:
        click.echo(text)


@main.command(epilog=f"Example:\n\n  {EXAMPLES['plugins']}")
@click.option("--kind", default=None, help="Only this kind (detector, arm, ...).")
@click.option("--hooks", is_flag=True,
              help="List every hook and the plugins (and their distributions) implementing it.")
def plugins(kind: str | None, hooks: bool) -> None:
    """List every installed component: kind, name, distribution, version."""
    from autobiopsy.components import KINDS, default_registry, suggest

    try:
        reg = default_registry()
    except AutobiopsyError as exc:
        _fail_input(exc)
        return
    if hooks:
        _print_hooks(reg.pm)
        return
    if kind is not None and kind not in KINDS:
        err.print(f"error: unknown kind {kind!r}{suggest(kind, KINDS)}; kinds: "
                  f"{', '.join(KINDS)}", highlight=False, markup=False)
        sys.exit(2)
    table = Table()
    for col in ("kind", "name", "distribution", "version", "summary"):
        table.add_column(col)
    for c in reg.components(kind):
        table.add_row(c.spec.kind, c.spec.name, c.distribution, c.version, c.spec.summary)
    out.print(table)


def hook_table(pm: pluggy.PluginManager) -> list[tuple[str, str, str]]:
    """``(hook, plugin, distribution)`` for every implementation of every hook in ``pm``, in
    call order (last registered first, as pluggy calls them); a hook nobody implements has
    one row with an empty plugin. The distribution is ``name version`` for a plugin loaded
    from an entry point, ``(registered)`` for one passed in by a script or test."""
    dists: dict[int, str] = {}
    for plugin, dist in pm.list_plugin_distinfo():
        dists[id(plugin)] = f"{dist.project_name} {dist.version}"
    rows: list[tuple[str, str, str]] = []
    for name in sorted(n for n in vars(pm.hook) if n.startswith("autobiopsy_")):
        impls = getattr(pm.hook, name).get_hookimpls()
        if not impls:
            rows.append((name, "", ""))
        for impl in reversed(impls):
            plugin_name = pm.get_name(impl.plugin) or impl.plugin_name
            rows.append((name, plugin_name, dists.get(id(impl.plugin), _dist_of(impl.plugin))))
    return rows


def _dist_of(plugin: object) -> str:
    """The distribution a plugin module comes from, found through its entry point."""
    import importlib.metadata as md

    from autobiopsy.components import ENTRY_POINT_GROUP

    module = getattr(plugin, "__name__", None)
    for ep in md.entry_points(group=ENTRY_POINT_GROUP):
        if ep.value.split(":")[0] == module and ep.dist is not None:
            return f"{ep.dist.name} {ep.dist.version}"
    return "(registered)"


def _print_hooks(pm: pluggy.PluginManager) -> None:
    table = Table(title="hook implementations (in call order)")
    for col in ("hook", "plugin", "distribution"):
        table.add_column(col)
    for hook, plugin, dist in hook_table(pm):
        table.add_row(hook, plugin or "[dim](none)[/dim]", escape(dist))
    out.print(table)


@main.command(epilog=f"Example:\n\n  {EXAMPLES['devices']}")
@click.argument("profile")
@click.option("--json", "as_json", is_flag=True, help="Print the rows as JSON.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="Override a profile key (as for run), e.g. --set devices.arm.params.port=30002.")
def devices(profile: str, as_json: bool, sets: tuple[str, ...]) -> None:
    """Connect every device of PROFILE, print what it is and one sample; nothing moves.

    One row per device; a device that fails shows its error. Exit status 1 when any device
    failed, 2 for a mistake in the profile.
    """
    from autobiopsy.preflight.bringup import check_devices
    from autobiopsy.profiles import load_profile

    try:
        prof = load_profile(profile, overrides=list(sets))
        reports = check_devices(prof)
    except AutobiopsyError as exc:
        _fail_input(exc)
        return
    if as_json:
        click.echo(json.dumps([r.as_json() for r in reports], indent=2, allow_nan=False))
    else:
        table = Table(title=f"{prof.name}: devices")
        for col in ("slot", "plugin", "status", "device", "sample"):
            table.add_column(col, overflow="fold")
        for r in reports:
            what = ", ".join(f"{k}={v}" for k, v in r.describe.items() if v)
            got = r.error or brief_summary(
                {k: v for k, v in r.sample.items() if k != "flange_R"})
            table.add_row(r.slot, r.plugin, "ok" if r.ok else "[red]FAILED[/red]",
                          escape(what), escape(got))
        out.print(table)
    failed = [r.slot for r in reports if not r.ok]
    if failed:
        err.print(f"[red]failed[/red]: {', '.join(failed)}")
        sys.exit(1)


from autobiopsy.cli_calibrate import calibrate as _calibrate  # noqa: E402

main.add_command(_calibrate)


main.add_command(__import__("autobiopsy.compare.command", fromlist=["compare"]).compare)

main.add_command(__import__("autobiopsy.reporting.command", fromlist=["x"]).report_command)

if __name__ == "__main__":  # pragma: no cover
    main()
