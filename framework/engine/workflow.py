"""The workflow engine: runs the declared steps (:mod:`autobiopsy.engine.steps`) in order,
times and records every step and sub-step, and makes the rig safe on any failure.

Before a step the engine checks what the step declares: the slots it ``needs`` (a missing one
ends the workflow, the run is ``partial``) and the data it ``consumes`` (produced by earlier
steps); after it, that the step produced what it declared. A step or sub-step that raises
:class:`~autobiopsy.engine.steps.StepSkipped` is recorded as skipped and the workflow goes on.

On an error in any step, a bug in a plugin, Ctrl-C, SIGTERM or SIGHUP, the engine stops the
arm, retracts the needle, keeps everything recorded so far, and the report names the failing
step and the error. Signals that arrive during that safe stop are deferred until it is done,
so a second Ctrl-C cannot skip retracting the needle.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import Any

from autobiopsy.components import Registry, default_registry
from autobiopsy.engine.recorder import RunRecorder, check_run_dir, default_run_dir, finite_json
from autobiopsy.engine.rig import Rig, build_rig
from autobiopsy.engine.steps import STEPS, StepContext, StepSkipped
from autobiopsy.engine.steps.base import StepFn
from autobiopsy.errors import AutobiopsyError, Interrupted, PluginError
from autobiopsy.memory import keep_freed_memory
from autobiopsy.model import StepRecord, TrialReport
from autobiopsy.profiles import Profile, load_profile
from autobiopsy.provenance import provenance

log = logging.getLogger("autobiopsy.engine")

STOP_SIGNALS = tuple(s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM",
                                                                     "SIGHUP")) if s)
"""Signals that stop a run safely (as Ctrl-C does)."""


class Engine:
    """Runs one profile.

    Args:
        profile: a loaded :class:`Profile`.
        out_dir: run folder; default ``runs/<profile>-<timestamp>``.
        registry: the plugin registry (default: the process-wide one).
        force: replace an earlier run in ``out_dir`` (cleared first).

    Raises:
        ConfigError: ``out_dir`` cannot be used (it holds a run and not ``force``, holds
            other files, or cannot be created). A folder locked by a concurrent run is refused
            when :meth:`run` starts.
    """

    def __init__(self, profile: Profile, out_dir: str | Path | None = None,
                 registry: Registry | None = None, force: bool = False) -> None:
        self.profile = profile
        self.registry = registry if registry is not None else default_registry()
        self.run_dir = Path(out_dir) if out_dir is not None else default_run_dir(profile.name)
        self.force = force
        check_run_dir(self.run_dir, force)
        self.run_id = self.run_dir.name
        self.rig = Rig()
        self.data: dict[str, Any] = {}
        self.report = TrialReport(profile=profile.name, seed=profile.seed,
                                  started=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                  provenance=provenance())
        self._t0 = 0.0
        self._failed_at: str | None = None
        self._stopping = False
        self._deferred: list[str] = []
        self.recorder: RunRecorder | None = None

    # --- public ---------------------------------------------------------------------------
    def run(self) -> TrialReport:
        """Run the workflow; always returns the report (status says how it ended).

        Raises:
            ConfigError: only before anything ran: the run folder is locked by another run.
        """
        self._t0 = time.perf_counter()
        keep_freed_memory()  # freed arrays reused, not faulted in again (autobiopsy.memory)
        self.recorder = RunRecorder(self.run_dir, force=self.force)
        root = logging.getLogger("autobiopsy")
        root.addHandler(self.recorder.log_handler)
        if root.level == logging.NOTSET or root.level > logging.INFO:
            root.setLevel(logging.INFO)
        self.recorder.write_profile(self.profile.model_dump(mode="json", exclude={"source"}))
        self.report.artifacts["profile"] = "profile.yaml"
        self._save()
        with self._stop_signals():
            self._run_steps()
            try:
                self._stopping = True
                for problem in self.rig.close():
                    log.warning(problem)
                self.report.wall_s = time.perf_counter() - self._t0
                for what in self._deferred:
                    self.report.safe_actions.append(f"{what} during the safe stop: deferred")
                self._save()
                self.registry.notify("autobiopsy_run_finished", report=self.report,
                                     run_dir=str(self.run_dir), extra={"data": self.data})
            finally:
                root.removeHandler(self.recorder.log_handler)
                self.recorder.close()
        return self.report

    def _run_steps(self) -> None:
        failing = "build"
        try:
            self._timed("build", self._build)
            failing = "connect"
            self._timed("connect", self._connect)
            ctx = self._context()
            stop_after = self.profile.workflow.stop_after
            for step in STEPS:
                missing = [k for k in step.needs if not self.rig.has(k)]
                absent = [d for d in step.consumes if d not in self.data]
                if missing or absent:
                    reason = (f"not configured: {', '.join(missing)}" if missing else
                              f"needs {', '.join(absent)}, which no earlier step produced")
                    self._skip(step.name, reason)
                    break
                failing = step.name
                self._timed(step.name, lambda s=step: s.run(ctx))  # type: ignore[misc]
                lost = [d for d in step.produces if d not in self.data]
                if lost:
                    raise PluginError(f"step {step.name} did not produce {', '.join(lost)}")
                if stop_after == step.name:
                    self.report.status = "partial"
                    break
            else:
                self.report.status = "completed"
            if self.report.status == "running":
                self.report.status = "partial"
        except (KeyboardInterrupt, Interrupted) as exc:
            self._stopping = True
            self._fail(failing, exc, interrupted=True)
        except AutobiopsyError as exc:
            self._stopping = True
            self._fail(failing, exc)
        except Exception as exc:  # a bug in a plugin: still make the rig safe and report it
            self._stopping = True
            log.error("unexpected error in %s:\n%s", failing, traceback.format_exc())
            self._fail(failing, exc)

    # --- signals --------------------------------------------------------------------------
    @contextmanager
    def _stop_signals(self) -> Iterator[None]:
        """SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted` while the steps run, and are
        deferred (logged, not raised) once the safe stop has begun. Only in the main thread
        (Python delivers signals there); elsewhere the process's own handling applies."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        saved = {s: signal.getsignal(s) for s in STOP_SIGNALS}

        def on_signal(signum: int, frame: FrameType | None) -> None:
            name = signal.Signals(signum).name
            if self._stopping:
                log.warning("%s during the safe stop: finishing it first", name)
                self._deferred.append(name)
                return
            self._stopping = True
            raise Interrupted(f"stopped by {name}")

        for s in STOP_SIGNALS:
            signal.signal(s, on_signal)
        try:
            yield
        finally:
            for s, handler in saved.items():
                signal.signal(s, handler)

    # --- step machinery -------------------------------------------------------------------
    def _context(self) -> StepContext:
        assert self.recorder is not None
        return StepContext(profile=self.profile, rig=self.rig, report=self.report,
                           recorder=self.recorder, run_dir=self.run_dir, run_id=self.run_id,
                           notify=self.registry.notify, substep=self._substep,
                           device_time=self._device_time, save=self._save, data=self.data)

    def _device_time(self) -> float | None:
        arm = self.rig.get("arm")
        if arm is None or not arm.connected:
            return None
        try:
            return float(arm.state().time_s)
        except AutobiopsyError:
            return None

    def _substep(self, name: str, fn: StepFn) -> dict[str, Any] | None:
        """Run ``fn`` as a recorded sub-step; None when it was skipped."""
        record = self._timed(name, fn)
        return None if record.status == "skipped" else record.summary

    def _timed(self, step: str, fn: StepFn) -> StepRecord:
        """Run ``fn`` as the recorded step ``step``: ``running`` in the report while it runs,
        then ``ok``, ``skipped`` (it raised :class:`StepSkipped`), ``failed`` or
        ``interrupted`` (the exception goes on)."""
        self.registry.notify("autobiopsy_step_started", step=step, run_id=self.run_id,
                             run_dir=str(self.run_dir))
        record = StepRecord(step=step, status="running",
                            started_at=time.perf_counter() - self._t0)
        self.report.steps.append(record)
        self._save()
        t_dev = self._device_time()
        t0, c0 = time.perf_counter(), time.process_time()
        log.info("step %s", step)
        try:
            record.summary = finite_json(fn() or {})
            record.status = "ok"
        except StepSkipped as exc:
            record.status = "skipped"
            record.error_type = type(exc.cause).__name__ if exc.cause is not None else None
            record.error = exc.reason
            record.summary = {"reason": exc.reason}
            log.warning("%s skipped: %s", step, exc.reason)
        except BaseException as exc:
            interrupted = isinstance(exc, KeyboardInterrupt | Interrupted)
            record.status = "interrupted" if interrupted else "failed"
            record.error_type = type(exc).__name__
            record.error = str(exc) or type(exc).__name__
            if self._failed_at is None:
                self._failed_at = step
            raise
        finally:
            record.wall_s = time.perf_counter() - t0
            record.cpu_s = time.process_time() - c0
            t_end = self._device_time()
            if t_dev is not None and t_end is not None:
                record.device_s = t_end - t_dev
            self.registry.notify("autobiopsy_step_finished", record=record,
                                 run_id=self.run_id, run_dir=str(self.run_dir))
            self._save()
        return record

    def _skip(self, step: str, reason: str) -> None:
        self.report.steps.append(StepRecord(step=step, status="skipped",
                                            started_at=time.perf_counter() - self._t0,
                                            summary={"reason": reason}))
        self.report.status = "partial"
        log.info("workflow ends before %s (%s)", step, reason)

    def _fail(self, step: str | None, exc: BaseException, interrupted: bool = False) -> None:
        self.report.status = "interrupted" if interrupted else "failed"
        self.report.failed_step = self._failed_at or step
        self.report.error_type = type(exc).__name__
        self.report.error = str(exc) or type(exc).__name__
        log.error("%s in step %s: %s", self.report.error_type, step, self.report.error)
        self.report.safe_actions.extend(self._make_safe())

    def _make_safe(self) -> list[str]:
        """Stop the arm, retract the needle, release the controller; never raises."""
        actions: list[str] = []
        arm, needle = self.rig.get("arm"), self.rig.get("needle_driver")
        if arm is not None and arm.connected:
            try:
                arm.stop()
                actions.append("arm stopped")
            except Exception as exc:
                actions.append(f"arm stop failed: {type(exc).__name__}: {exc}")
        if needle is not None and needle.connected:
            try:
                needle.stop()
                if self.data.get("needle_inserted") or needle.state().depth_m > 0:
                    needle.retract()
                    self.data["needle_inserted"] = False
                    actions.append("needle retracted")
            except Exception as exc:
                actions.append(f"needle retract failed: {type(exc).__name__}: {exc}")
        controller = self.rig.get("controller")
        if arm is not None and arm.connected and controller is not None:
            try:
                controller.release(arm)
            except Exception as exc:
                actions.append(f"controller release failed: {type(exc).__name__}: {exc}")
        for a in actions:
            log.warning("safe action: %s", a)
        return actions

    def _save(self) -> None:
        if self.recorder is not None:
            self.report.wall_s = time.perf_counter() - self._t0
            self.recorder.write_report(self.report)

    # --- build and connect ----------------------------------------------------------------
    def _build(self) -> dict[str, Any]:
        self.rig = build_rig(self.profile, self.registry)
        self.report.components = dict(self.rig.components)
        return {"components": dict(self.rig.components)}

    def _connect(self) -> dict[str, Any]:
        names = []
        for dev in self.rig.devices():
            dev.connect()
            names.append(dev.name)
        return {"devices": names}


def run(profile: Profile | str | Path, out_dir: str | Path | None = None,
        registry: Registry | None = None, force: bool = False) -> TrialReport:
    """Load ``profile`` if given as a path, run it, and return the report."""
    prof = profile if isinstance(profile, Profile) else load_profile(profile, registry)
    return Engine(prof, out_dir=out_dir, registry=registry, force=force).run()


__all__ = ["STEPS", "Engine", "run"]
