"""NIfTI volumes built at run time for the atlas tests: masks rasterised from shapes given in
RAS+ millimetres on a grid of anisotropic voxels with a rotated (optionally mirrored) affine."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import nibabel as nib
import numpy as np
from numpy.typing import NDArray

from autobiopsy.export.slicer import write_markups
from autobiopsy.hardware.sim.phantom import ct_export

FloatArray = NDArray[np.float64]

SPACING_MM = (2.5, 3.0, 4.0)
BODY_CENTER_MM = np.array([10.0, -20.0, 30.0])
BODY_HALF_MM = np.array([60.0, 40.0, 70.0])  # box: x (R-L), y (A-P), z (S-I) half sizes
LIVER_CENTER_MM = np.array([35.0, -10.0, 40.0])  # on the patient's right (+x in RAS)
LIVER_SEMI_MM = np.array([30.0, 20.0, 25.0])
LANDMARKS_MM = {"left_chest": np.array([-20.0, 20.0, 90.0]),  # on the anterior face
                "right_chest": np.array([40.0, 20.0, 90.0]),
                "navel": np.array([10.0, 20.0, -10.0])}


def grid_affine(shape: tuple[int, int, int], spacing_mm: tuple[float, float, float],
                center_mm: FloatArray, rpy_rad: tuple[float, float, float] = (0.15, -0.1, 0.35),
                flips: tuple[float, float, float] = (-1.0, -1.0, 1.0)) -> FloatArray:
    """:func:`ct_export.grid_affine` with these tests' rotation by default."""
    return ct_export.grid_affine(shape, spacing_mm, center_mm, rpy_rad=rpy_rad, flips=flips)


def rasterise(inside: Callable[[FloatArray], NDArray[np.bool_]], shape: tuple[int, int, int],
              affine: FloatArray) -> NDArray[np.uint8]:
    """uint8 mask of the voxels whose centre ``inside`` (RAS+ mm, (N, 3) → (N,)) accepts."""
    p = ct_export.voxel_centers_mm(shape, affine).reshape(-1, 3)
    return inside(p).reshape(shape).astype(np.uint8)


def in_box(p: FloatArray) -> NDArray[np.bool_]:
    return np.all(np.abs(p - BODY_CENTER_MM) <= BODY_HALF_MM, axis=1)


def in_liver(p: FloatArray) -> NDArray[np.bool_]:
    return np.sum(((p - LIVER_CENTER_MM) / LIVER_SEMI_MM) ** 2, axis=1) <= 1.0


def save(path: Path, data: NDArray[np.generic], affine: FloatArray,
         labels: dict[int, str] | None = None) -> Path:
    """Write ``data`` as NIfTI; ``labels`` embeds a label table as TotalSegmentator's --ml
    does (an XML header extension of ``<Label Key="5">liver</Label>`` elements)."""
    img = nib.Nifti1Image(data, affine)
    if labels is not None:
        body = "".join(f'<Label Key="{k}" Red="1" Green="0" Blue="0" Alpha="1">'
                       f"<![CDATA[{v}]]></Label>\n" for k, v in labels.items())
        xml = ('<?xml version="1.0" encoding="UTF-8"?><CaretExtension><VolumeInformation '
               f'Index="0"><LabelTable>{body}</LabelTable></VolumeInformation>'
               "</CaretExtension>")
        img.header.extensions.append(nib.nifti1.Nifti1Extension(0, xml.encode()))
    nib.save(img, path)
    return path


def box_phantom(folder: Path, *, flips: tuple[float, float, float] = (-1.0, -1.0, 1.0),
                body_name: str = "body_trunc", space: str = "LPS") -> FloatArray:
    """A TotalSegmentator-like folder: ``<body_name>.nii.gz`` (the box), ``liver.nii.gz``
    (the ellipsoid), ``landmarks.mrk.json`` (in ``space``). Returns the affine."""
    folder.mkdir(parents=True, exist_ok=True)
    shape = (72, 62, 48)
    affine = grid_affine(shape, SPACING_MM, BODY_CENTER_MM, flips=flips)
    save(folder / f"{body_name}.nii.gz", rasterise(in_box, shape, affine), affine)
    save(folder / "liver.nii.gz", rasterise(in_liver, shape, affine), affine)
    write_markups(folder / "landmarks.mrk.json",
                  {k: v * 1e-3 for k, v in LANDMARKS_MM.items()}, space=space)  # type: ignore[arg-type]
    return affine
