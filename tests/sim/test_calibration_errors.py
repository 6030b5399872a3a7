"""The error terms the guide and time-offset calibrations measure: the guide's systematic
angle offset (fixed per run) and the ultrasound frames' latency (a frame shows the probe where
it was ``latency_s`` before its timestamp)."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.hardware.sim.error_model import ErrorModel, NeedleErrors, UltrasoundNoise, perfect
from autobiopsy.hardware.sim.needle_physics import NeedlePhysics
from autobiopsy.hardware.sim.phantom import seeded_rng
from autobiopsy.hardware.sim.pose_history import PoseHistory
from autobiopsy.hardware.sim.ultrasound import SimUltrasound, SimUltrasoundConfig
from autobiopsy.imaging import probe_to_pixels
from autobiopsy.kinematics import RobotModel
from autobiopsy.tool import NeedleGuideGeometry
from tests.sensors.rig import make_world, place_probe, probe_over
from tests.sensors.test_ultrasound_model import bright_centroid


def _in_plane_angle(d_u: np.ndarray) -> float:
    return float(np.arctan2(d_u[0], d_u[2]))


def test_guide_offset_is_fixed_per_run_seeded_and_added_to_every_insertion() -> None:
    errors = NeedleErrors(tilt_sd_rad=0.0, angle_offset_sd_rad=0.01, angle_sd_rad=0.0,
                          deflection_per_m=0.0)
    guide = NeedleGuideGeometry()
    needle = NeedlePhysics(guide, errors, lambda s: seeded_rng(3, s))
    offset = needle.angle_offset_rad
    assert offset != 0.0
    for angle in (0.3, 0.6):  # two insertions, two angles: the same offset
        needle.set(angle, 0.05)
        assert _in_plane_angle(needle.straight_u()[1]) == pytest.approx(angle + offset,
                                                                        abs=1e-12)
        needle.set(angle, 0.0)
    again = NeedlePhysics(guide, errors, lambda s: seeded_rng(3, s))
    assert again.angle_offset_rad == offset  # seeded
    other = NeedlePhysics(guide, errors, lambda s: seeded_rng(4, s))
    assert other.angle_offset_rad != offset
    # its own stream: the per-insertion and tilt draws do not move when it is switched on
    without = NeedlePhysics(guide, errors.model_copy(update={"angle_offset_sd_rad": 0.0,
                                                             "tilt_sd_rad": 0.01}),
                            lambda s: seeded_rng(3, s))
    with_ = NeedlePhysics(guide, errors.model_copy(update={"tilt_sd_rad": 0.01}),
                          lambda s: seeded_rng(3, s))
    assert without.angle_offset_rad == 0.0 and with_.tilt_rad == without.tilt_rad


def test_perfect_zeroes_both_terms_and_the_defaults_are_on() -> None:
    assert perfect().needle.angle_offset_sd_rad == 0.0
    assert perfect().ultrasound.latency_s == 0.0
    default = ErrorModel()
    assert default.needle.angle_offset_sd_rad > 0.0 and default.ultrasound.latency_s > 0.0


def test_pose_history_interpolates_and_clamps() -> None:
    h = PoseHistory(span_s=0.004, dt_s=0.001)
    assert h.at(0.0) is None
    for k in range(20):  # more samples than it keeps: the oldest are dropped
        h.append(k * 1e-3, tf.make(tf.rotz(0.1 * k), [0.01 * k, 0.0, 0.0]))
    T = h.at(0.0175)
    assert T is not None
    assert T[0, 3] == pytest.approx(0.175)
    assert tf.axis_angle(T[:3, :3])[2] == pytest.approx(1.75)
    newest, oldest = h.at(1.0), h.at(-1.0)
    assert newest is not None and oldest is not None
    assert newest[0, 3] == pytest.approx(0.19)
    assert 0.0 < oldest[0, 3] < 0.19 - 0.004 * 10 + 1e-9  # clamped to the oldest kept
    h.append(0.019, tf.make(translation=[1.0, 0.0, 0.0]))  # same time: replaces
    newest = h.at(1.0)
    assert newest is not None and newest[0, 3] == 1.0
    h.clear()
    assert len(h) == 0 and h.at(0.0) is None


def test_a_late_frame_shows_the_probe_where_it_was_latency_before() -> None:
    """A moving probe: the lesion appears at the pixel predicted by the pose ``latency_s``
    before the frame's timestamp, not by the pose at it."""
    latency = 0.05
    errors = perfect().model_copy(update={"ultrasound": UltrasoundNoise(
        speckle=False, electronic_noise_db=None, echo_clutter=0.0, latency_s=latency)})
    world = make_world(errors)
    try:
        lesion = world.lesions_truth()[1]
        start = probe_over(world, lesion.center, lateral_m=-0.006)
        place_probe(world, start)
        goal = probe_over(world, lesion.center, lateral_m=0.006)
        q0 = world.joint_states()[0]
        q1 = RobotModel(world.description).ik(goal @ tf.inverse(world.tool.T_E_U.matrix),
                                              q0=q0)
        for s in np.linspace(0.0, 1.0, 200)[:150]:  # 12 mm in 0.2 s, stopped at 0.15 s
            world.command_positions(q0 + s * (q1 - q0))
            world.step(1)
        us = SimUltrasound(SimUltrasoundConfig(),
                           BuildContext(seed=0, slot="ultrasound", world=world))
        us.connect()
        frame = us.frame()
        assert frame.timestamp == pytest.approx(world.time_s)
        history = world.probe_history
        assert history is not None
        then = history.at(world.time_s - latency)
        assert then is not None

        def pixel(T: np.ndarray) -> np.ndarray:
            return probe_to_pixels(tf.apply(tf.inverse(T), lesion.center))[0]

        at_then, at_now = pixel(then), pixel(world.probe_pose_true())
        assert np.linalg.norm(at_then - at_now) > 3.0  # the probe moved in the latency
        measured = bright_centroid(frame.image, at_then)
        assert np.linalg.norm(measured - at_then) < 1.0
    finally:
        world.close()
