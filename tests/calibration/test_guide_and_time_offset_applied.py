"""The engine applies the guide and time-offset calibrations of the profile's calibration
file: the guide is commanded the planned angle minus the guide offset, and frames are stamped
from the arm's recorded states at their time + the offset (tests/calibration/
test_time_offset_stamping.py); the fakes' frames, all stamped 0 s, never meet the arm's clock,
so each frame falls back on one hold of the latency."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from autobiopsy.calibration import file as calfile
from autobiopsy.calibration.apply import guide_offset_rad, time_offset_s
from autobiopsy.calibration.model import CalibrationFile, CalibrationResult, GuideFit
from autobiopsy.components import Registry
from autobiopsy.engine import Engine
from autobiopsy.model import MotionResult
from autobiopsy.profiles import load_profile
from tests import fakes

OFFSET_RAD = 0.01
DELTA_S = -0.04


def _calibration(tmp_path: Path) -> Path:
    cal = CalibrationFile(profile="fake", results={
        "guide": CalibrationResult(kind="guide", guide=GuideFit(
            slope_px_per_rad=75.0, intercept_px=20.0, offset_rad=OFFSET_RAD)),
        "time-offset": CalibrationResult(kind="time-offset", time_offset_s=DELTA_S)})
    return calfile.write(tmp_path / "rig.calibration.yaml", cal)


def test_the_helpers_read_the_file_and_default_to_zero(tmp_path: Path) -> None:
    cal = calfile.read(_calibration(tmp_path))
    assert guide_offset_rad(cal) == OFFSET_RAD and time_offset_s(cal) == DELTA_S
    assert guide_offset_rad(None) == 0.0 and time_offset_s(CalibrationFile()) == 0.0


@pytest.mark.parametrize("calibrated", [False, True])
def test_the_run_commands_the_corrected_angle_and_falls_back_on_one_hold_per_frame(
        registry: Registry, write_profile: Any, tmp_path: Path, monkeypatch: Any,
        calibrated: bool) -> None:
    data = fakes.full_profile_data()
    if calibrated:
        data["calibration"] = str(_calibration(tmp_path))
    holds: list[float] = []

    def hold(self: Any, arm: Any, duration_s: float) -> MotionResult:
        holds.append(duration_s)
        arm.time_s += duration_s
        return MotionResult(reached=True, final_pose=arm.probe_pose(), position_error_m=0.0,
                            duration_s=duration_s)

    monkeypatch.setattr(fakes.FakeController, "hold", hold)
    profile = load_profile(write_profile(data), registry)
    report = Engine(profile, out_dir=tmp_path / "run", registry=registry).run()
    insertion = report.insertions[0]
    plan = insertion.plan  # as aimed from the reached pose
    expected = plan.angle_rad - (OFFSET_RAD if calibrated else 0.0)
    assert insertion.achieved_angle_rad == pytest.approx(expected)
    waited = [h for h in holds if h == pytest.approx(-DELTA_S)]
    frames = fakes.JOURNAL.count("ultrasound.frame")  # scan, confirmation and needle frames
    assert frames > report.frames > 0
    # calibrated: each frame is older than every recorded state, so one hold and a new frame
    assert (2 * len(waited) == frames) if calibrated else not waited


def test_an_offset_that_takes_the_guide_out_of_its_range_skips_the_lesion(
        registry: Registry, write_profile: Any, tmp_path: Path) -> None:
    cal = CalibrationFile(profile="fake", results={
        "guide": CalibrationResult(kind="guide", guide=GuideFit(
            slope_px_per_rad=75.0, intercept_px=20.0, offset_rad=1.0))})
    data = fakes.full_profile_data()
    data["calibration"] = str(calfile.write(tmp_path / "far.calibration.yaml", cal))
    profile = load_profile(write_profile(data), registry)
    report = Engine(profile, out_dir=tmp_path / "run", registry=registry).run()
    sub = next(s for s in report.steps if s.step == "needle[0]")
    assert sub.status == "skipped" and "outside the guide's range" in (sub.error or "")
    assert "needle.set_angle" not in fakes.JOURNAL and not report.insertions
