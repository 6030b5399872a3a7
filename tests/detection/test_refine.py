"""The circle refit's least-squares circle (:mod:`autobiopsy.plugins.detection.refine`)."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy.plugins.detection.refine import fit_circle


def lstsq_circle(pts: np.ndarray) -> tuple[float, float, float]:
    """The Kåsa fit by numpy's least squares (the formula the refit used to solve)."""
    A = np.column_stack([pts[:, 0], pts[:, 1], np.ones(len(pts))])
    sol = np.linalg.lstsq(A, (pts**2).sum(axis=1), rcond=None)[0]
    cx, cy = sol[0] / 2.0, sol[1] / 2.0
    return cx, cy, float(np.sqrt(sol[2] + cx * cx + cy * cy))


def test_fit_circle_through_exact_and_noisy_points():
    ang = np.linspace(0.0, 2.0 * np.pi, 12, endpoint=False)
    exact = np.column_stack([180.0 + 7.5 * np.cos(ang), 40.0 + 7.5 * np.sin(ang)])
    assert fit_circle(exact) == pytest.approx((180.0, 40.0, 7.5), abs=1e-9)
    rng = np.random.default_rng(2)
    for _ in range(20):
        n = int(rng.integers(5, 13))
        a = rng.uniform(0.0, 2.0 * np.pi, n)
        r = rng.uniform(3.0, 40.0)
        c = rng.uniform(0.0, 256.0, 2)
        pts = c + (r + rng.normal(0.0, 1.0, n))[:, None] * np.column_stack([np.cos(a),
                                                                             np.sin(a)])
        assert fit_circle(pts) == pytest.approx(lstsq_circle(pts), abs=1e-7)


def test_fit_circle_is_none_when_degenerate():
    line = np.column_stack([np.arange(6.0), 2.0 * np.arange(6.0) + 1.0])
    assert fit_circle(line) is None
    assert fit_circle(np.full((5, 2), 3.0)) is None
    assert fit_circle(np.array([[0.0, 0.0], [1.0, 1.0]])) is None
