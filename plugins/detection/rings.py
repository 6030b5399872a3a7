"""Radial intensity profiles around a candidate circle: the ``I(x)`` of the paper's CIR test.

``I(x)`` is the mean intensity of the (valid) pixels inside the circle of radius ``x`` around a
candidate centre (Section II-D: "the average intensity of the pixels in the circle of radius
x"). One histogram over the distance to the centre gives every disc mean and every annulus
mean at once, so the profile costs one pass over a small patch per candidate.

All quantities are in pixels of the image the profile is computed on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

BIN_PX = 0.5
"""Width of one radial histogram bin, pixels."""


@dataclass(frozen=True)
class RadialProfile:
    """Cumulative sums over concentric rings of width :data:`BIN_PX` around one centre.

    Index k of each array covers the pixels whose distance d to the centre is below
    ``k·BIN_PX`` (index 0 is empty), so any disc or annulus is a difference of two entries.

    Attributes:
        sums: (K + 1,) sum of the intensities of the valid pixels.
        counts: (K + 1,) number of valid pixels.
        totals: (K + 1,) number of pixels, valid or not (outside the image included).
    """

    sums: list[float]
    counts: list[float]
    totals: list[float]

    def _index(self, radius_px: float) -> int:
        return min(max(round(radius_px / BIN_PX), 0), len(self.sums) - 1)

    def disc_mean(self, radius_px: float) -> float:
        """``I(radius)``: mean of the valid pixels with d < radius (NaN if there are none)."""
        return self.annulus_mean(0.0, radius_px)

    def annulus_mean(self, inner_px: float, outer_px: float) -> float:
        """Mean of the valid pixels with inner ≤ d < outer (NaN if there are none)."""
        i, k = self._index(inner_px), self._index(outer_px)
        n = self.counts[k] - self.counts[i]
        return (self.sums[k] - self.sums[i]) / n if n > 0 else float("nan")

    def valid_fraction(self, inner_px: float, outer_px: float) -> float:
        """Share of the annulus inner ≤ d < outer that is valid and inside the image."""
        i, k = self._index(inner_px), self._index(outer_px)
        total = self.totals[k] - self.totals[i]
        return (self.counts[k] - self.counts[i]) / total if total > 0 else 0.0


def _cumulative(per_ring: NDArray[np.floating] | NDArray[np.integer]) -> list[float]:
    return [0.0, *np.cumsum(per_ring, dtype=np.float64).tolist()]


def radial_profile(
    image: NDArray[np.floating] | NDArray[np.integer],
    valid: NDArray[np.bool_],
    center_xy: tuple[float, float],
    max_radius_px: float,
) -> RadialProfile:
    """Radial histogram of ``image`` around ``center_xy`` out to ``max_radius_px``.

    Args:
        image: (H, W) intensities.
        valid: (H, W) mask of the pixels that carry signal (inside the imaged sector).
        center_xy: centre (x, y) in pixels (pixel centres at integer coordinates).
        max_radius_px: outermost radius of interest, pixels.

    Returns:
        The :class:`RadialProfile`; pixels outside the image count as invalid.
    """
    h, w = image.shape
    cx, cy = float(center_xy[0]), float(center_xy[1])
    reach = int(np.ceil(max_radius_px)) + 1
    x0, x1 = int(np.floor(cx)) - reach, int(np.ceil(cx)) + reach + 1
    y0, y1 = int(np.floor(cy)) - reach, int(np.ceil(cy)) + reach + 1
    xs = np.arange(x0, x1, dtype=np.float64) - cx
    ys = np.arange(y0, y1, dtype=np.float64) - cy
    dist = np.sqrt(ys[:, None] ** 2 + xs[None, :] ** 2)
    nbins = int(np.ceil(max_radius_px / BIN_PX)) + 1
    bins = np.minimum((dist / BIN_PX).astype(np.int64), nbins)  # bin nbins = beyond reach
    totals = np.bincount(bins.ravel(), minlength=nbins + 1)[:nbins]
    # Clip the patch to the image; the part outside simply contributes nothing valid.
    cx0, cx1 = max(x0, 0), min(x1, w)
    cy0, cy1 = max(y0, 0), min(y1, h)
    if cx1 <= cx0 or cy1 <= cy0:
        zeros = [0.0] * (nbins + 1)
        return RadialProfile(zeros, list(zeros), _cumulative(totals))
    sub_bins = bins[cy0 - y0 : cy1 - y0, cx0 - x0 : cx1 - x0]
    sub_valid = valid[cy0:cy1, cx0:cx1]
    sel = sub_bins[sub_valid]
    vals = image[cy0:cy1, cx0:cx1][sub_valid].astype(np.float64)
    sums = np.bincount(sel, weights=vals, minlength=nbins + 1)[:nbins]
    counts = np.bincount(sel, minlength=nbins + 1)[:nbins]
    return RadialProfile(_cumulative(sums), _cumulative(counts), _cumulative(totals))
