"""The guide calibration on the simulated rig, as the docs tell a lab: the probe and the needle
in the water bath of ``profiles/sim-calibration.yaml`` (hardware/sim/water_bath.py), with the
DEFAULT error model unchanged (the default bend, speckle, noise floor and clutter: the bath,
not a switch, keeps the needle straight and the image clean), recovers the injected guide
offset within 0.5° (seed 7's draw of the default size; no offset is tested on rendered frames
in test_guide.py, for time). The sweep takes every other angle of the paper's (30, 32.5, ...
40°), position control and a faster insertion, for time; the profile's own sweep (every
angle, impedance control) is what ``autobiopsy calibrate guide`` runs (docs/calibration.md)."""

from __future__ import annotations

import logging
import math

import pytest

from autobiopsy.calibration.run import pick_calibrator
from autobiopsy.components import default_registry
from autobiopsy.engine.rig import build_rig
from autobiopsy.hardware.sim.error_model import ErrorModel
from autobiopsy.plugins.calibration.guide import GuideCalibrator
from autobiopsy.profiles import load_profile

pytestmark = pytest.mark.slow


def test_recovers_the_injected_guide_offset_in_the_water_bath() -> None:
    registry = default_registry()
    profile = load_profile("profiles/sim-calibration.yaml", registry, overrides=[
        "stages.controller={plugin: position}",
        "devices.needle_driver.params={insertion_speed_m_s: 0.05}"])
    calibrator = pick_calibrator(profile, "guide", registry)
    assert isinstance(calibrator, GuideCalibrator)
    assert calibrator.config.medium == "water"  # the profile's sweep: in its bath
    config = calibrator.config.model_copy(update={"step_deg": 2.5, "min_views": 4})
    calibrator = GuideCalibrator(config, calibrator.context)
    rig = build_rig(profile, registry)
    try:
        for dev in rig.devices():
            dev.connect()
        world = rig.world
        default = ErrorModel()
        assert world.errors.needle == default.needle  # the default bend: 0.3 /m
        assert world.errors.ultrasound.speckle and world.errors.ultrasound == default.ultrasound
        bath = world.water_bath
        assert bath is not None and bath.contains([config.probe_point_m])[0]
        result = calibrator.calibrate(rig, logging.getLogger("test"))
        true_offset = world.needle.angle_offset_rad
        force = world.contact_state().force_b
    finally:
        rig.close()
    assert result.guide is not None
    assert abs(true_offset) > 0.002  # seed 7's offset: one to find
    assert abs(result.guide.offset_rad - true_offset) < math.radians(0.5)
    assert result.views.used == len(config.angles_rad())
    assert not force.any()  # the face in the water: no skin, no contact force
