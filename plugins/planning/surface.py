"""A smooth skin surface interpolated from a :class:`~autobiopsy.model.SkinPatch`.

The patch is a noisy sample of the skin (depth-camera points with estimated outward normals).
Around a query, the neighbours within ``radius_m`` are weighted by a Gaussian of their
distance (σ = radius / 2); the local surface is the plane through their weighted centroid with
their weighted mean normal. Queries are answered on that plane, so positions and normals are
smoothed over about a radius. Shared by the scan planner and the needle planner. Metres, B.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from autobiopsy.model import SkinPatch

FloatArray = NDArray[np.float64]

__all__ = ["SkinSurface"]


class SkinSurface:
    """Local-plane interpolation of a skin patch.

    Args:
        patch: the skin points and outward unit normals (B).
        radius_m: smoothing radius; neighbours beyond it are ignored (the nearest
            ``min_neighbours`` are used when fewer lie inside).
        min_neighbours: fewest neighbours per query.
    """

    def __init__(self, patch: SkinPatch, radius_m: float = 0.01,
                 min_neighbours: int = 6) -> None:
        self.points = np.asarray(patch.points, dtype=np.float64)
        n = np.asarray(patch.normals, dtype=np.float64)
        norms = np.linalg.norm(n, axis=1, keepdims=True)
        self.normals = n / np.where(norms > 0, norms, 1.0)
        mean = self.normals.sum(axis=0)
        if np.linalg.norm(mean) < 1e-9:
            raise ValueError("patch normals cancel out: no consistent outward side")
        self.mean_normal = mean / np.linalg.norm(mean)
        # Normals must face one side; flip strays (PCA normals are sign-ambiguous).
        flip = self.normals @ self.mean_normal < 0
        self.normals[flip] *= -1.0
        self.radius_m = float(radius_m)
        self.min_neighbours = int(min(min_neighbours, len(self.points)))
        self.tree = cKDTree(self.points)

    def _local_plane(self, query: FloatArray, tree: cKDTree,
                     coords: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Weighted centroid and unit normal of the neighbours of ``query`` in ``coords``."""
        idx = tree.query_ball_point(query, self.radius_m)
        if len(idx) < self.min_neighbours:
            _, near = tree.query(query, k=self.min_neighbours)
            idx = list(np.atleast_1d(near))
        sel = np.asarray(idx, dtype=np.int64)
        d = np.linalg.norm(coords[sel] - query, axis=1)
        sigma = max(self.radius_m / 2.0, 1e-6)
        w = np.exp(-0.5 * (d / sigma) ** 2) + 1e-12
        c = (w[:, None] * self.points[sel]).sum(axis=0) / w.sum()
        nrm = (w[:, None] * self.normals[sel]).sum(axis=0)
        return c, nrm / np.linalg.norm(nrm)

    def along(self, origins: ArrayLike, direction: ArrayLike,
              uv_basis: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Where the lines ``origin + t·direction`` meet the smoothed skin.

        Neighbours are searched in the 2-D coordinates ``p @ uv_basis.T`` ((2, 3) rows
        orthogonal to ``direction``). Returns surface points and outward normals, (N, 3) each.
        """
        o = np.atleast_2d(np.asarray(origins, dtype=np.float64))
        d = np.asarray(direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        basis = np.asarray(uv_basis, dtype=np.float64)
        coords = self.points @ basis.T
        tree2 = cKDTree(coords)
        pts, nrms = np.empty_like(o), np.empty_like(o)
        for k, origin in enumerate(o):
            c, n = self._local_plane(origin @ basis.T, tree2, coords)
            denom = float(n @ d)
            t = float(n @ (c - origin)) / denom if abs(denom) > 1e-6 else 0.0
            pts[k] = origin + t * d
            nrms[k] = n
        return pts, nrms

    def closest(self, query: ArrayLike, iterations: int = 4) -> tuple[FloatArray, FloatArray]:
        """The point of the smoothed skin closest to ``query`` (3,) and its outward normal:
        the foot of the perpendicular from ``query`` onto the local plane, refined by
        re-centring the neighbourhood on the foot."""
        q = np.asarray(query, dtype=np.float64)
        _, i0 = self.tree.query(q)
        foot = self.points[int(i0)].copy()
        n = self.normals[int(i0)]
        for _ in range(max(1, iterations)):
            c, n = self._local_plane(foot, self.tree, self.points)
            foot = q - float(n @ (q - c)) * n
        return foot, n

    def tangent_plane_at(self, point: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Smoothed (point on the plane, outward normal) near ``point`` (3,)."""
        return self._local_plane(np.asarray(point, dtype=np.float64), self.tree, self.points)

    def distance_to_patch(self, point: ArrayLike) -> float:
        """Distance (m) from ``point`` to the nearest patch point."""
        d, _ = self.tree.query(np.asarray(point, dtype=np.float64))
        return float(d)
