"""Least-squares similarity (rotation, translation, isotropic scale) between paired points.

Umeyama's closed form (IEEE TPAMI 13(4), 1991): for pairs ``src[i] ↔ dst[i]`` it finds the
proper rotation R, translation t and scale s minimising ``Σ |dst_i − (s·R·src_i + t)|²``.
With ``with_scale=False`` it is the Kabsch solution (s = 1). Units are whatever the points
are in (metres here); frames: ``src`` in the source frame (atlas A), ``dst`` in the target
frame (base B), and the result maps source to target.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

__all__ = ["Similarity", "collinearity", "umeyama"]


@dataclass(frozen=True)
class Similarity:
    """``x_dst = scale · rotation · x_src + translation``.

    Attributes:
        rotation: 3x3 proper rotation.
        translation: (3,) in the target frame's units.
        scale: isotropic scale (> 0).
        rmse: RMS residual of the fitted pairs.
    """

    rotation: FloatArray
    translation: FloatArray
    scale: float
    rmse: float

    def apply(self, points: ArrayLike) -> FloatArray:
        """Map points (3,) or (N, 3) from the source into the target frame."""
        p = np.asarray(points, dtype=float)
        out: FloatArray = self.scale * (p @ self.rotation.T) + self.translation
        return out

    def rigid_matrix(self) -> FloatArray:
        """The 4x4 rigid part ``[R | t]`` (the scale is applied to the source first:
        ``x_dst = [R | t] · (s · x_src)``)."""
        out = np.eye(4)
        out[:3, :3] = self.rotation
        out[:3, 3] = self.translation
        return out


def collinearity(points: ArrayLike) -> float:
    """How far ``points`` (N, 3) are from a line: the ratio of the second to the first
    singular value of the centred points, in [0, 1] (0 = collinear or coincident)."""
    p = np.asarray(points, dtype=float)
    if len(p) < 2:
        return 0.0
    sv = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    return float(sv[1] / sv[0]) if sv[0] > 0 else 0.0


def umeyama(src: ArrayLike, dst: ArrayLike, with_scale: bool = True) -> Similarity:
    """Similarity mapping ``src`` (N, 3) onto ``dst`` (N, 3), N ≥ 3 non-collinear points.

    Raises ``ValueError`` for mismatched shapes, fewer than three pairs or a degenerate
    (collinear or coincident) source.
    """
    a = np.asarray(src, dtype=float)
    b = np.asarray(dst, dtype=float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"need two (N, 3) arrays of equal shape, got {a.shape} and {b.shape}")
    if len(a) < 3:
        raise ValueError(f"need at least 3 point pairs, got {len(a)}")
    mu_a, mu_b = a.mean(axis=0), b.mean(axis=0)
    A, B = a - mu_a, b - mu_b
    var_a = float(np.mean(np.sum(A * A, axis=1)))
    if var_a <= 1e-18 or collinearity(a) < 1e-6:
        raise ValueError("source points are collinear or coincident")
    cov = B.T @ A / len(a)
    U, S, Vt = np.linalg.svd(cov)
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1.0
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / var_a) if with_scale else 1.0
    if s <= 0:
        raise ValueError("degenerate correspondence (non-positive scale)")
    t = mu_b - s * R @ mu_a
    resid = b - (s * (a @ R.T) + t)
    rmse = float(np.sqrt(np.mean(np.sum(resid * resid, axis=1))))
    return Similarity(rotation=R, translation=t, scale=s, rmse=rmse)
