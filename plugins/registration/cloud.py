"""Point-cloud helpers for registration: Open3D conversion, voxel downsampling, normal
estimation and area-weighted sampling of a triangle mesh.

All points are (N, 3) float64 in metres, in whatever frame the caller works in; normals are
unit vectors in the same frame.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

__all__ = ["estimate_normals", "sample_mesh", "to_o3d", "voxel_downsample"]


def to_o3d(points: ArrayLike, normals: ArrayLike | None = None) -> o3d.geometry.PointCloud:
    """An Open3D point cloud of ``points`` (and ``normals``)."""
    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=np.float64))
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(np.ascontiguousarray(normals, dtype=np.float64))
    return pc


def voxel_downsample(points: ArrayLike, voxel_m: float) -> FloatArray:
    """Centroids of the occupied voxels of edge ``voxel_m`` (metres); unchanged if ≤ 0."""
    p = np.asarray(points, dtype=np.float64)
    if voxel_m <= 0 or len(p) == 0:
        return p.copy()
    out: FloatArray = np.asarray(to_o3d(p).voxel_down_sample(voxel_m).points, dtype=np.float64)
    return out


def estimate_normals(points: ArrayLike, radius_m: float, toward: ArrayLike,
                     max_nn: int = 60, toward_is_point: bool = True) -> FloatArray:
    """Unit normals of ``points`` from a local PCA (Open3D, neighbours within ``radius_m``,
    at most ``max_nn``), each flipped to face ``toward``: a viewpoint (e.g. the camera
    centre) when ``toward_is_point``, else a direction (e.g. up)."""
    p = np.asarray(points, dtype=np.float64)
    pc = to_o3d(p)
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius_m, max_nn=max_nn))
    n = np.asarray(pc.normals, dtype=np.float64).copy()
    if len(n) != len(p):  # Open3D leaves no normals on an empty cloud
        return np.zeros_like(p)
    ref = np.asarray(toward, dtype=np.float64)
    facing = (ref[None, :] - p) if toward_is_point else np.broadcast_to(ref, p.shape)
    flip = np.sum(n * facing, axis=1) < 0
    n[flip] *= -1.0
    norms = np.linalg.norm(n, axis=1, keepdims=True)
    out: FloatArray = n / np.where(norms > 0, norms, 1.0)
    return out


def sample_mesh(vertices: ArrayLike, triangles: ArrayLike, count: int,
                rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """``count`` points drawn uniformly over the area of a triangle mesh, with the normal of
    the triangle each lies on (right-hand winding). Returns (points, normals), both (count, 3).
    Raises ``ValueError`` for a mesh without area."""
    V = np.asarray(vertices, dtype=np.float64)
    T = np.asarray(triangles, dtype=np.int64)
    if len(T) == 0:
        raise ValueError("mesh has no triangles")
    a, b, c = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
    cross = np.cross(b - a, c - a)
    area2 = np.linalg.norm(cross, axis=1)
    total = float(area2.sum())
    if total <= 0:
        raise ValueError("mesh has zero area")
    tri = rng.choice(len(T), size=count, p=area2 / total)
    r1 = np.sqrt(rng.random(count))
    r2 = rng.random(count)
    w_a, w_b, w_c = 1.0 - r1, r1 * (1.0 - r2), r1 * r2
    pts = w_a[:, None] * a[tri] + w_b[:, None] * b[tri] + w_c[:, None] * c[tri]
    nrm = cross[tri] / np.where(area2[tri] > 0, area2[tri], 1.0)[:, None]
    return pts, nrm
