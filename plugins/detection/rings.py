"""Radial intensity profiles around a candidate circle: the ``I(x)`` of the paper's CIR test.

``I(x)`` is the mean intensity of the (valid) pixels inside the circle of radius ``x`` around a
candidate centre (Section II-D: "the average intensity of the pixels in the circle of radius
x"). One histogram over (distance to the centre, angular sector) gives every disc mean and
every annulus mean — whole or per sector — at once, so the profile costs one pass over a
small patch per candidate.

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

    Column k covers the pixels whose distance d to the centre is below ``k·BIN_PX`` (column 0
    is empty), so any disc or annulus is a difference of two columns; row s is angular sector s
    of ``n_sectors`` equal sectors (angle measured from +x towards +y).

    Attributes:
        sums: (S, K + 1) sums of the intensities of the valid pixels.
        counts: (S, K + 1) numbers of valid pixels.
        totals: (S, K + 1) numbers of pixels, valid or not (outside the image included).
    """

    sums: FloatArray
    counts: FloatArray
    totals: FloatArray

    def __post_init__(self) -> None:
        # Whole-circle columns as Python lists: scalar look-ups are then cheap.
        object.__setattr__(self, "_sum", self.sums.sum(axis=0).tolist())
        object.__setattr__(self, "_count", self.counts.sum(axis=0).tolist())
        object.__setattr__(self, "_total", self.totals.sum(axis=0).tolist())

    @property
    def n_sectors(self) -> int:
        """Number of angular sectors."""
        return int(self.sums.shape[0])

    def _index(self, radius_px: float) -> int:
        return min(max(round(radius_px / BIN_PX), 0), self.sums.shape[1] - 1)

    def disc_mean(self, radius_px: float) -> float:
        """``I(radius)``: mean of the valid pixels with d < radius (NaN if there are none)."""
        return self.annulus_mean(0.0, radius_px)

    def annulus_mean(self, inner_px: float, outer_px: float) -> float:
        """Mean of the valid pixels with inner ≤ d < outer (NaN if there are none)."""
        i, k = self._index(inner_px), self._index(outer_px)
        s: list[float] = self._sum  # type: ignore[attr-defined]
        c: list[float] = self._count  # type: ignore[attr-defined]
        n = c[k] - c[i]
        return (s[k] - s[i]) / n if n > 0 else float("nan")

    def valid_fraction(self, inner_px: float, outer_px: float) -> float:
        """Share of the annulus inner ≤ d < outer that is valid and inside the image."""
        i, k = self._index(inner_px), self._index(outer_px)
        c: list[float] = self._count  # type: ignore[attr-defined]
        t: list[float] = self._total  # type: ignore[attr-defined]
        total = t[k] - t[i]
        return (c[k] - c[i]) / total if total > 0 else 0.0

    def sector_annulus_means(self, inner_px: float, outer_px: float) -> FloatArray:
        """(S,) mean of the valid pixels with inner ≤ d < outer in each sector (NaN if none)."""
        i, k = self._index(inner_px), self._index(outer_px)
        n = self.counts[:, k] - self.counts[:, i]
        s = self.sums[:, k] - self.sums[:, i]
        return np.divide(s, n, out=np.full(len(n), np.nan), where=n > 0)

    def sector_valid_fractions(self, inner_px: float, outer_px: float) -> FloatArray:
        """(S,) share of each sector of the annulus that is valid and inside the image."""
        i, k = self._index(inner_px), self._index(outer_px)
        c = self.counts[:, k] - self.counts[:, i]
        t = self.totals[:, k] - self.totals[:, i]
        return np.divide(c, t, out=np.zeros(len(t)), where=t > 0)


def radial_profile(
    image: NDArray[np.floating] | NDArray[np.integer],
    valid: NDArray[np.bool_],
    center_xy: tuple[float, float],
    max_radius_px: float,
    n_sectors: int = 1,
) -> RadialProfile:
    """Radial (and angular) histogram of ``image`` around ``center_xy``.

    Args:
        image: (H, W) intensities.
        valid: (H, W) mask of the pixels that carry signal (inside the imaged sector).
        center_xy: centre (x, y) in pixels (pixel centres at integer coordinates).
        max_radius_px: outermost radius of interest, pixels.
        n_sectors: number of equal angular sectors (1: whole rings only).

    Returns:
        The :class:`RadialProfile`; pixels outside the image count as invalid.
    """
    if n_sectors < 1:
        raise ValueError("n_sectors must be at least 1")
    h, w = image.shape
    cx, cy = float(center_xy[0]), float(center_xy[1])
    reach = int(np.ceil(max_radius_px)) + 1
    x0, x1 = int(np.floor(cx)) - reach, int(np.ceil(cx)) + reach + 1
    y0, y1 = int(np.floor(cy)) - reach, int(np.ceil(cy)) + reach + 1
    xs = np.arange(x0, x1, dtype=np.float64) - cx
    ys = np.arange(y0, y1, dtype=np.float64) - cy
    dist = np.sqrt(ys[:, None] ** 2 + xs[None, :] ** 2)
    nbins = int(np.ceil(max_radius_px / BIN_PX)) + 1
    # Flat bin = sector · (nbins + 1) + ring; ring nbins collects everything beyond reach.
    bins = np.minimum((dist / BIN_PX).astype(np.int64), nbins)
    if n_sectors > 1:
        angle = np.arctan2(ys[:, None], xs[None, :])  # (-pi, pi]
        sector = ((angle + np.pi) * (n_sectors / (2.0 * np.pi))).astype(np.int64)
        bins = bins + np.minimum(sector, n_sectors - 1) * (nbins + 1)
    size = n_sectors * (nbins + 1)
    shape = (n_sectors, nbins + 1)
    totals = np.bincount(bins.ravel(), minlength=size).reshape(shape)[:, :nbins]
    cx0, cx1 = max(x0, 0), min(x1, w)
    cy0, cy1 = max(y0, 0), min(y1, h)
    if cx1 <= cx0 or cy1 <= cy0:
        sums = np.zeros((n_sectors, nbins))
        counts = np.zeros((n_sectors, nbins))
    else:
        sub_bins = bins[cy0 - y0 : cy1 - y0, cx0 - x0 : cx1 - x0]
        sub_valid = valid[cy0:cy1, cx0:cx1]
        sel = sub_bins[sub_valid]
        vals = image[cy0:cy1, cx0:cx1][sub_valid].astype(np.float64)
        sums = np.bincount(sel, weights=vals, minlength=size).reshape(shape)[:, :nbins].astype(
            np.float64)
        counts = np.bincount(sel, minlength=size).reshape(shape)[:, :nbins].astype(np.float64)

    def cumulative(a: NDArray[np.floating] | NDArray[np.integer]) -> FloatArray:
        out = np.zeros((n_sectors, nbins + 1))
        np.cumsum(a, axis=1, out=out[:, 1:])
        return out

    return RadialProfile(cumulative(sums), cumulative(counts), cumulative(totals))
