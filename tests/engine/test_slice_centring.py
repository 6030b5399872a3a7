"""The clustering step's centring of a lesion along the sweep from its cross-sections
(issue 11): frames 4 mm apart cut a ball where they happen to, and the mean of the lifted
target pixels (the clusterer's centroid) weights those slices by their area."""

from __future__ import annotations

import numpy as np

from autobiopsy.clustering import lesions_from_labels
from autobiopsy.engine.steps.clustering import slice_centred, with_support
from autobiopsy.imaging import pixels_to_base
from autobiopsy.model import Detection, Lesion, Pose, UltrasoundFrame

CENTRE = np.array([0.55, 0.02, 0.10])  # ball centre in B, metres
RADIUS = 0.0085
SPACING_MM = 0.2


def _scan(offsets_m: list[float]) -> tuple[list[UltrasoundFrame], list[list[Detection]]]:
    """One frame per plane y = CENTRE_y + offset (the probe's y axis along base y), each with
    the ball's exact cross-section as its detection and the disc's pixels (every 2nd)."""
    frames, detections = [], []
    for k, off in enumerate(offsets_m):
        pose = Pose.from_rt(np.eye(3), [CENTRE[0] - 0.03, CENTRE[1] + off, CENTRE[2] - 0.05],
                            parent="B", child="U")
        frame = UltrasoundFrame(image=np.zeros((400, 400), np.uint8), spacing_mm=(0.2, 0.2),
                                origin_px=(0.0, 0.0), probe_pose=pose, index=k)
        cx, cy = 30.0 / SPACING_MM, 50.0 / SPACING_MM  # the centre's pixel in every plane
        r_px = np.sqrt(RADIUS**2 - off**2) * 1e3 / SPACING_MM
        ys, xs = np.mgrid[0:400:2, 0:400:2]
        inside = (xs - cx) ** 2 + (ys - cy) ** 2 <= r_px**2
        pix = np.column_stack([xs[inside], ys[inside]]).astype(np.int32)
        frames.append(frame)
        detections.append([Detection(center_px=(cx, cy), radius_px=float(r_px), score=0.9,
                                     pixels=pix, frame_index=k)])
    return frames, detections


def _clustered(frames: list[UltrasoundFrame], detections: list[list[Detection]]
               ) -> list[Lesion]:
    pts = np.concatenate([pixels_to_base(f, d[0].pixels)
                          for f, d in zip(frames, detections, strict=True)])
    lesions = lesions_from_labels(pts, np.zeros(len(pts), dtype=np.int64)).lesions
    return with_support(list(lesions), frames, detections, list(range(len(frames))))


def test_a_ball_cut_off_centre_is_centred_from_its_cross_sections() -> None:
    frames, dets = _scan([-0.0071, -0.0031, 0.0009, 0.0049])  # 4 mm apart, not symmetric
    before = _clustered(frames, dets)
    assert abs(before[0].centroid[1] - CENTRE[1]) > 2e-4  # the area-weighted mean is off
    after, shifts = slice_centred(before, frames, dets)
    assert shifts[0] is not None
    np.testing.assert_allclose(after[0].centroid, CENTRE, atol=5e-5)
    # In the image plane the centroid is the pixel mean, as before.
    np.testing.assert_allclose(after[0].centroid[[0, 2]], before[0].centroid[[0, 2]])


def test_two_slices_or_tilted_planes_keep_the_pixel_mean() -> None:
    frames, dets = _scan([-0.003, 0.001])
    before = _clustered(frames, dets)
    after, shifts = slice_centred(before, frames, dets)
    assert shifts == [None]
    np.testing.assert_array_equal(after[0].centroid, before[0].centroid)
    frames, dets = _scan([-0.0071, -0.0031, 0.0009, 0.0049])
    tilted = Pose.from_rt(frames[1].probe_pose.rotation @ np.array(
        [[1.0, 0.0, 0.0], [0.0, np.cos(0.4), -np.sin(0.4)], [0.0, np.sin(0.4), np.cos(0.4)]]),
        frames[1].probe_pose.translation, parent="B", child="U")
    frames[1] = frames[1].model_copy(update={"probe_pose": tilted})
    before = _clustered(frames, dets)
    assert slice_centred(before, frames, dets)[1] == [None]
