"""The time-offset calibration on the simulated rig: the probe swayed over the bead (placed
under the flat middle of the mannequin) recovers the ultrasound latency the error model
injects, within 2 ms (0 and the default)."""

from __future__ import annotations

import logging

import pytest

from autobiopsy.components import default_registry
from autobiopsy.context import BuildContext
from autobiopsy.engine.rig import build_rig
from autobiopsy.hardware.sim.error_model import ErrorModel
from autobiopsy.plugins.calibration.time_offset import TimeOffsetCalibrator, TimeOffsetConfig
from autobiopsy.profiles import load_profile

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("latency_s", [0.0, ErrorModel().ultrasound.latency_s])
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


def test_refuses_when_the_frames_do_not_track_the_bead() -> None:
    """Seed 2's world (default error model, impedance control): the lifted target still spreads
    1.36 mm at the best offset (18 ms for the injected 50: the frames did not track the bead
    alone); the calibration refuses instead of writing that offset."""
    from autobiopsy.errors import CalibrationError

    config = TimeOffsetConfig()
    registry = default_registry()
    profile = load_profile("profiles/sim-calibration.yaml", registry, overrides=[
        "seed=2", f"world.params.calibration.beads=[{{position_m: {list(config.target_m)}}}]"])
    rig = build_rig(profile, registry)
    try:
        for dev in rig.devices():
            dev.connect()
        with pytest.raises(CalibrationError, match=r"still spreads 1\.\d+ mm \(max_rms_mm 0\.5\)"):
            TimeOffsetCalibrator(config, BuildContext(seed=0)).calibrate(
                rig, logging.getLogger("test"))
    finally:
        rig.close()
