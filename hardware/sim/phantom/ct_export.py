"""The simulated patient's CT atlas written as a TotalSegmentator-like NIfTI folder.

A lab's atlas is a CT segmented by TotalSegmentator (one mask per structure) with the landmarks
ATIR needs placed in 3D Slicer (``docs/atlas.md``). :func:`write_ct_atlas` writes the simulated
world's generic atlas the same way, so the NIfTI path (``framework/nifti_atlas.py``: masks →
marching cubes → surfaces in the image's frame) can be rehearsed on the simulated rig and
compared with the generated atlas it came from:

- ``body_trunc.nii.gz``: the generic body (above the table, under the atlas's skin height
  field), as TotalSegmentator's ``body`` task names it;
- ``liver.nii.gz``: the voxels inside the atlas's closed liver surface;
- ``landmarks.mrk.json``: the atlas's keypoints (chest points, navel) as a Slicer markups file
  in LPS, as Slicer saves them.

The masks are in RAS+ millimetres (the frame of a CT): ``p_RAS = R_RAS_SIM · p_A`` for the
simulated atlas frame A (x: the patient's left, y: head, z: up from the table), on a grid of
anisotropic voxels with a slightly rotated affine whose first two axes are mirrored, as a
DICOM series stored LPS comes out of a converter. What the NIfTI reader must undo is therefore
all there: millimetres, the RAS/LPS flips, the anisotropic spacing and a rotation.

Units: metres inside, millimetres in the NIfTI affines and the markups file (their formats').
"""

from __future__ import annotations

from pathlib import Path

import nibabel as nib
import numpy as np
import open3d as o3d
from numpy.typing import NDArray

from autobiopsy import transforms as tf
from autobiopsy.errors import ConfigError
from autobiopsy.export.slicer import write_markups
from autobiopsy.hardware.sim.phantom.atlas import atlas_similarity
from autobiopsy.hardware.sim.phantom.body import make_body
from autobiopsy.hardware.sim.world import SimWorld

__all__ = ["R_RAS_SIM", "grid_affine", "voxel_centers_mm", "write_ct_atlas"]

FloatArray = NDArray[np.float64]

#: RAS+ from the simulated atlas frame: x right = −(patient's left), y anterior = up from the
#: table, z superior = towards the head.
R_RAS_SIM = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])


def grid_affine(shape: tuple[int, int, int], spacing_mm: tuple[float, float, float],
                center_mm: FloatArray, rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0),
                flips: tuple[float, float, float] = (-1.0, -1.0, 1.0)) -> FloatArray:
    """A (4, 4) voxel → RAS+ mm affine: axes rotated by ``rpy_rad`` (rad), each mirrored by
    ``flips`` (``(-1, -1, 1)``: stored like an LPS DICOM series), ``spacing_mm`` per axis, the
    grid centred on ``center_mm``."""
    A = np.eye(4)
    A[:3, :3] = tf.rpy_to_matrix(*rpy_rad) @ np.diag(np.asarray(flips) * spacing_mm)
    A[:3, 3] = np.asarray(center_mm, dtype=float) - A[:3, :3] @ ((np.asarray(shape) - 1) / 2.0)
    return A


def voxel_centers_mm(shape: tuple[int, int, int], affine: FloatArray) -> FloatArray:
    """(I, J, K, 3) RAS+ mm of every voxel centre of a grid of ``shape`` under ``affine``."""
    i, j, k = (np.arange(n, dtype=np.float64) for n in shape)
    cols = affine[:3, :3].T  # rows: the step of i, j, k in mm
    return (affine[:3, 3] + i[:, None, None, None] * cols[0] + j[None, :, None, None] * cols[1]
            + k[None, None, :, None] * cols[2])


def _save(path: Path, mask: NDArray[np.uint8], affine: FloatArray) -> None:
    nib.save(nib.Nifti1Image(mask, affine), path)


