"""The liver centroid of the ground-truth assessment is the solid's, not the vertex mean: a
mesh sampled far more densely on one side has the same centroid, and a marching-cubes surface
of an ellipsoid has the ellipsoid's centre."""

from __future__ import annotations

import numpy as np
import open3d as o3d
from skimage.measure import marching_cubes

from autobiopsy.plugins.evaluation.ground_truth import solid_centroid

LO = np.array([0.40, -0.10, 0.05])  # m: a 60 × 40 × 30 mm box, far from the origin
SIZE = np.array([0.06, 0.04, 0.03])


def _box_dense_on_top(per_edge: int) -> tuple[np.ndarray, np.ndarray]:
    """Open3D's closed box from LO, its top face (z = max) replaced by a fan around the face's
    centre through ``per_edge`` points on each top edge: most vertices sit on the top face."""
    box = o3d.geometry.TriangleMesh.create_box(*SIZE)
    v = np.asarray(box.vertices) + LO
    t = np.asarray(box.triangles)
    top_z = LO[2] + SIZE[2]
    t = t[~np.all(np.isclose(v[t][:, :, 2], top_z), axis=1)]  # the top's two triangles out
    (x0, y0), (x1, y1) = LO[:2], LO[:2] + SIZE[:2]
    s = np.linspace(0.0, 1.0, per_edge, endpoint=False)
    ring = np.concatenate([np.c_[x0 + s * (x1 - x0), np.full_like(s, y0)],
                           np.c_[np.full_like(s, x1), y0 + s * (y1 - y0)],
                           np.c_[x1 - s * (x1 - x0), np.full_like(s, y1)],
                           np.c_[np.full_like(s, x0), y1 - s * (y1 - y0)]])
    start = len(v)
    centre = np.array([[(x0 + x1) / 2, (y0 + y1) / 2, top_z]])
    v = np.vstack([v, centre, np.c_[ring, np.full(len(ring), top_z)]])
    k = np.arange(len(ring))
    fan = np.c_[np.full(len(ring), start), start + 1 + k, start + 1 + (k + 1) % len(ring)]
    return v, np.vstack([t, fan])  # counter-clockwise seen from +z: facing out


def test_a_box_sampled_densely_on_top_has_its_centre() -> None:
    v, t = _box_dense_on_top(per_edge=200)
    centre = LO + SIZE / 2
    assert np.linalg.norm(v.mean(axis=0) - centre) > 0.013  # the vertex mean is at the top
    np.testing.assert_allclose(solid_centroid(v, t), centre, atol=1e-12)


def test_a_marching_cubes_ellipsoid_has_the_ellipsoid_centre() -> None:
    step = 1e-3  # m per voxel
    centre = np.array([0.0213, 0.0187, 0.0159])  # off the voxel grid
    semi = np.array([0.012, 0.008, 0.006])
    axes = [np.arange(n) * step for n in (40, 40, 34)]
    x, y, z = np.meshgrid(*axes, indexing="ij")
    inside = (((x - centre[0]) / semi[0]) ** 2 + ((y - centre[1]) / semi[1]) ** 2
              + ((z - centre[2]) / semi[2]) ** 2)
    verts, faces, _, _ = marching_cubes(inside, level=1.0, spacing=(step,) * 3)
    got = solid_centroid(verts.astype(float), faces)
    assert np.linalg.norm(got - centre) < 0.05 * step, (got - centre) / step


def test_a_flat_or_empty_mesh_falls_back_to_its_surface() -> None:
    square = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0],
                       [0.9, 0.9, 0.0]])
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    np.testing.assert_allclose(solid_centroid(square, tris), [0.5, 0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(solid_centroid(square, np.zeros((0, 3), dtype=int)),
                               square.mean(axis=0))
