"""How base-frame coordinates are written for 3D Slicer.

The robot base frame B has no anatomical meaning, so the exports declare **B's axes to be
Slicer's R, A, S axes** (x → Right, y → Anterior, z → Superior), in millimetres: a point at
``p`` metres in B shows in Slicer at RAS ``1000·p``, so the numbers a user reads in Slicer's
data probe are the base-frame coordinates in millimetres, and the volume and the markups
(written with the same mapping) overlay exactly.

Files may be written in either patient space Slicer reads: ``RAS`` (coordinates as above) or
``LPS`` (the NRRD/DICOM convention, Slicer's default for files): ``LPS = (−R, −A, S)``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

Space = Literal["LPS", "RAS"]

NRRD_SPACE: dict[str, str] = {"LPS": "left-posterior-superior",
                              "RAS": "right-anterior-superior"}
"""NRRD ``space:`` field value of each space."""

_FLIP: dict[str, NDArray[np.float64]] = {"LPS": np.array([-1.0, -1.0, 1.0]),
                                         "RAS": np.array([1.0, 1.0, 1.0])}


def _flip(space: str) -> NDArray[np.float64]:
    try:
        return _FLIP[space]
    except KeyError:
        raise ValueError(f"space must be LPS or RAS, got {space!r}") from None


def base_to_space_mm(points_m: ArrayLike, space: Space = "LPS") -> NDArray[np.float64]:
    """Points (..., 3) in B, metres → coordinates in ``space``, millimetres."""
    return np.asarray(points_m, dtype=np.float64) * 1000.0 * _flip(space)


def space_mm_to_base(coords_mm: ArrayLike, space: Space = "LPS") -> NDArray[np.float64]:
    """Coordinates (..., 3) in ``space``, millimetres → points in B, metres."""
    return np.asarray(coords_mm, dtype=np.float64) * _flip(space) / 1000.0


def directions_to_space_mm(vectors_m: ArrayLike, space: Space = "LPS") -> NDArray[np.float64]:
    """Direction vectors (..., 3) in B, metres → the same vectors in ``space``, millimetres."""
    return base_to_space_mm(vectors_m, space)
