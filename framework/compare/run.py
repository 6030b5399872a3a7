"""Run a comparison: plan it, run the attempts not yet ended, write the outputs.

The comparison folder DIR holds ``compare.json`` (the parameters; a rerun with other
profiles, overrides, phantoms or seeds is refused, a rerun with more attempts extends it),
``attempts/<profile>/<i>/`` (one run folder per attempt) and the outputs, rewritten at the
end of every call: ``summary.json``, ``table.md``, ``attempts.csv``, ``errors.png``,
``force.png`` and ``compare.html``. A lock (``.compare.lock``) refuses a second comparison
into the same folder while one runs.
"""

from __future__ import annotations

import fcntl
import json
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from autobiopsy.compare.plan import PLAN_FILE, AttemptSpec, CompareOptions, pending, plan_attempts
from autobiopsy.errors import ConfigError, Interrupted

Executor = Literal["local", "ray"]
Progress = Callable[[dict[str, Any]], None]
LOCK = ".compare.lock"
OUTPUTS = ("summary.json", "table.md", "attempts.csv", "errors.png", "force.png",
           "compare.html")


@dataclass
class CompareResult:
    """What :func:`compare` did: the summary, the attempts it ran now and those that had
    already ended (skipped), and the output files."""

    summary: dict[str, Any]
    ran: int
    skipped: int
    outputs: dict[str, Path]


@contextmanager
def _locked(out_dir: Path) -> Iterator[None]:
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError([f"--out {out_dir}: is a file, not a folder"])
    if (out_dir / "report.json").exists():
        raise ConfigError([f"--out {out_dir}: holds a run, not a comparison; choose another "
                           "folder"])
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        fh = (out_dir / LOCK).open("a+")
    except OSError as exc:
        raise ConfigError([f"--out {out_dir}: cannot create the folder: "
                           f"{exc.strerror or exc}"]) from None
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ConfigError([f"--out {out_dir}: another comparison is running into this "
                               "folder"]) from None
        yield
    finally:
        fh.close()


def _plan_record(options: CompareOptions, plan: list[AttemptSpec]) -> dict[str, Any]:
    return {"profiles": list(dict.fromkeys(s.profile for s in plan)),
            "names": list(dict.fromkeys(s.name for s in plan)),
            "sets": list(options.sets), "phantoms": options.phantoms,
            "seed_base": options.seed_base, "attempts": options.attempts}


def _check_plan(out_dir: Path, record: dict[str, Any], write: bool = True) -> None:
    """Refuse a folder holding a comparison of other profiles, overrides, phantoms or
    seeds (more or fewer attempts are fine); then record this one."""
    path = out_dir / PLAN_FILE
    if path.exists():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except ValueError:
            old = None
        if isinstance(old, dict):
            differ = [k for k in ("names", "sets", "phantoms", "seed_base")
                      if old.get(k) != record[k]]
            if differ:
                raise ConfigError([f"--out {out_dir}: holds a comparison with other "
                                   f"{', '.join(differ)} ({PLAN_FILE}); choose another "
                                   "folder or repeat its parameters"])
    if write:
        _write(path, json.dumps(record, indent=2))


