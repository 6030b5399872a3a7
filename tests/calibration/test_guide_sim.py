"""The guide calibration on the simulated rig: the sweep in the phantom (beside a target, where
the skin is flat) recovers the guide offset the error model injects, within 0.5° (a seeded
offset of the default size; no offset is tested on rendered frames in test_guide.py, for
time). The needle must not bend (a water bath in the lab; ``deflection_per_m: 0`` here): with
the default bend the offset found is off by up to ~0.8° (docs/calibration.md). The sweep takes
every other angle of the paper's (30, 32.5, ... 40°) and a faster insertion, for time."""

from __future__ import annotations

import logging
import math

import pytest

from autobiopsy.components import default_registry
from autobiopsy.context import BuildContext
from autobiopsy.engine.rig import build_rig
from autobiopsy.plugins.calibration.guide import GuideCalibrator, GuideConfig
from autobiopsy.profiles import load_profile

pytestmark = pytest.mark.slow


def test_recovers_the_injected_guide_offset_on_the_simulated_rig() -> None:
    registry = default_registry()
    profile = load_profile("profiles/sim-calibration.yaml", registry, overrides=[
        "world.params.errors={needle: {deflection_per_m: 0.0}}",  # the default offset SD
        "stages.controller={plugin: position}",
        "devices.needle_driver.params={insertion_speed_m_s: 0.05}"])
    rig = build_rig(profile, registry)
    try:
        for dev in rig.devices():
            dev.connect()
        world = rig.world
        lesion = world.lesions_truth()[0]
        # 60 mm beside a target, towards the flat middle of the torso: the needle, on the
        # guide's side, passes 15-45 mm from the target's axis and above it
        x, y = float(lesion.center[0]) + 0.06, float(lesion.center[1])
        skin = float(world.phantom.skin_height([[x, y]])[0])
        config = GuideConfig(probe_point_m=(x, y, skin - 0.005), step_deg=2.5, min_views=4)
        calibrator = GuideCalibrator(config, BuildContext(seed=0))
        result = calibrator.calibrate(rig, logging.getLogger("test"))
        true_offset = world.needle.angle_offset_rad
    finally:
        rig.close()
    assert result.guide is not None
    assert abs(true_offset) > 0.002  # seed 7's offset: one to find
    assert abs(result.guide.offset_rad - true_offset) < math.radians(0.5)
    assert result.views.used == len(config.angles_rad())
