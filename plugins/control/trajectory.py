"""Time-parameterised point-to-point motions: minimum-jerk joint and Cartesian segments.

A segment starts and ends at rest (zero velocity and acceleration). Its duration comes from
the configured speeds (:func:`segment_duration`); samples are precomputed per control period
so the control loop only indexes arrays. Radians, metres, seconds.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = [
    "PEAK_VELOCITY_FACTOR",
    "CartesianSegment",
    "JointSegment",
    "min_jerk",
    "min_jerk_acceleration",
    "segment_duration",
]

#: Peak velocity of a minimum-jerk profile over its mean velocity (15/8).
PEAK_VELOCITY_FACTOR = 1.875


def min_jerk(tau: NDArray[np.floating]) -> tuple[FloatArray, FloatArray]:
    """Minimum-jerk phase s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and ds/dτ for τ in [0, 1] (clipped)."""
    t = np.clip(tau, 0.0, 1.0)
    t2 = t * t
    s = t2 * t * (10.0 - 15.0 * t + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * t + t2)
    return s, ds


def min_jerk_acceleration(tau: NDArray[np.floating]) -> FloatArray:
    """d²s/dτ² = 60τ − 180τ² + 120τ³ of the minimum-jerk phase (0 outside [0, 1])."""
    t = np.asarray(tau, dtype=float)
    dds = 60.0 * t * (1.0 - 3.0 * t + 2.0 * t * t)
    return np.where((t >= 0.0) & (t <= 1.0), dds, 0.0)


def segment_duration(
    distance_m: float,
    angle_rad: float,
    dq: FloatArray,
    *,
    linear_speed_m_s: float,
    angular_speed_rad_s: float,
    dq_max: FloatArray,
    joint_speed_fraction: float,
    min_duration_s: float,
) -> float:
    """Duration (s) of a minimum-jerk move: the slowest of the Cartesian mean speeds and of
    the joint velocity limits (peak = ``joint_speed_fraction`` · ``dq_max``)."""
    t_lin = distance_m / linear_speed_m_s if linear_speed_m_s > 0 else 0.0
    t_rot = angle_rad / angular_speed_rad_s if angular_speed_rad_s > 0 else 0.0
    vmax = np.maximum(joint_speed_fraction * np.asarray(dq_max, dtype=float), 1e-9)
    t_joint = PEAK_VELOCITY_FACTOR * float(np.max(np.abs(dq) / vmax)) if len(dq) else 0.0
    return max(t_lin, t_rot, t_joint, min_duration_s)


class JointSegment:
    """Minimum-jerk joint motion from ``q0`` to ``q1`` in ``duration_s``, sampled every
    ``dt_s`` (the first sample is one period after the start; the last is ``q1``).

    Attributes:
        positions: (N, n) joint positions, rad; velocities: (N, n) rad/s;
        accelerations: (N, n) rad/s²; times: (N,) s.
    """

    def __init__(self, q0: FloatArray, q1: FloatArray, duration_s: float, dt_s: float) -> None:
        self.q0 = np.asarray(q0, dtype=float)
        self.q1 = np.asarray(q1, dtype=float)
        self.duration_s = float(duration_s)
        n = max(1, math.ceil(self.duration_s / dt_s - 1e-9))
        self.times = dt_s * np.arange(1, n + 1)
        s, ds = min_jerk(self.times / self.duration_s)
        delta = self.q1 - self.q0
        self.positions = self.q0 + s[:, None] * delta
        self.velocities = (ds / self.duration_s)[:, None] * delta
        dds = min_jerk_acceleration(self.times / self.duration_s)
        self.accelerations = (dds / self.duration_s**2)[:, None] * delta

    def __len__(self) -> int:
        return len(self.times)


class CartesianSegment:
    """Minimum-jerk straight-line motion between two poses (position linear, orientation
    along the geodesic), sampled every ``dt_s``.

    Attributes:
        poses: (N, 4, 4) poses in the base frame; times: (N,) s.
    """

    def __init__(self, T0: FloatArray, T1: FloatArray, duration_s: float, dt_s: float) -> None:
        self.T0 = np.asarray(T0, dtype=float)
        self.T1 = np.asarray(T1, dtype=float)
        self.duration_s = float(duration_s)
        n = max(1, math.ceil(self.duration_s / dt_s - 1e-9))
        self.times = dt_s * np.arange(1, n + 1)
        s, _ = min_jerk(self.times / self.duration_s)
        R0 = self.T0[:3, :3]
        w = pin.log3(self.T1[:3, :3] @ R0.T)
        poses = np.tile(np.eye(4), (n, 1, 1))
        poses[:, :3, 3] = self.T0[:3, 3] + s[:, None] * (self.T1[:3, 3] - self.T0[:3, 3])
        for k in range(n):
            poses[k, :3, :3] = pin.exp3(s[k] * w) @ R0
        self.poses = poses

    def __len__(self) -> int:
        return len(self.times)
