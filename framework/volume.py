"""Compounding tracked 2-D ultrasound frames into a 3-D volume in the base frame B (paper,
Section II-C: "A 3D volume is constructed by stacking these 2D US images").

Every pixel of every frame is lifted to B (:mod:`autobiopsy.imaging`) and averaged into the
nearest voxel of an axis-aligned grid with edge ``voxel_m``; voxels no pixel reached stay 0
with a hit count of 0 (no hole filling). Units: metres, grey levels.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autobiopsy.errors import StageError
from autobiopsy.imaging import pixels_to_probe
from autobiopsy.model import UltrasoundFrame
from autobiopsy.volume_kernel import accumulate_frame, finish_volume

FloatArray = NDArray[np.float64]

__all__ = ["Volume", "compound", "frame_bounds"]

MAX_VOXELS = 200_000_000
"""Largest grid :func:`compound` builds (about 200 MB of uint8)."""


@dataclass(frozen=True)
class Volume:
    """A scalar volume on an axis-aligned grid of the base frame B.

    Attributes:
        data: (nx, ny, nz) voxel values; index (i, j, k) runs along B's x, y, z.
        origin_m: (3,) position in B of the centre of voxel (0, 0, 0), metres.
        spacing_m: (3,) voxel edge along B's x, y, z, metres.
        hits: (nx, ny, nz) number of pixels averaged into each voxel (None if unknown).
    """

    data: NDArray[np.generic]
    origin_m: FloatArray
    spacing_m: FloatArray
    hits: NDArray[np.int32] | None = None

    @property
    def shape(self) -> tuple[int, int, int]:
        """Grid size (nx, ny, nz)."""
        nx, ny, nz = self.data.shape
        return int(nx), int(ny), int(nz)

    def index_to_base(self, ijk: ArrayLike) -> FloatArray:
        """Voxel indices (N, 3) (fractional allowed) to points (N, 3) in B, metres."""
        return np.asarray(ijk, dtype=np.float64) * self.spacing_m + self.origin_m

    def base_to_index(self, points_b: ArrayLike) -> FloatArray:
        """Points (N, 3) in B (metres) to fractional voxel indices (N, 3)."""
        return (np.asarray(points_b, dtype=np.float64) - self.origin_m) / self.spacing_m

    def sample(self, points_b: ArrayLike) -> FloatArray:
        """Nearest-voxel values at points (N, 3) in B; NaN outside the grid."""
        idx = np.rint(self.base_to_index(np.atleast_2d(points_b))).astype(np.int64)
        inside = np.all((idx >= 0) & (idx < np.array(self.shape)), axis=1)
        out = np.full(len(idx), np.nan)
        i = idx[inside]
        out[inside] = self.data[i[:, 0], i[:, 1], i[:, 2]]
        return out


def _pixel_grid(shape: tuple[int, int], stride: int) -> FloatArray:
    h, w = shape
    ys, xs = np.mgrid[0:h:stride, 0:w:stride]
    return np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float64)


def frame_bounds(frames: Sequence[UltrasoundFrame]) -> tuple[FloatArray, FloatArray]:
    """Lower and upper corner (metres, B) of the box holding every frame's image rectangle."""
    corners = []
    for f in frames:
        if f.probe_pose is None:
            continue
        h, w = f.image.shape
        px = np.array([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]], dtype=np.float64)
        corners.append(f.probe_pose.apply(pixels_to_probe(px, f.spacing_mm, f.origin_px)))
    if not corners:
        raise StageError("no frame with a probe pose to compound")
    allc = np.concatenate(corners, axis=0)
    return allc.min(axis=0), allc.max(axis=0)


def compound(
    frames: Sequence[UltrasoundFrame],
    voxel_m: float = 0.001,
    *,
    pixel_stride: int | None = None,
    bounds: tuple[ArrayLike, ArrayLike] | None = None,
    ignore_zero: bool = True,
) -> Volume:
    """Average the frames' pixels into a voxel grid of edge ``voxel_m`` in B.

    Args:
        frames: frames with ``probe_pose`` set (frames without one are skipped).
        voxel_m: voxel edge, metres.
        pixel_stride: use every n-th pixel along x and y; None picks the largest stride whose
            pixel step is at most one voxel.
        bounds: (lower, upper) corners of the grid in B, metres; default: all frames' extent.
        ignore_zero: skip pixels of value 0 (outside the imaged sector).

    Returns:
        A uint8 :class:`Volume` (rounded means) with the per-voxel hit counts.

    Raises:
        StageError: no usable frame, a non-positive voxel or a grid above :data:`MAX_VOXELS`.
    """
    if voxel_m <= 0:
        raise StageError(f"voxel size must be positive, got {voxel_m} m")
    posed = [f for f in frames if f.probe_pose is not None]
    if not posed:
        raise StageError("no frame with a probe pose to compound")
    lower, upper = (np.asarray(b, dtype=np.float64) for b in
                    (bounds if bounds is not None else frame_bounds(posed)))
    origin = np.floor(lower / voxel_m) * voxel_m
    dims = (np.floor((upper - origin) / voxel_m + 0.5).astype(np.int64) + 1).clip(min=1)
    nvox = int(np.prod(dims))
    if nvox > MAX_VOXELS:
        raise StageError(f"volume of {dims.tolist()} voxels exceeds {MAX_VOXELS}; "
                         "use a larger voxel")
    sums = np.zeros(nvox)
    hits = np.zeros(nvox, dtype=np.int64)
    dims_i = np.ascontiguousarray(dims, dtype=np.int64)
    grids: dict[tuple[tuple[int, int], int, tuple[float, float], tuple[float, float]],
                tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.int64],
                      NDArray[np.int64]]] = {}
    for f in posed:
        stride = pixel_stride or max(1, int(voxel_m * 1000.0 / min(f.spacing_mm) + 1e-9))
        key = (f.image.shape, stride, f.spacing_mm, f.origin_px)
        if key not in grids:
            px = _pixel_grid(f.image.shape, stride)
            pts_u = pixels_to_probe(px, f.spacing_mm, f.origin_px).astype(np.float32)
            grids[key] = (np.ascontiguousarray(pts_u[:, 0]), np.ascontiguousarray(pts_u[:, 2]),
                          px[:, 0].astype(np.int64), px[:, 1].astype(np.int64))
        xu, zu, xs, ys = grids[key]
        assert f.probe_pose is not None
        # voxel indices (R·p + t − origin) / voxel: image pixels have y_U = 0, so each index
        # is a·x_U + b·z_U + c, in float32 (autobiopsy.volume_kernel)
        T = f.probe_pose.matrix
        R = (T[:3, :3] / voxel_m).astype(np.float32)
        off = ((T[:3, 3] - origin) / voxel_m).astype(np.float32)
        accumulate_frame(np.ascontiguousarray(f.image, dtype=np.uint8), xs, ys, xu, zu, R, off,
                         dims_i, ignore_zero, sums, hits)
    shape = (int(dims[0]), int(dims[1]), int(dims[2]))
    data = np.empty(nvox, dtype=np.uint8)
    counts = np.empty(nvox, dtype=np.int32)
    finish_volume(sums, hits, data, counts)
    return Volume(data=data.reshape(shape), origin_m=origin,
                  spacing_m=np.full(3, float(voxel_m)), hits=counts.reshape(shape))