def write_ct_atlas(world: SimWorld, folder: str | Path, *,
                   spacing_mm: tuple[float, float, float] = (2.5, 3.0, 3.5),
                   rpy_rad: tuple[float, float, float] = (0.04, -0.03, 0.08),
                   margin_mm: float = 20.0) -> Path:
    """Write ``world``'s atlas into ``folder`` as ``body_trunc.nii.gz``, ``liver.nii.gz`` and
    ``landmarks.mrk.json`` (module docstring); returns the folder.

    Args:
        world: the simulated world whose atlas (``world.atlas()``) is written.
        folder: created if missing; existing files of those names are replaced.
        spacing_mm: voxel edges (mm) along the grid's i, j, k axes (a CT's are anisotropic).
        rpy_rad: the grid's rotation in RAS (rad), so the reader's affine handling is exercised.
        margin_mm: air around the skin's bounding box (mm).

    Raises:
        ConfigError: the world's atlas is of the phantom's own shape
            (``phantom.atlas.own_shape``): this writes the generic body only.
    """
    config = world.phantom.config
    if config.atlas.own_shape:
        raise ConfigError(["world.params.phantom.atlas.own_shape: the CT export writes the "
                           "generic atlas body only; set it to false"])
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    atlas = world.atlas()
    S_A_M = atlas_similarity(config.atlas)
    generic = make_body(config, seed=0, bumps=False, height_factor=config.atlas.height_factor,
                        width_factor=config.atlas.width_factor)
    skin_ras_mm = atlas.skin.vertices @ R_RAS_SIM.T * 1e3
    lo, hi = skin_ras_mm.min(axis=0) - margin_mm, skin_ras_mm.max(axis=0) + margin_mm
    # 10 % more voxels than the box needs: the rotated grid still covers it
    ni, nj, nk = (int(n) for n in np.ceil(1.1 * (hi - lo) / np.asarray(spacing_mm)))
    shape = (ni, nj, nk)
    affine = grid_affine(shape, spacing_mm, (lo + hi) / 2.0, rpy_rad=rpy_rad)
    centers_m = voxel_centers_mm(shape, affine).reshape(-1, 3) * 1e-3

    # body: above the table and under the generic skin height field, in mannequin coordinates
    S_M_A = np.linalg.inv(S_A_M)
    p_m = centers_m @ (S_M_A[:3, :3] @ R_RAS_SIM.T).T + S_M_A[:3, 3]
    top = config.abdomen_height_m * 2.0
    maybe = np.flatnonzero((p_m[:, 2] >= 0.0) & (p_m[:, 2] <= top))
    h, _, _ = generic.height(p_m[maybe, 0], p_m[maybe, 1])
    body = np.zeros(len(p_m), dtype=np.uint8)
    body[maybe] = (p_m[maybe, 2] <= h) & (h > 0.0)
    _save(out / "body_trunc.nii.gz", body.reshape(shape), affine)

    # liver: the voxel centres inside its closed surface (Open3D's ray-casting occupancy)
    liver = atlas.organs["liver"]
    liver_ras = liver.vertices @ R_RAS_SIM.T
    mesh = o3d.t.geometry.TriangleMesh()
    mesh.vertex.positions = o3d.core.Tensor.from_numpy(liver_ras.astype(np.float32))
    mesh.triangle.indices = o3d.core.Tensor.from_numpy(liver.triangles.astype(np.int32))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(mesh)
    pad = 1e-3 * max(spacing_mm)
    near = np.flatnonzero(np.all((centers_m >= liver_ras.min(axis=0) - pad)
                                 & (centers_m <= liver_ras.max(axis=0) + pad), axis=1))
    occupied = np.zeros(len(centers_m), dtype=np.uint8)
    query = o3d.core.Tensor.from_numpy(centers_m[near].astype(np.float32))
    occupied[near] = scene.compute_occupancy(query).numpy().astype(np.uint8)
    _save(out / "liver.nii.gz", occupied.reshape(shape), affine)

    write_markups(out / "landmarks.mrk.json",
                  {k: R_RAS_SIM @ v for k, v in atlas.keypoints.items()}, space="LPS")
    return out