def compare(options: CompareOptions, workers: int = 1, executor: Executor = "local",
            address: str | None = None, progress: Progress | None = None,
            on_plan: Callable[[int, int], None] | None = None,
            ray_num_cpus: int | None = None, report_only: bool = False) -> CompareResult:
    """Run every attempt of ``options`` that has not ended yet, then write the outputs.

    Args:
        options: profiles, attempts, folder, phantoms, seeds and overrides.
        workers: local worker processes (1: in this process); ignored by Ray.
        executor: ``local`` or ``ray``.
        address: the Ray cluster's head (``--address``); None starts a local Ray.
        progress: called with each attempt's outcome as it ends.
        on_plan: called once with (attempts to run, attempts already ended).
        ray_num_cpus: CPUs of a local Ray started for the call (default all).
        report_only: run nothing; write the outputs from the attempts ended so far (the
            others count as not run). Takes no lock, so it can look at a comparison that
            another process is running.

    Raises:
        ConfigError: invalid input (one line per problem) or a folder that cannot be used.
        Interrupted: the user stopped a run (its attempt is redone by the next call).
    """
    if workers < 1:
        raise ConfigError([f"--workers: must be at least 1 (got {workers})"])
    if executor not in ("local", "ray"):
        raise ConfigError([f"--executor: expected local or ray (got {executor})"])
    if executor == "ray":
        from autobiopsy.compare.executors import check_address

        check_address(address)
    elif address is not None:
        raise ConfigError(["--address: only with --executor ray"])
    plan = plan_attempts(options)
    out_dir = options.out_dir
    if report_only:
        if not (out_dir / PLAN_FILE).exists():
            raise ConfigError([f"--out {out_dir}: holds no comparison ({PLAN_FILE}) to report"])
        _check_plan(out_dir, _plan_record(options, plan), write=False)
        summary, outputs = write_outputs(options, plan)
        return CompareResult(summary, ran=0, skipped=len(plan) - len(pending(plan)),
                             outputs=outputs)
    with _locked(out_dir):
        _check_plan(out_dir, _plan_record(options, plan))
        todo = pending(plan)
        if on_plan is not None:
            on_plan(len(todo), len(plan) - len(todo))
        interrupted: list[dict[str, Any]] = []

        def done(outcome: dict[str, Any]) -> None:
            if progress is not None:
                progress(outcome)
            if outcome.get("status") == "interrupted":
                interrupted.append(outcome)
                raise Interrupted(f"attempt {outcome['index']} of {outcome['name']} was "
                                  "interrupted; run the same compare again to finish")

        if todo:
            from autobiopsy.compare import executors

            if executor == "ray":
                executors.run_ray(todo, address, done, num_cpus=ray_num_cpus)
            else:
                executors.run_local(todo, workers, done)
        summary, outputs = write_outputs(options, plan)
    return CompareResult(summary, ran=len(todo), skipped=len(plan) - len(todo), outputs=outputs)


def _desired_force(plan: list[AttemptSpec]) -> dict[str, float]:
    """Each profile's controller set-point (``desired_force_n``), from an attempt's
    ``profile.yaml``, when it has one."""
    import yaml

    out: dict[str, float] = {}
    for spec in plan:
        if spec.name in out:
            continue
        path = Path(spec.run_dir) / "profile.yaml"
        if not path.exists():
            continue
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
            value = data["stages"]["controller"]["params"]["desired_force_n"]
        except (KeyError, TypeError, ValueError, yaml.YAMLError):
            continue
        if isinstance(value, int | float):
            out[spec.name] = float(value)
    return out


def write_outputs(options: CompareOptions, plan: list[AttemptSpec]
                  ) -> tuple[dict[str, Any], dict[str, Path]]:
    """Write every output of the comparison from the attempts' folders; returns the summary
    and name -> path."""
    from autobiopsy.compare.figures import error_boxplot, force_plot
    from autobiopsy.compare.html import write_html
    from autobiopsy.compare.summary import attempts_csv, collect, summarise, table_md
    from autobiopsy.reporting.page import figure_png

    out_dir = options.out_dir
    data = collect(plan)
    summary = summarise(plan, data, options.phantoms, options.sets)
    paths = {name: out_dir / name for name in OUTPUTS}
    _write(paths["summary.json"], json.dumps(summary, indent=2, allow_nan=False) + "\n")
    _write(paths["table.md"], table_md(summary))
    _write(paths["attempts.csv"], attempts_csv(data))
    errors_png = figure_png(error_boxplot(data), dpi=90)
    force_png = figure_png(force_plot(data, _desired_force(plan)), dpi=90)
    paths["errors.png"].write_bytes(errors_png)
    paths["force.png"].write_bytes(force_png)
    write_html(paths["compare.html"], summary, {
        "errors": ("Targeting error per target and mode (box: quartiles; whiskers: 1.5 IQR)",
                   errors_png),
        "force": ("Contact force along the probe axis at every scan frame, per mode",
                  force_png)})
    return summary, paths


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
