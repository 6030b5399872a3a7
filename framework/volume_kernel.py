"""The inner loop of :func:`autobiopsy.volume.compound`, compiled by numba: each frame's pixels
added to the voxel grid's sums and hit counts in one pass, instead of index arrays gathered per
chunk of frames and two ``bincount`` passes over the whole grid per chunk (a scan's grid holds
millions of voxels; the frames touch a few per cent of them).

The voxel index of a pixel is computed exactly as the numpy version did — float32
``rint(R[k, 0]·x_U + R[k, 2]·z_U + off[k])`` per axis, with ``R = R_B_U / voxel`` and ``off =
(t − origin) / voxel`` — so the same pixels land in the same voxels; the sums are of whole
numbers (uint8 pixel values), exact in float64 in any order.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from autobiopsy.jit import kernel

__all__ = ["accumulate_frame", "finish_volume"]


@kernel
def accumulate_frame(image: NDArray[np.uint8], xs: NDArray[np.int64], ys: NDArray[np.int64],
                     xu: NDArray[np.float32], zu: NDArray[np.float32], R: NDArray[np.float32],
                     off: NDArray[np.float32], dims: NDArray[np.int64], ignore_zero: bool,
                     sums: NDArray[np.float64],
                     hits: NDArray[np.int64]) -> None:  # pragma: no cover - compiled
    """Add one frame's sampled pixels (image row ``ys[i]``, column ``xs[i]``, at ``(xu[i],
    zu[i])`` in the probe frame U, metres) to ``sums`` and ``hits`` (flat, C order over
    ``dims``), in place; pixels outside the grid, and zeros if ``ignore_zero``, are skipped.
    ``R`` (3, 3) and ``off`` (3,) map a U point to fractional voxel indices (float32)."""
    d0, d1, d2 = dims[0], dims[1], dims[2]
    for i in range(xs.shape[0]):
        value = image[ys[i], xs[i]]
        if ignore_zero and value == 0:
            continue
        x, z = xu[i], zu[i]
        i0 = np.int64(np.rint(R[0, 0] * x + R[0, 2] * z + off[0]))
        if i0 < 0 or i0 >= d0:
            continue
        i1 = np.int64(np.rint(R[1, 0] * x + R[1, 2] * z + off[1]))
        if i1 < 0 or i1 >= d1:
            continue
        i2 = np.int64(np.rint(R[2, 0] * x + R[2, 2] * z + off[2]))
        if i2 < 0 or i2 >= d2:
            continue
        flat = (i0 * d1 + i1) * d2 + i2
        sums[flat] += value
        hits[flat] += 1


@kernel
def finish_volume(sums: NDArray[np.float64], hits: NDArray[np.int64], data: NDArray[np.uint8],
                  counts: NDArray[np.int32]) -> None:  # pragma: no cover - compiled
    """Each voxel's rounded mean (``rint(sums / hits)``, clipped to 0..255; 0 where no pixel
    fell) into ``data`` and its hit count, saturated at the int32 maximum, into ``counts``
    (flat, in place): the same values as numpy's ``divide``/``rint``/``clip`` over the grid,
    without its four temporary grids."""
    top = np.iinfo(np.int32).max
    for i in range(sums.shape[0]):
        h = hits[i]
        if h > 0:
            m = np.rint(sums[i] / h)
            data[i] = np.uint8(min(max(m, 0.0), 255.0))
            counts[i] = np.int32(min(h, top))
        else:
            data[i] = 0
            counts[i] = 0
