"""The organ's footprint on the skin (paper, Sec. II-B: "a convex hull is built around 3D
points for the specific organ ... points from the live abdomen point cloud within the convex
hull are identified as part of the ROI").

The organ's mapped vertices are projected along a direction ``d`` (up, or the camera's viewing
direction reversed) onto the plane orthogonal to ``d``; their 2-D convex hull is the footprint,
and a skin point belongs to the ROI when its own projection falls inside the footprint (shrunk
by a margin). Metres, base frame B.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import ConvexHull, QhullError

FloatArray = NDArray[np.float64]

__all__ = ["Footprint", "footprint", "projection_basis"]


def projection_basis(direction: ArrayLike) -> FloatArray:
    """Rows ``(e1, e2, d)``: a right-handed orthonormal basis whose third row is the unit
    ``direction``; ``p @ basis.T`` gives (in-plane u, in-plane v, height along d)."""
    d = np.asarray(direction, dtype=np.float64)
    nd = np.linalg.norm(d)
    if nd < 1e-12:
        raise ValueError("projection direction is zero")
    d = d / nd
    helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = helper - d * float(helper @ d)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    return np.vstack([e1, e2, d])


@dataclass(frozen=True)
class Footprint:
    """A convex polygon in the projection plane of ``basis``.

    Attributes:
        basis: rows (e1, e2, d), see :func:`projection_basis`.
        vertices: (K, 2) hull vertices in counter-clockwise order, metres.
        height_min, height_max: range of the organ's heights along d, metres.
    """

    basis: FloatArray
    vertices: FloatArray
    height_min: float
    height_max: float

    def project(self, points: ArrayLike) -> FloatArray:
        """(N, 3) points in B to (N, 3) (u, v, height) coordinates."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.empty_like(p)
        for k in range(3):  # three axpy passes: no BLAS call for a 3x3 product on N rows
            e = self.basis[k]
            out[:, k] = p[:, 0] * e[0] + p[:, 1] * e[1] + p[:, 2] * e[2]
        return out

    def signed_distance(self, points: ArrayLike) -> FloatArray:
        """Distance (m) of each point's projection inside the polygon from its nearest edge
        line (positive inside, negative outside; exact inside, a lower bound of the
        outside distance)."""
        return self.signed_distance_uv(self.project(points)[:, :2])

    def signed_distance_uv(self, uv: ArrayLike) -> FloatArray:
        """:meth:`signed_distance` of points already projected to (u, v), (N, 2)."""
        q = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        a = self.vertices
        b = np.roll(a, -1, axis=0)
        edge = b - a
        length = np.linalg.norm(edge, axis=1)
        inward = np.column_stack([-edge[:, 1], edge[:, 0]]) / length[:, None]  # CCW: left
        u, v = q[:, 0], q[:, 1]
        out: FloatArray = np.full(len(q), np.inf)
        for k in range(len(a)):  # one edge at a time keeps memory at O(N)
            d = (u - a[k, 0]) * inward[k, 0] + (v - a[k, 1]) * inward[k, 1]
            np.minimum(out, d, out=out)
        return out

    def contains(self, points: ArrayLike, margin_m: float = 0.0) -> NDArray[np.bool_]:
        """Mask of points whose projection lies in the polygon shrunk by ``margin_m``
        (negative: grown)."""
        return self.signed_distance(points) >= margin_m

    @property
    def area_m2(self) -> float:
        """Polygon area, square metres."""
        x, y = self.vertices[:, 0], self.vertices[:, 1]
        return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def footprint(points: ArrayLike, direction: ArrayLike) -> Footprint:
    """Convex footprint of ``points`` (N, 3) projected along ``direction``.

    Raises ``ValueError`` when the projection is degenerate (fewer than three points, or all
    on a line).
    """
    p = np.asarray(points, dtype=np.float64)
    basis = projection_basis(direction)
    q = p @ basis.T
    if len(q) < 3:
        raise ValueError(f"a footprint needs at least 3 points, got {len(q)}")
    try:
        hull = ConvexHull(q[:, :2])
    except QhullError as exc:
        raise ValueError(f"degenerate organ footprint: {exc}".splitlines()[0]) from None
    verts = q[hull.vertices, :2]  # scipy returns 2-D hull vertices counter-clockwise
    return Footprint(basis=basis, vertices=np.ascontiguousarray(verts),
                     height_min=float(q[:, 2].min()), height_max=float(q[:, 2].max()))
