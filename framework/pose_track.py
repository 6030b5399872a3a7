"""Poses over time: a bounded record of rigid transforms at increasing times, interpolated.

A :class:`PoseTrack` keeps the last ``capacity`` (time, 4 × 4 pose) samples — a ring buffer:
appending to a full track drops its oldest sample, so a track made with
:meth:`PoseTrack.for_span` holds about the last ``span_s`` seconds of a stream sampled every
``period_s``. :meth:`PoseTrack.at` gives the pose at any time between its oldest and newest
sample: translation interpolated linearly, rotation along the geodesic between the two
neighbouring samples (slerp). A time outside what the track holds is an
:class:`OutsideTrack` error, never a silent clamp.

Uses: the engine pairs an ultrasound frame with the arm's pose at the frame's true acquisition
time (:func:`autobiopsy.calibration.apply.record_states`, ``acquire`` in
``autobiopsy.engine.steps.scan``); the time-offset calibration lifts its frames with the probe
pose at candidate times (``autobiopsy.plugins.calibration.time_offset``).

Conventions: times in seconds on one clock (whichever the caller records); poses are
homogeneous 4 × 4 matrices, in metres, of one frame in another (``T_B^E`` or ``T_B^U``: the
track does not care which, the caller says).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autobiopsy.errors import AutobiopsyError

FloatArray = NDArray[np.float64]

__all__ = ["OutsideTrack", "PoseTrack", "PoseTrackError"]


class PoseTrackError(AutobiopsyError):
    """A pose track built or extended wrongly (times not increasing, bad shapes, a zero
    capacity) or asked for a time it does not hold (:class:`OutsideTrack`)."""


class OutsideTrack(PoseTrackError):
    """A time outside the track's samples.

    Attributes:
        time_s: the time asked for, s.
        oldest_s, newest_s: the track's first and last sample times, s (None: empty track).
    """

    def __init__(self, time_s: float, oldest_s: float | None, newest_s: float | None) -> None:
        self.time_s, self.oldest_s, self.newest_s = float(time_s), oldest_s, newest_s
        held = ("nothing (empty)" if oldest_s is None or newest_s is None
                else f"{oldest_s:.6f} s to {newest_s:.6f} s")
        super().__init__(f"pose track: no pose at {time_s:.6f} s; the track holds {held}")


class PoseTrack:
    """The last ``capacity`` poses (4 × 4) at strictly increasing times (s), interpolated.

    Build an empty one (``PoseTrack(capacity)``, or :meth:`for_span`) and :meth:`append` to it,
    or make one from whole arrays (:meth:`from_arrays`). Appending costs a couple of array
    writes (no copy of the track); reading the samples in order (:attr:`times_s`,
    :attr:`poses`) or :meth:`at` costs O(capacity) copies of the times only.
    """

    def __init__(self, capacity: int) -> None:
        """An empty track holding at most ``capacity`` (≥ 1) samples.

        Raises:
            PoseTrackError: ``capacity`` < 1.
        """
        if int(capacity) < 1:
            raise PoseTrackError(f"pose track: capacity {capacity} (at least 1 sample)")
        self._cap = int(capacity)
        self._t = np.zeros(self._cap)
        self._m = np.zeros((self._cap, 4, 4))
        self._n = 0  # samples held
        self._head = 0  # where the next sample goes (the oldest, once full)

    @classmethod
    def for_span(cls, span_s: float, period_s: float) -> PoseTrack:
        """An empty track for about the last ``span_s`` seconds of samples every
        ``period_s`` seconds (capacity ⌈span/period⌉ + 1; with a longer period between
        samples it reaches further back).

        Raises:
            PoseTrackError: ``span_s`` or ``period_s`` not positive.
        """
        if not (span_s > 0.0 and period_s > 0.0):
            raise PoseTrackError(f"pose track: span {span_s} s over periods of {period_s} s "
                                 "(both must be positive)")
        return cls(math.ceil(span_s / period_s - 1e-9) + 1)

    @classmethod
    def from_arrays(cls, times_s: ArrayLike, poses: ArrayLike) -> PoseTrack:
        """A track holding exactly ``times_s`` (N,) and ``poses`` (N, 4, 4).

        Raises:
            PoseTrackError: no samples, shapes that do not match, or times not strictly
                increasing.
        """
        t = np.asarray(times_s, dtype=float).reshape(-1)
        m = np.asarray(poses, dtype=float)
        if len(t) == 0 or m.shape != (len(t), 4, 4):
            raise PoseTrackError(f"pose track: {len(t)} time(s) and poses of shape {m.shape}; "
                                 "(N,) and (N, 4, 4) with N ≥ 1 needed")
        if np.any(np.diff(t) <= 0.0) or not np.all(np.isfinite(t)):
            raise PoseTrackError("pose track: the times must be finite and strictly "
                                 "increasing")
        track = cls(len(t))
        track._t[:] = t
        track._m[:] = m
        track._n = len(t)
        return track

    # --- filling ----------------------------------------------------------------------------
    def append(self, time_s: float, pose: ArrayLike) -> None:
        """Add the pose (4 × 4) at ``time_s``, dropping the oldest sample when full. A time
        equal to the newest replaces that sample (the same instant read twice).

        Raises:
            PoseTrackError: ``time_s`` before the newest sample (the clock went back).
        """
        n, cap = self._n, self._cap
        if n:
            last = (self._head - 1) % cap
            newest = self._t[last]
            if time_s <= newest:
                if time_s == newest:
                    self._m[last] = pose
                    return
                raise PoseTrackError(f"pose track: a sample at {time_s:.6f} s after one at "
                                     f"{newest:.6f} s (times must increase)")
        h = self._head
        self._t[h] = time_s
        self._m[h] = pose
        self._head = h + 1 if h + 1 < cap else 0
        if n < cap:
            self._n = n + 1

    def clear(self) -> None:
        """Drop every sample."""
        self._n = self._head = 0

    # --- reading ----------------------------------------------------------------------------
    def __len__(self) -> int:
        return self._n

    @property
    def capacity(self) -> int:
        """The most samples the track holds."""
        return self._cap

    @property
    def oldest_s(self) -> float | None:
        """The first sample's time, s (None when empty)."""
        return None if not self._n else float(self._t[self._order_start()])

    @property
    def newest_s(self) -> float | None:
        """The last sample's time, s (None when empty)."""
        return None if not self._n else float(self._t[(self._head - 1) % self._cap])

    @property
    def times_s(self) -> FloatArray:
        """The sample times, oldest first (a copy), s."""
        return self._t[self._physical()]

    @property
    def poses(self) -> FloatArray:
        """The sample poses (N, 4, 4), oldest first (a copy)."""
        return self._m[self._physical()]

    def covers(self, time_s: float, tolerance_s: float = 1e-9) -> bool:
        """Whether :meth:`at` answers for ``time_s`` (between the oldest and newest sample,
        within ``tolerance_s``)."""
        if not self._n:
            return False
        oldest, newest = self.oldest_s, self.newest_s
        assert oldest is not None and newest is not None
        return oldest - tolerance_s <= time_s <= newest + tolerance_s

    def at(self, time_s: float, tolerance_s: float = 1e-9) -> FloatArray:
        """The pose (4 × 4) at ``time_s`` (s): translation linear, rotation slerp between the
        two samples around it; a time within ``tolerance_s`` outside the samples takes the
        end sample's pose.

        Raises:
            OutsideTrack: ``time_s`` outside the samples (by more than ``tolerance_s``), or
                the track is empty.
        """
        return self.at_many(np.array([time_s], dtype=float), tolerance_s)[0]

    def at_many(self, times_s: ArrayLike, tolerance_s: float = 1e-9) -> FloatArray:
        """The poses (M, 4, 4) at ``times_s`` (M,), as :meth:`at`.

        Raises:
            OutsideTrack: a time outside the samples (the first such one is named).
        """
        from scipy.spatial.transform import Rotation

        q = np.asarray(times_s, dtype=float).reshape(-1)
        if not self._n:
            raise OutsideTrack(float(q[0]) if len(q) else math.nan, None, None)
        idx = self._physical()
        t = self._t[idx]
        outside = (q < t[0] - tolerance_s) | (q > t[-1] + tolerance_s) | ~np.isfinite(q)
        if np.any(outside):
            raise OutsideTrack(float(q[np.argmax(outside)]), float(t[0]), float(t[-1]))
        q = np.clip(q, t[0], t[-1])
        if len(t) == 1:
            return np.repeat(self._m[idx[:1]], len(q), axis=0)
        # k: the sample at or after each time, from 1 on (the pair is k − 1, k)
        k = np.clip(np.searchsorted(t, q, side="left"), 1, len(t) - 1)
        t0, t1 = t[k - 1], t[k]
        s = (q - t0) / (t1 - t0)
        m0, m1 = self._m[idx[k - 1]], self._m[idx[k]]
        out = np.zeros((len(q), 4, 4))
        out[:, 3, 3] = 1.0
        out[:, :3, 3] = m0[:, :3, 3] + s[:, None] * (m1[:, :3, 3] - m0[:, :3, 3])
        r0 = Rotation.from_matrix(m0[:, :3, :3])
        rel = (r0.inv() * Rotation.from_matrix(m1[:, :3, :3])).as_rotvec()
        out[:, :3, :3] = (r0 * Rotation.from_rotvec(s[:, None] * rel)).as_matrix()
        return out

    # --- ring order -------------------------------------------------------------------------
    def _order_start(self) -> int:
        return 0 if self._n < self._cap else self._head

    def _physical(self) -> NDArray[np.intp]:
        """The physical indices of the samples, oldest first."""
        if self._n < self._cap or self._head == 0:
            return np.arange(self._n)
        return np.concatenate((np.arange(self._head, self._cap), np.arange(self._head)))
