"""Live progress of a run: the sequence of states on a run of fakes, nothing drawn without a
terminal, and the command's output clean when it is not one."""

from __future__ import annotations

import io
import itertools
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from rich.console import Console

from autobiopsy.components import Registry
from autobiopsy.engine import Engine
from autobiopsy.profiles import load_profile
from autobiopsy.reporting.progress import ProgressState, RunProgress
from tests import fakes


def _run(progress: RunProgress, write_profile: Any, tmp_path: Path) -> None:
    reg = Registry(plugins=[fakes, progress], autoload=False)
    fakes.JOURNAL.clear()
    profile = load_profile(write_profile(fakes.full_profile_data()), reg)
    with progress:
        report = Engine(profile, out_dir=tmp_path / "run", registry=reg).run()
    assert report.status == "completed", report.error


def test_a_run_goes_through_the_expected_states(write_profile: Any, tmp_path: Path) -> None:
    tick = itertools.count()
    progress = RunProgress(None, max_lesions=10, clock=lambda: float(next(tick)))
    _run(progress, write_profile, tmp_path)
    seen = [(s.step, s.frame, s.frames, s.in_contact, s.detections, s.lesion, s.lesions)
            for s in progress.states]
    steps = list(dict.fromkeys(s[0] for s in seen))
    assert steps == ["build", "connect", "home_needle", "preflight", "camera_pose", "capture",
                     "keypoints", "registration", "roi", "scan_plan", "scan_preflight",
                     "scan", "clustering", "export", "needles", "needle[0]", "assessment",
                     "finishing (report.html)"]
    scan = [s[1:5] for s in seen if s[0] == "scan"]
    assert scan == [(0, 3, 0, 0), (1, 3, 1, 1), (2, 3, 2, 2), (3, 3, 3, 3)]
    assert [s.touching for s in progress.states if s.step == "scan"] == [None, True, True, True]
    assert [s for s in seen if s[0] == "needle[0]"] == [("needle[0]", 3, 3, 3, 3, 1, 1)]
    # frames planned known once scan_plan finished; remaining time from the frames so far
    assert all(s.frames is None for s in progress.states[:10])
    left = [s.remaining_s for s in progress.states if s.step == "scan"]
    # from the second frame on: the time between frames × the frames left
    assert left[:2] == [None, None] and left[2] is not None and left[2] > 0 and left[3] == 0.0
    assert [s.elapsed_s for s in progress.states] == sorted(s.elapsed_s for s in progress.states)


def test_progress_line_and_estimate() -> None:
    s = ProgressState(step="scan", frame=12, frames=131, in_contact=9, detections=1,
                      elapsed_s=75.4, remaining_s=610.0)
    assert s.line() == ("scan · frame 12/131 · contact, 75 % so far · 1 detection · "
                        "elapsed 1:15 · ~10:10 left in the scan")
    assert replace(s, touching=False).line().startswith("scan · frame 12/131 · NO CONTACT, 75 %")
    n = ProgressState(step="needle[3]", frame=131, frames=131, in_contact=131, touching=True,
                      detections=44,
                      lesion=2, lesions=4, elapsed_s=3600.0)
    assert n.line() == ("needle[3] · frame 131/131 · in contact, 100 % so far · "
                        "44 detections · lesion 2/4 · elapsed 60:00")
    now = [0.0]
    p = RunProgress(None, max_lesions=2, min_support_frames=2, clock=lambda: now[0])
    for label, support in ((0, 5), (1, 3), (2, 4), (3, 1)):
        p.autobiopsy_lesion_found(SimpleNamespace(label=label, support_frames=support))
    # lesion 3 (seen once) is not a target; of three targets, max_lesions allows two
    assert (p.states[-1].lesion, p.states[-1].lesions) == (0, 2)
    p.autobiopsy_step_started("needle[0]")  # the needles' clock starts at 0
    assert (p.states[-1].lesion, p.states[-1].remaining_s) == (1, None)
    now[0] = 20.0
    p.autobiopsy_step_started("needle[3]")  # skipped at once: not counted
    assert p.states[-1].lesion == 1
    p.autobiopsy_step_started("needle[1]")  # one lesion took 20 s, this one is left
    assert (p.states[-1].lesion, p.states[-1].remaining_s) == (2, 20.0)
    assert p.states[-1].line().endswith("lesion 2/2 · elapsed 0:20 · ~0:20 left in the "
                                        "needles")


def test_nothing_is_drawn_without_a_terminal(write_profile: Any, tmp_path: Path) -> None:
    buf = io.StringIO()
    progress = RunProgress(Console(file=buf, force_terminal=False), title="fake")
    assert not progress.enabled
    _run(progress, write_profile, tmp_path)
    assert buf.getvalue() == "" and progress.states


def test_a_terminal_gets_the_live_line(write_profile: Any, tmp_path: Path) -> None:
    buf = io.StringIO()
    progress = RunProgress(Console(file=buf, force_terminal=True, width=200), title="fake")
    assert progress.enabled
    _run(progress, write_profile, tmp_path)
    assert "fake · " in buf.getvalue() and "frame 3/3" in buf.getvalue()
