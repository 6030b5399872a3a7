"""Umeyama / Kabsch similarity."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.plugins.registration.similarity import collinearity, umeyama


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    return tf.from_axis_angle(rng.normal(size=3), float(rng.uniform(0.1, 3.0)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_umeyama_recovers_a_known_similarity(seed: int) -> None:
    rng = np.random.default_rng(seed)
    R, t, s = _random_rotation(rng), rng.normal(size=3), float(rng.uniform(0.5, 2.0))
    src = rng.normal(size=(12, 3)) * 0.2
    dst = s * src @ R.T + t
    sim = umeyama(src, dst)
    assert np.allclose(sim.rotation, R, atol=1e-9)
    assert np.allclose(sim.translation, t, atol=1e-9)
    assert sim.scale == pytest.approx(s, rel=1e-9)
    assert sim.rmse < 1e-9
    assert np.allclose(sim.apply(src), dst, atol=1e-9)


def test_three_points_suffice_and_rotation_is_proper() -> None:
    rng = np.random.default_rng(5)
    R, t = _random_rotation(rng), np.array([0.5, -0.1, 0.2])
    src = np.array([[0.09, 0.2, 0.19], [-0.09, 0.2, 0.19], [0.0, -0.04, 0.18]])
    dst = 0.95 * src @ R.T + t
    sim = umeyama(src, dst)
    assert np.linalg.det(sim.rotation) == pytest.approx(1.0)
    assert np.allclose(sim.apply(src), dst, atol=1e-12)
    M = sim.rigid_matrix()
    assert np.allclose(tf.apply(M, sim.scale * src), dst, atol=1e-12)


def test_kabsch_without_scale_keeps_unit_scale_and_reports_residual() -> None:
    src = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]])
    dst = 1.1 * src
    sim = umeyama(src, dst, with_scale=False)
    assert sim.scale == 1.0
    assert sim.rmse > 1e-3
    assert umeyama(src, dst).scale == pytest.approx(1.1)


def test_noisy_pairs_give_a_least_squares_fit() -> None:
    rng = np.random.default_rng(3)
    src = rng.uniform(-0.2, 0.2, size=(200, 3))
    R = tf.rotz(0.3)
    dst = 1.05 * src @ R.T + [0.1, 0.2, 0.3] + rng.normal(0.0, 0.001, size=src.shape)
    sim = umeyama(src, dst)
    assert sim.scale == pytest.approx(1.05, abs=2e-3)
    assert np.linalg.norm(tf.rotation_error(sim.rotation, R)) < 5e-3
    assert sim.rmse == pytest.approx(0.001 * np.sqrt(3), rel=0.2)


def test_degenerate_inputs_raise() -> None:
    line = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]])
    assert collinearity(line) < 1e-9
    with pytest.raises(ValueError, match="collinear"):
        umeyama(line, line)
    with pytest.raises(ValueError, match="at least 3"):
        umeyama(line[:2], line[:2])
    with pytest.raises(ValueError, match="equal shape"):
        umeyama(line, line[:, :2])
