"""The time-offset estimate: a fixed target seen from a probe moving back and forth, in frames
whose image is ``latency`` older than their timestamp; the offset that makes the lifted target
points agree is −latency within 2 ms."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.errors import CalibrationError
from autobiopsy.imaging import probe_to_pixels
from autobiopsy.plugins.calibration.time_offset import estimate_time_offset, target_pixel
from autobiopsy.pose_track import PoseTrack, PoseTrackError

TARGET_B = np.array([0.50, 0.10, 0.12])


def _pose(t: float, amplitude_m: float = 0.008, period_s: float = 1.0) -> np.ndarray:
    """Probe beam down 70 mm above the target, swaying along its image's lateral axis."""
    x = amplitude_m * np.sin(2 * np.pi * t / period_s)
    return tf.make(np.diag([1.0, -1.0, -1.0]), TARGET_B + [x, 0.0, 0.07])


def _recording(latency_s: float, seed: int, noise_px: float = 0.3
               ) -> tuple[PoseTrack, np.ndarray, np.ndarray]:
    """Arm poses every 1 ms over 2 s; a frame every 33 ms stamped t showing the probe at
    t − latency, its target pixel with noise and a bias that depends on where in the image
    the target is (a detector's, the same both ways)."""
    rng = np.random.default_rng(seed)
    times = np.arange(0.0, 2.0, 1e-3)
    track = PoseTrack.from_arrays(times, np.stack([_pose(t) for t in times]))
    stamps = np.arange(0.25, 2.0, 0.033)
    pixels = []
    for t in stamps:
        px = probe_to_pixels(tf.apply(tf.inverse(_pose(t - latency_s)), TARGET_B))[0]
        bias = np.array([0.4 * np.sin((px[0] - 256.0) / 20.0), 0.0])
        pixels.append(px + bias + rng.normal(0.0, noise_px, 2))
    return track, stamps, np.asarray(pixels)


@pytest.mark.parametrize(("latency_s", "seed"), [(0.0, 0), (0.03, 1), (0.085, 2)])
def test_recovers_the_latency_within_2_ms(latency_s: float, seed: int) -> None:
    track, stamps, pixels = _recording(latency_s, seed)
    fit = estimate_time_offset(stamps, pixels, track, min_views=20)
    assert abs(fit.offset_s + latency_s) < 0.002
    assert fit.rms_after_mm <= fit.rms_before_mm + 1e-9
    if latency_s > 0.02:
        assert fit.rms_before_mm > 2.0 * fit.rms_after_mm  # the latency was visible


def test_too_few_frames_is_a_calibration_error() -> None:
    track, stamps, pixels = _recording(0.0, 0)
    with pytest.raises(CalibrationError, match="4 frame\\(s\\) with the target found; 20"):
        estimate_time_offset(stamps[:4], pixels[:4], track, min_views=20)


def test_a_track_needs_increasing_times_and_a_blank_frame_has_no_target() -> None:
    with pytest.raises(PoseTrackError, match="strictly increasing"):
        PoseTrack.from_arrays(np.array([0.0, 0.0]), np.stack([np.eye(4), np.eye(4)]))
    assert target_pixel(np.zeros((64, 64), np.uint8), np.array([32.0, 32.0])) is None
    bright = np.zeros((64, 64), np.uint8)
    bright[30:35, 40:45] = 255
    found = target_pixel(bright, np.array([36.0, 30.0]), window_px=20.0, min_pixels=5)
    assert found is not None and found == pytest.approx([42.0, 32.0], abs=0.2)


def test_a_target_beyond_one_window_is_found_by_the_wider_first_search() -> None:
    """Frames lag the arm: the bead can lie farther from the predicted pixel than one window.
    Within ``search_px`` the brightest spot starts the search; without it, the window around
    the prediction holds only speckle and its centroid is not the bead."""
    rng = np.random.default_rng(0)
    img = rng.integers(20, 60, (160, 160)).astype(np.uint8)
    img[78:83, 118:123] = 255  # the bead at (120, 80), 50 px from the prediction
    near = np.array([70.0, 80.0])
    found = target_pixel(img, near, window_px=20.0, min_pixels=5, search_px=70.0)
    assert found is not None and found == pytest.approx([120.0, 80.0], abs=0.3)
    plain = target_pixel(img, near, window_px=20.0, min_pixels=5)
    assert plain is None or np.hypot(*(plain - [120.0, 80.0])) > 20.0


def test_a_delay_beyond_the_search_is_refused_not_clipped() -> None:
    track, stamps, pixels = _recording(0.3, 3)
    with pytest.raises(CalibrationError, match="edge of the search"):
        estimate_time_offset(stamps, pixels, track, search_s=0.2, min_views=20)


def test_frames_older_than_the_track_are_left_out_not_lifted_with_its_first_pose() -> None:
    """The arm's states start at 0.3 s, while the probe was still arriving 10 mm aside; frames
    from 0.25 s on show the probe 85 ms earlier. Lifted with the track's first pose (clamped),
    the first frames are 10 mm off and pull the estimate (here to 82.0 ms, 2.9 mm of spread
    left; seed 2 of the simulated rig: 18 ms for 50); only the frames the track covers over
    ±search_s are used."""
    latency_s = 0.085

    def true_pose(t: float) -> np.ndarray:
        pose = _pose(t)
        if t < 0.3:
            pose[0, 3] += 0.010
        return pose

    times = np.arange(0.3, 2.0, 1e-3)
    track = PoseTrack.from_arrays(times, np.stack([_pose(t) for t in times]))
    stamps = np.arange(0.25, 2.0, 0.033)
    rng = np.random.default_rng(4)
    pixels = np.asarray([probe_to_pixels(tf.apply(tf.inverse(true_pose(t - latency_s)),
                                                  TARGET_B))[0] + rng.normal(0.0, 0.3, 2)
                         for t in stamps])
    fit = estimate_time_offset(stamps, pixels, track, min_views=20)
    assert abs(fit.offset_s + latency_s) < 0.002
    assert fit.used == int(np.sum((stamps >= 0.5) & (stamps <= 1.799)))
    assert fit.rms_after_mm < 0.2
    with pytest.raises(CalibrationError, match="inside the arm's track"):
        estimate_time_offset(stamps, pixels, track, search_s=0.8, min_views=20)
