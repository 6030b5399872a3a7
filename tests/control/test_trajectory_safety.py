"""Minimum-jerk segments, the force statistics and the force watchdog."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.devices import ArmState
from autobiopsy.errors import ForceLimitExceeded
from autobiopsy.model import Pose
from autobiopsy.plugins.control.safety import ForceStats, ForceWatchdog, axial_force
from autobiopsy.plugins.control.trajectory import (
    PEAK_VELOCITY_FACTOR,
    CartesianSegment,
    JointSegment,
    min_jerk,
    segment_duration,
)


def test_min_jerk_profile():
    s, ds = min_jerk(np.array([0.0, 0.5, 1.0, 1.5]))
    assert np.allclose(s, [0.0, 0.5, 1.0, 1.0])
    assert np.allclose(ds, [0.0, PEAK_VELOCITY_FACTOR, 0.0, 0.0])


def test_joint_segment_ends_at_rest_on_target():
    q0 = np.zeros(7)
    q1 = np.linspace(-0.5, 0.7, 7)
    seg = JointSegment(q0, q1, 0.5, 1e-3)
    assert len(seg) == 500
    assert np.allclose(seg.positions[-1], q1)
    assert np.allclose(seg.velocities[-1], 0.0)
    # Velocities integrate to the positions.
    integ = q0 + np.cumsum(seg.velocities, axis=0) * 1e-3
    assert np.allclose(integ[-1], q1, atol=2e-3)
    peak = np.abs(seg.velocities).max(axis=0)
    assert np.allclose(peak, PEAK_VELOCITY_FACTOR * np.abs(q1 - q0) / 0.5, rtol=1e-3)


def test_segment_duration_respects_limits():
    dq_max = np.full(7, 1.0)
    dq = np.array([0.0, 0.0, 0.8, 0, 0, 0, 0])
    kw = dict(angular_speed_rad_s=1.0, dq_max=dq_max, joint_speed_fraction=0.5,
              min_duration_s=0.05)
    # Joint bound: peak 1.875·0.8/T must stay within 0.5 rad/s.
    assert segment_duration(0.01, 0.0, dq, linear_speed_m_s=1.0, **kw) == pytest.approx(3.0)
    # Cartesian bound: 0.2 m at 0.01 m/s.
    assert segment_duration(0.2, 0.0, dq * 0, linear_speed_m_s=0.01, **kw) == pytest.approx(20)
    assert segment_duration(0.0, 0.0, dq * 0, linear_speed_m_s=0.01, **kw) == 0.05


def test_cartesian_segment_interpolates_pose():
    T0 = tf.make(np.eye(3), [0.0, 0.0, 0.0])
    T1 = tf.make(tf.rotz(0.6), [0.1, -0.2, 0.05])
    seg = CartesianSegment(T0, T1, 0.2, 1e-3)
    assert np.allclose(seg.poses[-1], T1)
    mid = seg.poses[99]
    assert np.allclose(mid[:3, 3], 0.5 * T1[:3, 3], atol=0.02)
    assert np.allclose(tf.axis_angle(mid[:3, :3]), [0, 0, 0.3], atol=0.02)


def test_force_stats_match_numpy():
    rng = np.random.default_rng(0)
    f = rng.normal(5.0, 1.2, 1000)
    contact = f > 4.0
    stats = ForceStats()
    for v, c in zip(f, contact, strict=True):
        stats.add(float(v), bool(c))
    assert stats.mean == pytest.approx(f.mean())
    assert stats.sd == pytest.approx(f.std())
    assert stats.max == pytest.approx(f.max())
    assert stats.out_of_contact_fraction == pytest.approx(1 - contact.mean())


class _StopArm:
    stopped = 0

    def stop(self) -> None:
        self.stopped += 1


def _state(force_z: float) -> ArmState:
    return ArmState(time_s=0.0, q=np.zeros(7), dq=np.zeros(7), tau=np.zeros(7),
                    flange_pose=Pose.identity(), wrench=[0.0, 0.0, force_z, 0.0, 0.0, 0.0])


def test_watchdog_stops_then_raises_above_limit():
    arm = _StopArm()
    wd = ForceWatchdog(arm, limit_n=12.0, contact_threshold_n=0.5)  # type: ignore[arg-type]
    down = np.array([0.0, 0.0, -1.0])  # probe axis pointing down: skin pushes up (+z)
    assert axial_force(_state(4.0), down) == pytest.approx(4.0)
    assert wd.check(_state(11.9), down) == pytest.approx(11.9)
    assert arm.stopped == 0 and wd.last_in_contact
    with pytest.raises(ForceLimitExceeded) as info:
        wd.check(_state(12.5), down)
    assert arm.stopped == 1
    assert info.value.force_n == pytest.approx(12.5) and info.value.limit_n == 12.0
    # A pull (force along the probe axis) is not a push into the skin.
    assert wd.check(_state(-3.0), down) == pytest.approx(-3.0)
    assert not wd.last_in_contact
