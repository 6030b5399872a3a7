"""color-markers: coloured discs in a synthetic RGB-D image, deprojected to B."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.errors import KeypointsNotFound
from autobiopsy.model import PointCloud, Pose, RGBDCapture
from autobiopsy.plugins.registration.keypoints import (
    ColorMarkerConfig,
    ColorMarkerDetector,
    MarkerColor,
)
from autobiopsy.testing import check_component

K = np.array([[615.0, 0.0, 320.0], [0.0, 615.0, 240.0], [0.0, 0.0, 1.0]])
SKIN = (226, 192, 160)
COLORS = {"left_chest": (220, 30, 30), "right_chest": (30, 190, 50), "navel": (30, 70, 230)}
# Camera 0.6 m above a table plane z = 0, tilted 10° about x, looking down.
CAMERA = Pose.from_rt(tf.rotx(np.pi + np.deg2rad(10.0)), [0.55, 0.0, 0.6], parent="B",
                      child="C")
MARKERS_B = {"left_chest": np.array([0.64, 0.20, 0.0]),
             "right_chest": np.array([0.46, 0.20, 0.0]),
             "navel": np.array([0.55, -0.04, 0.0])}


def _render(markers: dict[str, np.ndarray], radius_m: float = 0.012, seed: int = 0,
            drop: float = 0.0, shade: float = 1.0) -> RGBDCapture:
    """A 640x480 image of the plane z = 0 with coloured discs at ``markers`` (B)."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:480, 0:640]
    rays = np.stack([(u - 320.0) / 615.0, (v - 240.0) / 615.0, np.ones_like(u, float)], -1)
    rays_b = rays @ CAMERA.rotation.T
    o = CAMERA.translation
    t = -o[2] / rays_b[..., 2]  # ray parameter to z = 0 (depth along the optical axis)
    hit = o + t[..., None] * rays_b
    rgb = np.empty((480, 640, 3), np.float64)
    rgb[:] = SKIN
    for name, c in markers.items():
        inside = np.linalg.norm(hit - c, axis=-1) <= radius_m
        rgb[inside] = COLORS[name]
    rgb = np.clip(rgb * shade + rng.normal(0, 3, rgb.shape), 0, 255).astype(np.uint8)
    depth = t.astype(np.float32)
    depth[rng.random(depth.shape) < drop] = 0.0
    pts = CAMERA.translation[None, :]  # the detector reads the image, not the cloud
    return RGBDCapture(rgb=rgb, depth=depth, intrinsics=K,
                       cloud=PointCloud(points=pts, frame="B"), camera_pose=CAMERA)


def _detector(**params: object) -> ColorMarkerDetector:
    return ColorMarkerDetector(ColorMarkerConfig.model_validate(params), BuildContext())


def test_markers_are_found_and_deprojected_into_b() -> None:
    kp = _detector().detect(_render(MARKERS_B, drop=0.2))
    assert kp.frame == "B"
    assert set(kp.positions) == set(MARKERS_B)
    for name, p in MARKERS_B.items():
        assert np.linalg.norm(kp.positions[name] - p) < 0.001, name
        assert 0.0 < kp.confidence[name] <= 1.0
        uvw = K @ tf.apply(tf.inverse(CAMERA.matrix), p)
        assert np.allclose(kp.pixels[name], uvw[:2] / uvw[2], atol=0.5)


def test_darker_lighting_still_finds_markers() -> None:
    kp = _detector().detect(_render(MARKERS_B, shade=0.6))
    assert all(np.linalg.norm(kp.positions[n] - p) < 0.001 for n, p in MARKERS_B.items())


def test_without_camera_pose_positions_stay_in_c() -> None:
    cap = _render(MARKERS_B).model_copy(update={"camera_pose": None})
    kp = _detector().detect(cap)
    assert kp.frame == "C"
    for name, p in MARKERS_B.items():
        assert np.allclose(kp.positions[name], tf.apply(tf.inverse(CAMERA.matrix), p),
                           atol=0.001)


def test_missing_marker_is_named() -> None:
    partial = {k: v for k, v in MARKERS_B.items() if k != "navel"}
    with pytest.raises(KeypointsNotFound, match="navel"):
        _detector().detect(_render(partial))


def test_tiny_blob_and_missing_depth_raise() -> None:
    with pytest.raises(KeypointsNotFound, match="pixels"):
        _detector(min_area_px=5000).detect(_render(MARKERS_B))
    cap = _render(MARKERS_B)
    no_depth = cap.model_copy(update={"depth": np.zeros_like(cap.depth)})
    with pytest.raises(KeypointsNotFound, match="depth"):
        _detector().detect(no_depth)


def test_marker_colours_are_configurable() -> None:
    swapped = {"left_chest": MarkerColor(rgb=(30, 70, 230)),
               "right_chest": MarkerColor(rgb=(30, 190, 50)),
               "navel": MarkerColor(rgb=(220, 30, 30))}
    kp = _detector(markers=swapped).detect(_render(MARKERS_B))
    assert np.linalg.norm(kp.positions["left_chest"] - MARKERS_B["navel"]) < 0.001
    assert MarkerColor(rgb=(220, 30, 30)).hue_deg == pytest.approx(0.0)
    assert MarkerColor(rgb=(30, 70, 230)).hue_deg == pytest.approx(228.0)


def test_skin_alone_matches_no_marker() -> None:
    from autobiopsy.plugins.registration.keypoints import marker_mask

    hsv = cv2.cvtColor(np.full((4, 4, 3), SKIN, np.uint8), cv2.COLOR_RGB2HSV)
    for rgb in COLORS.values():
        assert not marker_mask(hsv, MarkerColor(rgb=rgb)).any()


def test_color_markers_conformance() -> None:
    check_component("keypoints", "color-markers")


def _on_plane_at_pixel(u: float, v: float) -> np.ndarray:
    """The point of the plane z = 0 (B) that pixel (u, v) sees."""
    ray = CAMERA.rotation @ np.array([(u - 320.0) / 615.0, (v - 240.0) / 615.0, 1.0])
    o = CAMERA.translation
    return np.asarray(o - o[2] / ray[2] * ray)


def test_a_marker_cut_by_the_image_border_is_refused() -> None:
    # Issue 11: a navel disc half out of the image gave its blob's centroid 6.5 mm off the
    # marker's centre, which the registration's checks let through (2 % scale error).
    cut = dict(MARKERS_B, navel=_on_plane_at_pixel(320.0, 479.5))
    with pytest.raises(KeypointsNotFound, match="'navel' is cut by the image border"):
        _detector().detect(_render(cut))
    inside = dict(MARKERS_B, navel=_on_plane_at_pixel(320.0, 440.0))
    assert "navel" in _detector().detect(_render(inside)).positions
