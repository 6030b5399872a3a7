"""Pixels to the probe frame U and to the base frame B, against hand-computed points."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.errors import DetectionFailed
from autobiopsy.imaging import (
    detections_to_points,
    pixels_to_base,
    pixels_to_probe,
    probe_to_pixels,
)
from autobiopsy.model import Detection, Pose, UltrasoundFrame
from autobiopsy.tool import ToolModel


def test_pixels_to_probe_by_hand():
    px = np.array([[256, 0], [256, 100], [0, 0], [511, 511], [300, 50]])
    out = pixels_to_probe(px)  # paper: 0.2 mm, centre column 256, top row on the face
    expect = np.array([
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.020],
        [-0.0512, 0.0, 0.0],
        [0.051, 0.0, 0.1022],
        [0.0088, 0.0, 0.010],
    ])
    assert np.allclose(out, expect, atol=1e-12)
    other = pixels_to_probe([[10.5, 20.0]], spacing_mm=(0.3, 0.1), origin_px=(10.0, 5.0))
    assert np.allclose(other, [[0.00015, 0.0, 0.0015]])
    assert np.allclose(probe_to_pixels(out), px)


def test_pixels_to_base_through_the_probe_pose_by_hand():
    # Probe face at (0.5, 0.1, 0.2) m looking straight down: U x = B x, U y = -B y, U z = -B z.
    pose = Pose.from_rt(np.diag([1.0, -1.0, -1.0]), [0.5, 0.1, 0.2], parent="B", child="U")
    frame = UltrasoundFrame(image=np.zeros((512, 512), np.uint8), probe_pose=pose)
    out = pixels_to_base(frame, [[256, 0], [256, 250], [356, 100]])
    assert np.allclose(out, [[0.5, 0.1, 0.2], [0.5, 0.1, 0.15], [0.52, 0.1, 0.18]])

    # Flange pose and tool: T_B^F = T_B^E · T_E^U · T_U^F, here with a 90° yaw of the flange.
    tool = ToolModel()  # probe face 0.18 m along flange z
    flange = Pose.from_rt(tf.rotz(np.pi / 2) @ np.diag([1.0, -1.0, -1.0]), [0.4, 0.0, 0.5],
                          parent="B", child="E")
    frame2 = UltrasoundFrame(image=np.zeros((512, 512), np.uint8),
                             probe_pose=tool.probe_pose(flange))
    # flange z points down, so the face is at z = 0.5 - 0.18; U x = rotz(90°)·B x = B y.
    out2 = pixels_to_base(frame2, [[256, 0], [306, 100]])
    assert np.allclose(out2, [[0.4, 0.0, 0.32], [0.4, 0.010, 0.30]], atol=1e-12)


def test_detections_to_points_concatenates_in_order():
    pose = Pose.from_rt(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.1], parent="B", child="U")
    frame = UltrasoundFrame(image=np.zeros((512, 512), np.uint8), probe_pose=pose)
    d1 = Detection(center_px=[256, 100], radius_px=5, score=0.5,
                   pixels=np.array([[256, 100], [257, 100]], np.int32))
    d2 = Detection(center_px=[300, 200], radius_px=5, score=0.5,
                   pixels=np.array([[300, 200]], np.int32))
    empty = Detection(center_px=[10, 10], radius_px=5, score=0.1,
                      pixels=np.zeros((0, 2), np.int32))
    pts = detections_to_points(frame, [d1, empty, d2])
    assert pts.shape == (3, 3)
    assert np.allclose(pts[0], [0.0, 0.0, 0.08])
    assert np.allclose(pts[2], [0.0088, 0.0, 0.06])
    assert detections_to_points(frame, []).shape == (0, 3)


def test_missing_pose_or_bad_pixels_raise():
    frame = UltrasoundFrame(image=np.zeros((64, 64), np.uint8))
    with pytest.raises(DetectionFailed):
        pixels_to_base(frame, [[1, 2]])
    with pytest.raises(DetectionFailed):
        pixels_to_probe(np.zeros((4, 3)))
