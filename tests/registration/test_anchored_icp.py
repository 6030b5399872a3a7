"""Point-to-plane ICP with the landmark term."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.plugins.registration.anchored_icp import anchored_icp


def _bumpy(n: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """A surface with features in every direction, and its normals."""
    x, y = np.meshgrid(np.linspace(-0.1, 0.1, n), np.linspace(-0.1, 0.1, n))
    x, y = x.ravel(), y.ravel()
    z = 0.03 * np.exp(-((x - 0.03) ** 2 + y**2) / 0.002) + 0.02 * np.exp(
        -((x + 0.04) ** 2 + (y - 0.05) ** 2) / 0.001) + 0.2 * x * y
    dzdx = (0.03 * np.exp(-((x - 0.03) ** 2 + y**2) / 0.002) * (-2 * (x - 0.03) / 0.002)
            + 0.02 * np.exp(-((x + 0.04) ** 2 + (y - 0.05) ** 2) / 0.001)
            * (-2 * (x + 0.04) / 0.001) + 0.2 * y)
    dzdy = (0.03 * np.exp(-((x - 0.03) ** 2 + y**2) / 0.002) * (-2 * y / 0.002)
            + 0.02 * np.exp(-((x + 0.04) ** 2 + (y - 0.05) ** 2) / 0.001)
            * (-2 * (y - 0.05) / 0.001) + 0.2 * x)
    n_ = np.column_stack([-dzdx, -dzdy, np.ones_like(x)])
    return np.column_stack([x, y, z]), n_ / np.linalg.norm(n_, axis=1, keepdims=True)


def test_recovers_a_small_rigid_offset_without_landmarks() -> None:
    pts, nrm = _bumpy()
    T_true = tf.make(tf.rotz(0.05) @ tf.rotx(0.03), [0.006, -0.004, 0.003])
    source = tf.apply(tf.inverse(T_true), pts[::3])  # source = target moved by T_true^-1
    out = anchored_icp(source, pts, nrm, np.eye(4), (0.02, 0.01, 0.005))
    assert np.allclose(out.transform, T_true, atol=1e-3)
    assert out.iterations > 1 and out.correspondences > 100


def test_landmarks_fix_the_slide_along_a_cylinder() -> None:
    # A cylinder along y: point-to-plane ICP cannot see a shift along its axis.
    a, y = np.meshgrid(np.linspace(-1.2, 1.2, 60), np.linspace(-0.15, 0.15, 80))
    r = 0.12
    pts = np.column_stack([r * np.sin(a.ravel()), y.ravel(), r * np.cos(a.ravel())])
    nrm = pts * [1.0, 0.0, 1.0] / r
    shift = np.array([0.0, 0.02, 0.0])
    source = pts[::2] + shift  # the patient is 20 mm further along the axis
    lm_target = np.array([[0.05, 0.1, 0.109], [-0.05, 0.1, 0.109], [0.0, -0.1, 0.12]])
    lm_source = lm_target + shift
    plain = anchored_icp(source, pts, nrm, np.eye(4), (0.02, 0.01))
    assert abs(plain.transform[1, 3]) < 0.002  # the slide is invisible to the surface
    anchored = anchored_icp(source, pts, nrm, np.eye(4), (0.02, 0.01),
                            landmarks_source=lm_source, landmarks_target=lm_target,
                            landmark_weight=0.1)
    assert anchored.transform[1, 3] == pytest.approx(-0.02, abs=1e-4)
    assert np.allclose(anchored.transform[:3, :3], np.eye(3), atol=1e-4)


def test_scale_is_estimated_when_asked() -> None:
    pts, nrm = _bumpy()
    source = pts[::3] / 1.04
    lm = pts[[0, 1000, 3000]]
    out = anchored_icp(source, pts, nrm, np.eye(4), (0.02, 0.01, 0.005), with_scale=True,
                       landmarks_source=lm / 1.04, landmarks_target=lm, landmark_weight=0.1)
    assert np.cbrt(np.linalg.det(out.transform[:3, :3])) == pytest.approx(1.04, abs=2e-3)


def test_no_overlap_raises() -> None:
    pts, nrm = _bumpy()
    with pytest.raises(ValueError, match="correspondences"):
        anchored_icp(pts + [1.0, 0.0, 0.0], pts, nrm, np.eye(4), (0.01,), min_correspondences=10)
