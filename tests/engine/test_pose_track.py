"""The framework's pose track: linear translation and slerp rotation between samples, a ring
buffer of bounded length, and typed errors outside what it holds."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.errors import AutobiopsyError
from autobiopsy.pose_track import OutsideTrack, PoseTrack, PoseTrackError


def _two() -> tuple[np.ndarray, np.ndarray]:
    times = np.array([0.0, 1.0])
    poses = np.stack([tf.make(np.eye(3), [0.0, 0.0, 0.0]),
                      tf.make(tf.rotz(0.4), [1.0, 2.0, 0.0])])
    return times, poses


def test_interpolates_translation_linearly_and_rotation_along_the_geodesic() -> None:
    times, poses = _two()
    track = PoseTrack.from_arrays(times, poses)
    mid = track.at(0.25)
    assert mid[:3, 3] == pytest.approx([0.25, 0.5, 0.0])
    assert tf.axis_angle(mid[:3, :3])[2] == pytest.approx(0.1)  # a quarter of 0.4 rad
    assert mid[:3, :3] == pytest.approx(tf.rotz(0.1))
    assert track.at(0.0) == pytest.approx(poses[0]) and track.at(1.0) == pytest.approx(poses[1])
    many = track.at_many([0.5, 0.75])
    assert many.shape == (2, 4, 4) and many[1][:3, :3] == pytest.approx(tf.rotz(0.3))
    assert many[0][3] == pytest.approx([0.0, 0.0, 0.0, 1.0])


def test_slerp_takes_the_short_way_not_the_matrix_average() -> None:
    """A 170° turn about x between two samples: halfway is 85° about x, a proper rotation
    (averaging the matrices would not be one)."""
    times = np.array([0.0, 2.0])
    poses = np.stack([np.eye(4), tf.make(tf.rotx(np.deg2rad(170.0)), [0.0, 0.0, 0.0])])
    half = PoseTrack.from_arrays(times, poses).at(1.0)[:3, :3]
    assert half == pytest.approx(tf.rotx(np.deg2rad(85.0)), abs=1e-12)
    assert half @ half.T == pytest.approx(np.eye(3), abs=1e-12)


def test_a_time_outside_the_track_is_a_typed_error_with_the_bounds() -> None:
    times, poses = _two()
    track = PoseTrack.from_arrays(times, poses)
    with pytest.raises(OutsideTrack) as err:
        track.at(1.5)
    assert (err.value.time_s, err.value.oldest_s, err.value.newest_s) == (1.5, 0.0, 1.0)
    assert isinstance(err.value, PoseTrackError) and isinstance(err.value, AutobiopsyError)
    with pytest.raises(OutsideTrack, match=r"-0\.100000 s"):
        track.at_many([0.5, -0.1])
    assert track.at(1.0 + 1e-10) == pytest.approx(poses[1])  # within the tolerance
    assert track.covers(0.3) and not track.covers(1.01)
    with pytest.raises(OutsideTrack, match="empty"):
        PoseTrack(4).at(0.0)


def test_the_ring_keeps_the_last_capacity_samples_in_order() -> None:
    track = PoseTrack.for_span(0.004, 0.001)  # 5 samples
    assert track.capacity == 5 and len(track) == 0 and track.oldest_s is None
    for k in range(12):
        track.append(0.001 * k, tf.make(np.eye(3), [float(k), 0.0, 0.0]))
    assert len(track) == 5
    assert track.times_s == pytest.approx([0.007, 0.008, 0.009, 0.010, 0.011])
    assert track.poses[:, 0, 3] == pytest.approx([7.0, 8.0, 9.0, 10.0, 11.0])
    assert (track.oldest_s, track.newest_s) == (pytest.approx(0.007), pytest.approx(0.011))
    assert track.at(0.0095)[0, 3] == pytest.approx(9.5)  # across the ring's wrap
    with pytest.raises(OutsideTrack):
        track.at(0.0065)  # dropped
    track.append(0.011, tf.make(np.eye(3), [20.0, 0.0, 0.0]))  # the same instant: replaced
    assert len(track) == 5 and track.at(0.011)[0, 3] == pytest.approx(20.0)
    with pytest.raises(PoseTrackError, match="times must increase"):
        track.append(0.010, np.eye(4))
    track.clear()
    assert len(track) == 0 and not track.covers(0.011)


def test_bad_tracks_are_refused() -> None:
    with pytest.raises(PoseTrackError, match="strictly increasing"):
        PoseTrack.from_arrays([0.0, 0.0], np.stack([np.eye(4), np.eye(4)]))
    with pytest.raises(PoseTrackError, match="shape"):
        PoseTrack.from_arrays([0.0, 1.0], np.eye(4))
    with pytest.raises(PoseTrackError, match="capacity"):
        PoseTrack(0)
    with pytest.raises(PoseTrackError, match="positive"):
        PoseTrack.for_span(0.0, 0.001)
    one = PoseTrack.from_arrays([2.0], np.eye(4)[None])
    assert one.at(2.0) == pytest.approx(np.eye(4))
    with pytest.raises(OutsideTrack):
        one.at(2.1)
