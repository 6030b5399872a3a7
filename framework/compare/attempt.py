"""One attempt of a comparison, run by the engine in the calling process (a worker process,
a Ray task, or the command itself), exactly as ``autobiopsy run`` runs a profile.

Besides the run folder the engine writes, the attempt records the contact force at every scan
frame (``force_trace.csv``: arm clock in seconds, axial force in newtons, contact) and, last,
its outcome (``attempt.json``). A run the engine reports ``interrupted`` (the user stopped it)
writes no outcome, so the next ``compare`` redoes it; every other ending, a failed run or an
exception before the run started, is an outcome that is counted.
"""

from __future__ import annotations

import csv
import fcntl
import json
import os
import shutil
import socket
import time
import traceback
from pathlib import Path
from typing import Any

from autobiopsy.compare.plan import ATTEMPT_FILE, AttemptSpec, attempt_overrides, read_outcome
from autobiopsy.hookspecs import hookimpl

RUN_REPORT_PLUGIN = "report"
"""The entry point of the observer writing each run's ``report.html``
(:mod:`autobiopsy.reporting.plugin`), left out of an attempt unless asked."""
LOCK = ".lock"
"""The engine's run-folder lock (:data:`autobiopsy.engine.recorder.LOCK`; that module imports
OpenCV, so the name is repeated here)."""
FORCE_FILE = "force_trace.csv"
"""Per scan frame: ``time_s`` (arm clock, s), ``force_n`` (along the probe axis, pushing into
the skin > 0, N), ``in_contact`` (0/1)."""


class ForceTrace:
    """An observer that keeps the axial contact force at every scan frame.

    The force is the environment's force on the probe (``ArmState.wrench``, base frame B)
    projected on the probe axis ``z_U`` taken from the frame's probe pose ``T_B^U``, sign
    flipped so that pushing into the skin is positive (as the controllers report it).
    """

    def __init__(self) -> None:
        self.rows: list[tuple[float, float, int]] = []

    @hookimpl
    def autobiopsy_frame_acquired(self, frame: Any, arm_state: Any) -> None:
        """Record one frame's time (s), axial force (N) and contact."""
        if frame.probe_pose is None:
            return
        axis = frame.probe_pose.matrix[:3, 2]
        w = arm_state.wrench
        force = -float(w[0] * axis[0] + w[1] * axis[1] + w[2] * axis[2])
        self.rows.append((float(arm_state.time_s), force, int(bool(frame.in_contact))))

    def write(self, path: Path) -> None:
        """Write the rows as CSV (header ``time_s,force_n,in_contact``)."""
        tmp = path.with_name(path.name + ".tmp")
        with tmp.open("w", newline="", encoding="utf-8") as fh:
            out = csv.writer(fh)
            out.writerow(["time_s", "force_n", "in_contact"])
            for t, f, c in self.rows:
                out.writerow([f"{t:.4f}", f"{f:.4f}", c])
        os.replace(tmp, path)


def read_force_trace(run_dir: str | Path) -> list[tuple[float, float, int]]:
    """The rows of an attempt's ``force_trace.csv`` (empty when there is none)."""
    path = Path(run_dir) / FORCE_FILE
    if not path.exists():
        return []
    with path.open(encoding="utf-8") as fh:
        return [(float(r["time_s"]), float(r["force_n"]), int(r["in_contact"]))
                for r in csv.DictReader(fh)]


def wait_unlocked(run_dir: Path, poll_s: float = 0.5) -> None:
    """Wait while a run holds the folder's lock (a worker of a killed ``compare`` that is
    still finishing this attempt), so that it is neither cleared under it nor refused."""
    lock = run_dir / LOCK
    if not lock.exists():
        return
    with lock.open("a+") as fh:
        while True:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                time.sleep(poll_s)
                continue
            fcntl.flock(fh, fcntl.LOCK_UN)
            return


def write_outcome(run_dir: Path, outcome: dict[str, Any]) -> None:
    """Write ``attempt.json`` atomically (the attempt counts as ended once it exists)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    tmp = run_dir / (ATTEMPT_FILE + ".tmp")
    tmp.write_text(json.dumps(outcome, indent=2, allow_nan=False), encoding="utf-8")
    os.replace(tmp, run_dir / ATTEMPT_FILE)


def run_attempt(spec_json: dict[str, Any]) -> dict[str, Any]:
    """Run one attempt into its run folder (cleared first: a folder left by a killed attempt
    is redone) and return its outcome.

    Args:
        spec_json: :meth:`AttemptSpec.as_json` of the attempt (plain data, so that it crosses
            process and machine boundaries).

    Returns:
        The outcome: the spec's fields, ``status`` (the report's: ``completed``, ``partial``,
        ``failed``, ``interrupted``; or ``error`` when the run could not start), the failing
        step and error, ``wall_s`` (s), ``host`` and ``pid``. Every status but ``interrupted``
        is also written to ``attempt.json``.
    """
    spec = AttemptSpec.from_json(spec_json)
    run_dir = Path(spec.run_dir)
    wait_unlocked(run_dir)
    ended = read_outcome(run_dir)
    if ended is not None:  # an orphaned worker of a killed compare finished it meanwhile
        return ended
    if run_dir.exists():
        shutil.rmtree(run_dir)
    outcome: dict[str, Any] = {**spec.as_json(), "status": "error", "failed_step": None,
                               "error_type": None, "error": None, "wall_s": 0.0,
                               "host": socket.gethostname(), "pid": os.getpid()}
    t0 = time.perf_counter()
    trace = ForceTrace()
    try:
        from autobiopsy.components import default_registry
        from autobiopsy.engine import Engine
        from autobiopsy.profiles import load_profile

        registry = default_registry()
        prof = load_profile(spec.profile, registry, overrides=attempt_overrides(spec))
        page = None if spec.run_report else registry.pm.get_plugin(RUN_REPORT_PLUGIN)
        if page is not None:
            registry.pm.unregister(name=RUN_REPORT_PLUGIN)
        registry.pm.register(trace, name=f"compare-force-trace-{id(trace)}")
        try:
            report = Engine(prof, out_dir=run_dir, registry=registry).run()
        finally:
            registry.pm.unregister(trace)
            if page is not None:
                registry.pm.register(page, name=RUN_REPORT_PLUGIN)
        outcome.update(status=report.status, failed_step=report.failed_step,
                       error_type=report.error_type, error=report.error)
    except Exception as exc:
        outcome.update(error_type=type(exc).__name__, error=str(exc) or repr(exc),
                       traceback=traceback.format_exc(limit=8))
    outcome["wall_s"] = time.perf_counter() - t0
    if outcome["status"] != "interrupted":
        if trace.rows:
            run_dir.mkdir(parents=True, exist_ok=True)
            trace.write(run_dir / FORCE_FILE)
        write_outcome(run_dir, outcome)
    return outcome
