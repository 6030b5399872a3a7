"""The detector's lengths in pixels of one frame: from millimetres through ``spacing_mm``, and
the denoising scale from the speckle measured in the frame.

Physical parameters (radii, ring step, working resolution) are converted with the frame's
pixel size. The speckle size is the width of the image's autocorrelation: over a square patch
of the valid region (the imaged sector) around its median pixel, the full width at half
maximum of the normalised autocorrelation (after removing the local mean over half the patch,
so that a lesion or an organ edge in the patch does not widen it) along x (lateral) and along
y (axial), in frame pixels; their geometric mean is the speckle size. Fully developed speckle has an
autocorrelation as wide as the system's point-spread function, so the Gaussian denoising σ is
set to a multiple of it: the same multiple averages the same number of speckle cells on any
scanner, whatever its frequency and beamforming. On a 64-pixel patch the measurement is within
20 % for speckle of 3–7 pixels (FWHM); the local-mean removal narrows wider texture, and
texture wider than 8 pixels (geometric mean) is taken for structure, not speckle
(:func:`speckle_size_px`), in which case the detector falls back to its fixed blur.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

PATCH_PX = 64
"""Side of the patch the speckle autocorrelation is measured on, frame pixels."""
MIN_VALID_SHARE = 0.5
"""At least this share of the patch must be valid for a measurement."""
MIN_SPECKLE_DB = 2.5
"""Below this standard deviation (dB, local mean removed) a patch holds no developed speckle
(whose log-compressed standard deviation is 5.6 dB, 3–6 dB after the display's smoothing) but
only structure: edges, shadows, a noiseless rendering."""


@dataclass(frozen=True)
class PixelScale:
    """The configuration's lengths in pixels of one frame (full resolution unless noted).

    Attributes:
        downsample: integer area-downsampling factor to the working resolution.
        min_radius_px, max_radius_px: searched radius range.
        delta_px: CIR ring step δ.
        min_dist_px: minimum distance between Hough circle centres.
        blur_sigma_px: Gaussian denoising σ before the Hough step.
        fine_sigma_px: light denoising σ (target pixels, final refinement).
        speckle_px: measured (or given) speckle size; NaN when not measured.
        hough_factor: area-downsampling factor (≥ 1, not necessarily an integer) from the
            working grid to the Hough step's image (from ``hough_spacing_mm``).
    """

    downsample: int
    min_radius_px: float
    max_radius_px: float
    delta_px: float
    min_dist_px: float
    blur_sigma_px: float
    fine_sigma_px: float
    speckle_px: float
    hough_factor: float = 1.0


def _half_width(profile: NDArray[np.float64]) -> float:
    """Full width at half maximum of a normalised one-sided autocorrelation profile (lag 0
    first), pixels; linear interpolation between lags."""
    below = np.flatnonzero(profile < 0.5)
    if len(below) == 0:
        return 2.0 * float(len(profile))
    k = int(below[0])
    if k == 0:
        return 0.0
    a, b = float(profile[k - 1]), float(profile[k])
    return 2.0 * ((k - 1) + (a - 0.5) / (a - b))


def _max_lag(n: int) -> int:
    """The largest autocorrelation lag :func:`speckle_size_px` needs on an ``n``-pixel patch:
    a full width at half maximum below ``n / 4`` (the widest accepted) crosses half the
    maximum by lag ``n // 8``; one more lag tells a wider profile from it."""
    return n // 8 + 1


def _row_autocorrelation(z: NDArray[np.float64], lags: int) -> NDArray[np.float64]:
    """(lags + 1,) sums over the rows of ``z`` of their 1-D autocorrelations (no wrap-around)
    at lags 0…``lags``: each row is followed by ``lags`` zeros and the rows are joined, so one
    1-D correlation of the joined rows with themselves gives every lag (a product across a row
    end always takes a zero)."""
    rows, n = z.shape
    padded = np.zeros((rows, n + lags))
    padded[:, :n] = z
    flat = padded.ravel()
    return np.asarray(np.correlate(flat, flat[: flat.size - lags], "valid"), np.float64)


def _median_index(counts: NDArray[np.integer[Any]]) -> int:
    """``int(np.median(i))`` over the indices i of a sample holding ``counts[i]`` copies of
    each (the valid pixels' median row or column, from their projection)."""
    c = np.cumsum(counts)
    total = int(c[-1])

    def value(k: int) -> int:  # the k-th (0-based) sorted index
        return int(np.searchsorted(c, k, side="right"))

    if total % 2:
        return value(total // 2)
    return int((value(total // 2 - 1) + value(total // 2)) / 2)


def speckle_size_px(image: NDArray[np.uint8], valid: NDArray[np.bool_] | None,
                    patch_px: int = PATCH_PX,
                    min_std_grey: float = MIN_SPECKLE_DB * 255.0 / 50.0
                    ) -> tuple[float, float] | None:
    """(lateral, axial) speckle size of ``image`` in its pixels: the full widths at half
    maximum of the autocorrelation of a ``patch_px`` square of the valid region (centred on
    the valid pixels' median, clipped to the image), local mean removed. None when the patch is
    mostly invalid, has no developed speckle (standard deviation below ``min_std_grey``, by
    default :data:`MIN_SPECKLE_DB` at 50 dB of dynamic range) or its texture is too wide to be
    speckle (a width of a quarter of the patch, or a geometric mean of an eighth: an edge or a
    shadow in the patch).

    Args:
        image: (H, W) grey levels.
        valid: (H, W) pixels inside the imaged sector; None: the non-zero pixels (tested
            only where the measurement looks, not over the whole frame).
        patch_px: patch side, pixels (smaller for small images).
        min_std_grey: least standard deviation of speckle, grey levels.
    """
    h, w = image.shape
    n = int(min(patch_px, h, w))
    coarse = np.ascontiguousarray(image[::4, ::4] > 0 if valid is None else valid[::4, ::4])
    # Valid pixels per coarse row and column (cv2.reduce: a few times cheaper than numpy's).
    rows = np.asarray(cv2.reduce(coarse.view(np.uint8), 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S),
                      np.int32).ravel()
    if not rows.any():
        return None
    cy = _median_index(rows) * 4
    cols = np.asarray(cv2.reduce(coarse.view(np.uint8), 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S),
                      np.int32).ravel()
    cx = _median_index(cols) * 4
    y0 = min(max(cy - n // 2, 0), h - n)
    x0 = min(max(cx - n // 2, 0), w - n)
    patch = image[y0:y0 + n, x0:x0 + n].astype(np.float32)
    ok = (patch > 0) if valid is None else valid[y0:y0 + n, x0:x0 + n]
    valid_count = int(np.count_nonzero(ok))
    if valid_count < MIN_VALID_SHARE * ok.size:
        return None
    # Remove the local mean (a box of half the patch): an organ edge or a lesion in the patch
    # would otherwise widen the autocorrelation far beyond the speckle.
    k = (n // 2) | 1
    if valid_count == ok.size:  # all valid (the usual case): every box holds k² pixels
        local = cv2.boxFilter(patch, -1, (k, k), normalize=False,
                              borderType=cv2.BORDER_REFLECT) / np.float32(k * k)
        z = (patch - local).astype(np.float64)
    else:
        okf = ok.astype(np.float32)
        num = cv2.boxFilter(patch * okf, -1, (k, k), normalize=False,
                            borderType=cv2.BORDER_REFLECT)
        den = cv2.boxFilter(okf, -1, (k, k), normalize=False, borderType=cv2.BORDER_REFLECT)
        local = num / np.maximum(den, 1.0)
        z = np.where(ok, patch - local, 0.0).astype(np.float64)
    # Only the autocorrelation's zero-lag row and column are used, and only up to the lag at
    # which a width reaches the n/4 limit below (a wider one is rejected whatever its value):
    # each lag k is one sum of products of the patch with itself shifted by k, along x
    # (lateral) or y (axial) — the same numbers as the 2-D autocorrelation's axes.
    lags = _max_lag(n)
    ac_x = _row_autocorrelation(z, lags)
    if ac_x[0] < min_std_grey**2 * valid_count:
        return None  # no texture: a noiseless image
    ac_y = _row_autocorrelation(z.T, lags)
    size = _half_width(ac_x / ac_x[0]), _half_width(ac_y / ac_x[0])
    if max(size) >= n / 4 or size[0] * size[1] >= (n / 8) ** 2:
        return None  # wider than the local-mean removal lets speckle be: structure
    return size
