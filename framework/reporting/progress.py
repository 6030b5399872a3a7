"""Live progress of ``autobiopsy run``: an observer of the run's hooks that shows the step
running, frame k of n during the scan with contact and detections so far, lesion k of m during
the needles, the time elapsed and an estimate of the time left, on standard error with rich.

The numbers come from the hooks alone: n is the ``scan_plan`` step's ``poses``, m the lesions
the clusterer found with enough support to be targeted (``autobiopsy_lesion_found``, seen in at
least ``workflow.min_support_frames`` frames, at most ``workflow.max_lesions`` of them), k the
frames acquired and the ``needle[...]`` sub-steps started for those lesions (the needles step
skips the others at once). The time left is that of the phase
with a count (the scan: frames left × the mean time between frames so far, from the second
frame on; the needles: lesions left × the mean time per lesion so far, from the second on).

:class:`RunProgress` always records the sequence of states (:attr:`RunProgress.states`); it
draws only when given a console that is a terminal, so a run whose output goes to a file or a
pipe prints no progress and no control characters.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from types import TracebackType
from typing import Any

from rich.console import Console
from rich.text import Text

from autobiopsy.hookspecs import hookimpl

FINISHING = "finishing (report.html)"
"""The step shown once the steps are over, while the observers write the run's files."""


@dataclass(frozen=True)
class ProgressState:
    """One moment of a run, as the progress line shows it.

    ``frame``/``frames`` count scan frames acquired / planned (``frames`` None until the scan
    is planned); ``in_contact`` counts frames taken in skin contact, ``touching`` is the last
    frame's contact (None: unknown); ``lesion``/``lesions``
    count needle sub-steps started / lesions to target; times in seconds.
    """

    step: str = ""
    frame: int = 0
    frames: int | None = None
    in_contact: int = 0
    touching: bool | None = None
    detections: int = 0
    lesion: int = 0
    lesions: int | None = None
    elapsed_s: float = 0.0
    remaining_s: float | None = None

    def line(self) -> str:
        """The progress line: ``scan · frame 12/131 · in contact, 100 % so far · 3 detections
        · ...``."""
        parts = [self.step or "starting"]
        if self.frames is not None and (self.step == "scan" or self.frame):
            parts.append(f"frame {self.frame}/{self.frames}")
            if self.frame:
                now = {True: "in contact", False: "NO CONTACT", None: "contact"}[self.touching]
                parts.append(f"{now}, {100.0 * self.in_contact / self.frame:.0f} % so far")
            parts.append(f"{self.detections} detection{'s' * (self.detections != 1)}")
        if self.lesion:
            parts.append(f"lesion {self.lesion}/{self.lesions if self.lesions else '?'}")
        parts.append(f"elapsed {_clock(self.elapsed_s)}")
        if self.remaining_s is not None:
            phase = "the scan" if self.step == "scan" else "the needles"
            parts.append(f"~{_clock(self.remaining_s)} left in {phase}")
        return " · ".join(parts)


def _clock(seconds: float) -> str:
    s = max(0, round(seconds))
    return f"{s // 60:d}:{s % 60:02d}"


