"""The time-offset calibration on the simulated rig: the probe swayed over the bead (placed
under the flat middle of the mannequin) recovers the ultrasound latency the error model
injects, within 2 ms (0 and the default; seed 2, whose first frame predates the sway), and
refuses when the frames cannot see the bead."""

from __future__ import annotations

import logging

import pytest

from autobiopsy.calibration.model import CalibrationResult
from autobiopsy.components import default_registry
from autobiopsy.context import BuildContext
from autobiopsy.engine.rig import build_rig
from autobiopsy.errors import CalibrationError
from autobiopsy.hardware.sim.error_model import ErrorModel
from autobiopsy.plugins.calibration.time_offset import TimeOffsetCalibrator, TimeOffsetConfig
from autobiopsy.profiles import load_profile

pytestmark = pytest.mark.slow


# 0 and the default 50 ms; 150 ms: a slow stream, whose frames show the bead ~7 mm from where
# the arm's pose puts it at the sway's top speed (found by target_pixel's wider first search)
@pytest.mark.parametrize("latency_s", [0.0, ErrorModel().ultrasound.latency_s, 0.15])
def test_recovers_the_injected_latency_on_the_simulated_rig(latency_s: float) -> None:
    config = TimeOffsetConfig()  # the bead, put where the defaults look for it
    registry = default_registry()
    profile = load_profile("profiles/sim-calibration.yaml", registry, overrides=[
        f"world.params.errors={{ultrasound: {{latency_s: {latency_s}}}}}",
        f"world.params.calibration.beads=[{{position_m: {list(config.target_m)}}}]",
        "stages.controller={plugin: position}"])
    rig = build_rig(profile, registry)
    try:
        for dev in rig.devices():
            dev.connect()
        calibrator = TimeOffsetCalibrator(config, BuildContext(seed=0))
        result = calibrator.calibrate(rig, logging.getLogger("test"))
    finally:
        rig.close()
    assert result.time_offset_s is not None
    assert abs(result.time_offset_s + latency_s) < 0.002
    assert result.views.used >= config.min_views
    assert result.residual_after["rms_mm"] < 0.5
    assert result.residual_after["rms_mm"] <= result.residual_before["rms_mm"] + 1e-9


def _calibrate_seed(seed: int, bead_m: list[float]) -> CalibrationResult:
    """The time-offset calibration (defaults) on ``sim-calibration`` with ``seed`` (its
    default error model and impedance control, as ``benchmarks/calibration_effect.py``), the
    bead at ``bead_m`` (B)."""
    registry = default_registry()
    profile = load_profile("profiles/sim-calibration.yaml", registry, overrides=[
        f"seed={seed}", f"world.params.calibration.beads=[{{position_m: {bead_m}}}]"])
    rig = build_rig(profile, registry)
    try:
        for dev in rig.devices():
            dev.connect()
        return TimeOffsetCalibrator(TimeOffsetConfig(), BuildContext(seed=0)).calibrate(
            rig, logging.getLogger("test"))
    finally:
        rig.close()


def test_recovers_seed_2s_latency_whose_first_frame_predates_the_sway() -> None:
    """Seed 2's world: the first frame (stamped 33 ms into the motion, showing the probe 50 ms
    earlier, still settling after the contact approach) used to be lifted with the first
    recorded pose, 10.8 mm off, and pulled the estimate to 18 ms (1.36 mm of spread left).
    The probe now holds the start pose for search_s around the sway and only frames the
    track covers are used: 50.1 ms, 0.06 mm."""
    latency_s = ErrorModel().ultrasound.latency_s
    result = _calibrate_seed(2, list(TimeOffsetConfig().target_m))
    assert result.time_offset_s is not None
    assert abs(result.time_offset_s + latency_s) < 0.002
    assert result.residual_after["rms_mm"] < 0.2
    assert result.views.used >= TimeOffsetConfig().min_views


def test_refuses_when_the_frames_do_not_see_the_bead() -> None:
    """The bead 15 mm beside the image plane: the frames find only tissue moving with the
    probe, which lifts to a 3.7 mm spread at any offset; the calibration refuses instead of
    writing an offset."""
    x, y, z = TimeOffsetConfig().target_m
    with pytest.raises(CalibrationError, match=r"still spreads \d+\.\d+ mm \(max_rms_mm 0\.5\)"):
        _calibrate_seed(2, [x, y + 0.015, z])
