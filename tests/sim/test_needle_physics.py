"""The needle physics on its own (no PyBullet): a probe looking straight down at a flat tissue
surface, so where the needle enters, bends and ends is known by hand."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.errors import NeedleError
from autobiopsy.hardware.sim.error_model import NeedleErrors
from autobiopsy.hardware.sim.needle_physics import NeedlePhysics
from autobiopsy.hardware.sim.phantom import seeded_rng
from autobiopsy.tool import NeedleGuideGeometry

SKIN_Z = 0.10  # tissue fills z < 0.10 m


def _below_skin(points: np.ndarray) -> np.ndarray:
    return points[:, 2] < SKIN_Z


def _rng(stream: str) -> np.random.Generator:
    return seeded_rng(4, stream)


def _probe(height: float = 0.12) -> np.ndarray:
    """Probe U at (0.5, 0, height) with z (the beam) pointing down, x along base x."""
    return tf.make(np.diag([1.0, -1.0, -1.0]), [0.5, 0.0, height])


def test_perfect_needle_is_straight_along_the_commanded_angle() -> None:
    guide = NeedleGuideGeometry()
    needle = NeedlePhysics(guide, NeedleErrors(tilt_sd_rad=0.0, angle_offset_sd_rad=0.0,
                                               angle_sd_rad=0.0, deflection_per_m=0.0), _rng)
    assert needle.truth(_probe(), _below_skin) is None  # retracted
    theta, depth = np.deg2rad(30.0), 0.08
    needle.set(theta, depth)
    assert needle.state() == (theta, depth)
    T = _probe()
    pivot = tf.apply(T, guide.pivot_u)
    d = T[:3, :3] @ np.array([np.sin(theta), 0.0, np.cos(theta)])
    truth = needle.truth(T, _below_skin)
    assert truth is not None
    assert np.allclose(truth.tip, pivot + depth * d, atol=1e-12)
    assert np.allclose(truth.axis, d, atol=1e-12)
    # the base is the skin entry: the first of 201 samples along the guide's travel below it
    s = np.linspace(0.0, guide.max_depth_m, 201)
    s_entry = s[np.argmax(pivot[2] + s * d[2] < SKIN_Z)]
    assert np.allclose(truth.base, pivot + s_entry * d, atol=1e-12)


def test_deflection_grows_with_the_square_of_the_length_in_tissue() -> None:
    guide = NeedleGuideGeometry()
    c = 0.3
    needle = NeedlePhysics(guide, NeedleErrors(tilt_sd_rad=0.0, angle_offset_sd_rad=0.0,
                                               angle_sd_rad=0.0, deflection_per_m=c), _rng)
    needle.set(0.0, 0.09)
    g = needle.geometry(_probe(), _below_skin)
    straight = g.pivot + np.outer(np.linspace(0.0, 0.09, len(g.curve)), g.direction)
    off = np.linalg.norm(g.curve - straight, axis=1)
    assert off[-1] == pytest.approx(c * g.depth_in_tissue_m**2, rel=1e-9)
    outside = np.linspace(0.0, 0.09, len(g.curve)) <= 0.09 - g.depth_in_tissue_m
    assert np.all(off[outside] < 1e-15)  # no bend before the skin


def test_each_insertion_draws_a_new_angle_error_and_depth_is_bounded() -> None:
    guide = NeedleGuideGeometry()
    needle = NeedlePhysics(guide, NeedleErrors(tilt_sd_rad=0.0, angle_offset_sd_rad=0.0,
                                               angle_sd_rad=0.01, deflection_per_m=0.0), _rng)
    axes = []
    for _ in range(2):
        needle.set(0.2, 0.05)
        axes.append(needle.geometry(_probe(), _below_skin).direction)
        needle.set(0.2, 0.06)  # deeper in the same insertion: the same error
        assert np.allclose(needle.geometry(_probe(), _below_skin).direction, axes[-1])
        needle.set(0.2, 0.0)
    assert not np.allclose(axes[0], axes[1])
    with pytest.raises(NeedleError):
        needle.set(0.2, guide.max_depth_m + 0.01)
