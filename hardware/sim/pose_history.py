"""A short history of the true probe pose, so the simulated ultrasound device can show the probe
where it was ``latency_s`` ago (``errors.ultrasound.latency_s``).

The world appends the true ``T_B_U`` after every physics step; :meth:`PoseHistory.at` returns
the pose at an earlier time, interpolated between the two samples around it (translation
linearly, rotation along the geodesic). Times in seconds, poses (4, 4) in the base frame B.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from autobiopsy import transforms as tf

__all__ = ["PoseHistory"]

FloatArray = NDArray[np.float64]


class PoseHistory:
    """A ring buffer of (time, pose) samples covering at least ``span_s`` seconds.

    Args:
        span_s: how far back :meth:`at` must reach, seconds.
        dt_s: the sampling period (the world's physics step), seconds.
    """

    def __init__(self, span_s: float, dt_s: float) -> None:
        n = max(2, math.ceil(span_s / dt_s) + 3)
        self._t = np.full(n, -np.inf)
        self._T = np.zeros((n, 4, 4))
        self._next = 0
        self._count = 0

    def clear(self) -> None:
        """Forget every sample (after the arm was teleported, e.g. ``reset_arm``)."""
        self._count = 0
        self._next = 0
        self._t[:] = -np.inf

    def append(self, time_s: float, T: FloatArray) -> None:
        """Add the pose ``T`` (4, 4) at ``time_s`` (non-decreasing); a sample at the time of the
        last one replaces it."""
        n = len(self._t)
        last = (self._next - 1) % n
        i = last if self._count and self._t[last] >= time_s else self._next
        self._t[i] = time_s
        self._T[i] = T
        if i == self._next:
            self._next = (self._next + 1) % n
            self._count = min(self._count + 1, n)

    def __len__(self) -> int:
        return self._count

    def at(self, time_s: float) -> FloatArray | None:
        """The pose (4, 4) at ``time_s``: interpolated between the samples around it, the
        oldest sample before the history begins, the newest after it ends; None when empty."""
        if not self._count:
            return None
        n = len(self._t)
        order = (np.arange(self._next - self._count, self._next) % n)
        times = self._t[order]
        k = int(np.searchsorted(times, time_s, side="right"))
        if k == 0:
            return self._T[order[0]].copy()
        if k >= self._count:
            return self._T[order[-1]].copy()
        t0, t1 = times[k - 1], times[k]
        T0, T1 = self._T[order[k - 1]], self._T[order[k]]
        s = (time_s - t0) / (t1 - t0) if t1 > t0 else 0.0
        R0 = T0[:3, :3]
        rv = tf.axis_angle(R0.T @ T1[:3, :3])
        angle = float(np.linalg.norm(rv))
        R = R0 @ tf.from_axis_angle(rv, s * angle) if angle > 0 else R0.copy()
        return tf.make(R, (1.0 - s) * T0[:3, 3] + s * T1[:3, 3])
