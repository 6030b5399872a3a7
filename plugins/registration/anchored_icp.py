"""Point-to-plane ICP with a landmark term (Gauss–Newton on SE(3), optionally Sim(3)).

Plain point-to-plane ICP aligns a patient's skin to a generic atlas skin by surface shape
alone. Where the two bodies differ in shape (an atlas is never the patient) and the surface
is nearly translation-invariant along some direction (a torso along its long axis), the
least-squares surface fit slides: on the simulated phantom (atlas 4 % thinner, 3 % wider) it
moves the mapped liver about 6 mm along the body even from perfect data. The landmarks that
gave the initial transform know where the body is along those directions, so they stay in the
cost as a prior:

``E(T) = (1/N) Σ_i (n_i · (T p_i − q_i))² + w · (1/K) Σ_k |T d_k − a_k|²``

with ``p_i`` the source (patient) points, ``q_i``/``n_i`` their closest target (atlas skin)
points and normals within the correspondence distance, ``d_k``/``a_k`` the landmark pairs, and
``w`` the landmark weight (0: plain point-to-plane ICP). Each iteration linearises ``T`` as
``exp(ξ^) · T`` (ξ = rotation vector, translation, and optionally ``δs`` for ``e^δs`` scale)
and solves the 6×6 (7×7) normal equations. Units: metres; frames: the source points are mapped
by ``T`` into the target's frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from autobiopsy import transforms as tf

FloatArray = NDArray[np.float64]

__all__ = ["AnchoredResult", "anchored_icp"]


@dataclass(frozen=True)
class AnchoredResult:
    """Outcome of :func:`anchored_icp`.

    Attributes:
        transform: 4x4 ``[σR | t]`` mapping source into target (σ = 1 without scaling).
        iterations: Gauss–Newton iterations run in all stages.
        correspondences: source points matched in the last iteration.
    """

    transform: FloatArray
    iterations: int
    correspondences: int


def _skew(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def anchored_icp(source: FloatArray, target: FloatArray, target_normals: FloatArray,
                 init: FloatArray, distances: tuple[float, ...], *,
                 landmarks_source: FloatArray | None = None,
                 landmarks_target: FloatArray | None = None,
                 landmark_weight: float = 0.0, with_scale: bool = False,
                 max_iterations: int = 30, tolerance: float = 1e-7,
                 min_correspondences: int = 3) -> AnchoredResult:
    """Refine ``init`` (4x4, source → target) over the correspondence ``distances`` (metres,
    coarse to fine), ``max_iterations`` per stage, a stage ending when the update's norm is
    below ``tolerance``.

    Raises ``ValueError`` when fewer than ``min_correspondences`` source points have a target
    point within the current distance.
    """
    src = np.asarray(source, dtype=np.float64)
    tgt = np.asarray(target, dtype=np.float64)
    nrm = np.asarray(target_normals, dtype=np.float64)
    tree = cKDTree(tgt)
    use_lm = (landmark_weight > 0 and landmarks_source is not None
              and landmarks_target is not None and len(landmarks_source) > 0)
    lm_s = np.asarray(landmarks_source if use_lm else np.zeros((0, 3)), dtype=np.float64)
    lm_t = np.asarray(landmarks_target if use_lm else np.zeros((0, 3)), dtype=np.float64)
    dim = 7 if with_scale else 6
    M = np.asarray(init, dtype=np.float64).copy()
    iterations = 0
    matched = 0
    for dist in distances:
        for _ in range(max_iterations):
            p = tf.apply(M, src)
            d, idx = tree.query(p, distance_upper_bound=dist)
            ok = np.isfinite(d)
            matched = int(ok.sum())
            if matched < min_correspondences:
                raise ValueError(f"{matched} correspondences within {dist * 1e3:.0f} mm")
            pp, q, n = p[ok], tgt[idx[ok]], nrm[idx[ok]]
            r = np.einsum("ij,ij->i", n, pp - q)
            J = np.empty((matched, dim))
            J[:, :3] = np.cross(pp, n)
            J[:, 3:6] = n
            if with_scale:
                J[:, 6] = np.einsum("ij,ij->i", n, pp)
            A = J.T @ J / matched
            b = J.T @ r / matched
            if use_lm:
                pk = tf.apply(M, lm_s)
                for k in range(len(pk)):
                    Jk = np.zeros((3, dim))
                    Jk[:, :3] = -_skew(pk[k])
                    Jk[:, 3:6] = np.eye(3)
                    if with_scale:
                        Jk[:, 6] = pk[k]
                    A += landmark_weight * Jk.T @ Jk / len(pk)
                    b += landmark_weight * Jk.T @ (pk[k] - lm_t[k]) / len(pk)
            try:
                xi = -np.linalg.solve(A + 1e-12 * np.eye(dim), b)
            except np.linalg.LinAlgError:
                raise ValueError("degenerate correspondences (singular normal equations)") from None
            step = tf.make(tf.from_axis_angle(xi[:3], float(np.linalg.norm(xi[:3]))), xi[3:6])
            if with_scale:
                step[:3, :] *= np.exp(xi[6])
            M = step @ M
            iterations += 1
            if float(np.linalg.norm(xi)) < tolerance:
                break
    return AnchoredResult(transform=M, iterations=iterations, correspondences=matched)