class RunProgress:
    """The observer (register it on the run's registry, then use it as a context manager).

    Args:
        console: where to draw (standard error); nothing is drawn unless it is a terminal.
        title: shown before the state, e.g. ``sim-impedance (seed 7)``.
        max_lesions: the profile's ``workflow.max_lesions`` (bounds m).
        min_support_frames: the profile's ``workflow.min_support_frames`` (a lesion seen in
            fewer frames is not targeted, so not counted in m).
        clock: seconds, monotonic (a test passes its own).
    """

    def __init__(self, console: Console | None = None, title: str = "",
                 max_lesions: int | None = None, min_support_frames: int = 0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.console = console
        self.title = title
        self.max_lesions = max_lesions
        self.min_support_frames = min_support_frames
        self.clock = clock
        self.states: list[ProgressState] = []
        self._state = ProgressState()
        self._t0 = clock()
        self._phase_t0: float | None = None
        self._seen: set[int] = set()
        self._targets: set[int] = set()
        self._live: Any = None

    @property
    def enabled(self) -> bool:
        """Whether it draws: a console that is a terminal."""
        return self.console is not None and self.console.is_terminal

    # --- context ---------------------------------------------------------------------------
    def __enter__(self) -> RunProgress:
        self._t0 = self.clock()
        if self.enabled:
            from rich.live import Live

            self._live = Live(self._render(), console=self.console, transient=True,
                              refresh_per_second=4, get_renderable=self._render)
            self._live.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._live is not None:
            self._live.stop()
            self._live = None

    def _render(self) -> Text:
        state = replace(self._state, elapsed_s=self.clock() - self._t0)
        text = Text()
        if self.title:
            text.append(self.title + " · ", style="bold")
        text.append(state.line())
        return text

    # --- state -----------------------------------------------------------------------------
    def _update(self, **changes: Any) -> None:
        now = self.clock()
        state = replace(self._state, **changes, elapsed_s=now - self._t0)
        state = replace(state, remaining_s=self._remaining(state, now))
        self._state = state
        self.states.append(state)
        if self._live is not None:
            self._live.refresh()

    def _remaining(self, s: ProgressState, now: float) -> float | None:
        if self._phase_t0 is None:
            return None
        spent = now - self._phase_t0
        if s.step == "scan" and s.frames and s.frame > 1:
            # the clock started at the first frame (the approach to the skin is not a frame)
            return spent / (s.frame - 1) * max(s.frames - s.frame, 0)
        if s.step.startswith("needle") and s.lesions and s.lesion > 1:
            return spent / (s.lesion - 1) * max(s.lesions - s.lesion + 1, 0)
        return None

    # --- hooks -----------------------------------------------------------------------------
    @hookimpl
    def autobiopsy_step_started(self, step: str) -> None:
        """A step or sub-step starts: the scan and the needles start their clocks."""
        if step == "scan":
            self._phase_t0 = None  # started by the first frame
            self._update(step=step, frame=0, in_contact=0, touching=None, detections=0)
        elif step.startswith("needle["):
            label = step[len("needle["):].rstrip("]")
            known = int(label) if label.lstrip("-").isdigit() else None
            if known in self._seen and known not in self._targets:
                self._update(step=step)  # skipped at once: too little support
                return
            if self._state.lesion == 0:
                self._phase_t0 = self.clock()
            self._update(step=step, lesion=self._state.lesion + 1)
        else:
            if step == "needles":
                self._phase_t0 = None
            self._update(step=step)

    @hookimpl
    def autobiopsy_step_finished(self, record: Any) -> None:
        """``scan_plan`` gives n (its ``poses``)."""
        if record.step == "scan_plan" and record.status == "ok":
            poses = record.summary.get("poses")
            if isinstance(poses, int):
                self._update(frames=poses)

    @hookimpl
    def autobiopsy_frame_acquired(self, frame: Any, detections: list[Any]) -> None:
        """One more frame, with its contact and detections."""
        s = self._state
        if s.frame == 0:
            self._phase_t0 = self.clock()
        touching = None if frame.in_contact is None else bool(frame.in_contact)
        self._update(frame=s.frame + 1, in_contact=s.in_contact + int(bool(touching)),
                     touching=touching,
                     detections=s.detections + len(detections))

    @hookimpl
    def autobiopsy_lesion_found(self, lesion: Any) -> None:
        """One more lesion; a target when seen in enough frames (at most ``max_lesions``)."""
        self._seen.add(int(lesion.label))
        if int(getattr(lesion, "support_frames", 0)) >= self.min_support_frames:
            self._targets.add(int(lesion.label))
        m = len(self._targets)
        self._update(lesions=m if self.max_lesions is None else min(m, self.max_lesions))

    @hookimpl
    def autobiopsy_run_finished(self) -> None:
        """The steps are over; the run's page is written next (this observer is registered
        after the built-in ones, so it hears the hook first)."""
        self._update(step=FINISHING)
