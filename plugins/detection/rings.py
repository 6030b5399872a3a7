"""Radial intensity profiles around a candidate circle: the ``I(x)`` of the paper's CIR test.

``I(x)`` is the mean intensity of the (valid) pixels inside the circle of radius ``x`` around a
candidate centre (Section II-D: "the average intensity of the pixels in the circle of radius
x"). One histogram over (distance to the centre, angular sector) gives every disc mean and
every annulus mean — whole or per sector — at once, so the profile costs a few ``bincount``
passes over a small patch per candidate. The patch geometry (bin of every pixel) depends only
on the reach and on the sub-pixel part of the centre, so it is cached.

All quantities are in pixels of the image the profile is computed on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

BIN_PX = 0.5
"""Width of one radial histogram bin, pixels."""
CENTRE_STEP_PX = 0.5
"""Candidate centres are rounded to this sub-pixel step (so patch geometries can be cached)."""


@dataclass(frozen=True)
class RadialProfile:
    """Cumulative sums over concentric rings of width :data:`BIN_PX` around one centre.

    Column k covers the pixels whose distance d to the centre is below ``k·BIN_PX`` (column 0
    is empty), so any disc or annulus is a difference of two columns; row s is angular sector s
    of ``n_sectors`` equal sectors (angle measured from +x towards +y, starting at −π).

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
        one = self.sums.shape[0] == 1
        for name, a in (("_sum", self.sums), ("_count", self.counts), ("_total", self.totals)):
            object.__setattr__(self, name, (a[0] if one else a.sum(axis=0)).tolist())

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

    def sector_means(self, inner_px: float, outer_px: float) -> FloatArray:
        """(S,) mean of the valid pixels with inner ≤ d < outer in each sector (NaN if none);
        ``inner_px = 0`` gives the wedge (disc sector) means."""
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


@dataclass(frozen=True)
class _Geometry:
    bins: NDArray[np.intp]  # (P, P) flat bin of each patch pixel
    totals: FloatArray  # (S, K + 1) cumulative pixels per bin
    size: int  # number of flat bins (S · (K + 1))
    nbins: int  # K


BASE_REACH = 96
"""Half-side of the cached base grids (:func:`_base`), pixels: patches up to this reach are
cut out of them, larger ones computed directly."""


@lru_cache(maxsize=64)
def _base(reach: int, fx: float, fy: float, n_sectors: int
          ) -> tuple[NDArray[np.intp], NDArray[np.intp] | None]:
    """Radial bin (unclamped) and angular sector of every pixel of a (2·reach + 1)² patch
    whose centre pixel is offset by (fx, fy) from the circle centre (sectors: None for 1)."""
    offs = np.arange(-reach, reach + 1, dtype=np.float64)
    xs, ys = offs - fx, offs - fy
    dist = np.sqrt(ys[:, None] ** 2 + xs[None, :] ** 2)
    radial = (dist / BIN_PX).astype(np.intp)
    radial.setflags(write=False)
    if n_sectors == 1:
        return radial, None
    angle = np.arctan2(ys[:, None], xs[None, :])  # (-pi, pi]
    sector = np.minimum(((angle + np.pi) * (n_sectors / (2.0 * np.pi))).astype(np.intp),
                        n_sectors - 1)
    sector.setflags(write=False)
    return radial, sector


@lru_cache(maxsize=4096)
def _geometry(reach: int, fx: float, fy: float, nbins: int, n_sectors: int) -> _Geometry:
    """Bins of a (2·reach + 1)² patch whose centre pixel is offset by (fx, fy) from the circle
    centre: cut out of the base grid of its offset (:func:`_base`), so a new reach costs a
    clamp and a histogram, not a distance and angle map."""
    big = max(reach, BASE_REACH)
    radial, sector = _base(big, fx, fy, n_sectors)
    cut = slice(big - reach, big + reach + 1)
    bins = np.minimum(radial[cut, cut], nbins)  # nbins = beyond reach
    if sector is not None:
        bins += sector[cut, cut] * (nbins + 1)
    size = n_sectors * (nbins + 1)
    totals = np.bincount(bins.ravel(), minlength=size).reshape(n_sectors, nbins + 1)
    bins.setflags(write=False)
    cumulative = _cumulative(totals[:, :nbins].astype(np.float64))
    cumulative.setflags(write=False)
    return _Geometry(bins, cumulative, size, nbins)


def _cumulative(a: FloatArray) -> FloatArray:
    out = np.zeros((a.shape[0], a.shape[1] + 1))
    np.cumsum(a, axis=1, out=out[:, 1:])
    return out


def radial_profile(
    image: NDArray[np.generic],
    valid: NDArray[np.bool_],
    center_xy: tuple[float, float],
    max_radius_px: float,
    n_sectors: int = 1,
) -> RadialProfile:
    """Radial (and angular) histogram of ``image`` around ``center_xy``.

    Args:
        image: (H, W) intensities.
        valid: (H, W) mask of the pixels that carry signal (inside the imaged sector).
        center_xy: centre (x, y) in pixels (pixel centres at integer coordinates), rounded to
            :data:`CENTRE_STEP_PX`.
        max_radius_px: outermost radius of interest, pixels.
        n_sectors: number of equal angular sectors (1: whole rings only).

    Returns:
        The :class:`RadialProfile`; pixels outside the image count as invalid.
    """
    if n_sectors < 1:
        raise ValueError("n_sectors must be at least 1")
    h, w = image.shape
    q = 1.0 / CENTRE_STEP_PX
    cx, cy = round(float(center_xy[0]) * q) / q, round(float(center_xy[1]) * q) / q
    ix, iy = round(cx), round(cy)
    reach = math.ceil(max_radius_px) + 1
    nbins = math.ceil((reach - 1) / BIN_PX) + 1  # a function of reach: fewer geometries
    geo = _geometry(reach, cx - ix, cy - iy, nbins, n_sectors)
    x0, y0 = ix - reach, iy - reach
    cx0, cx1 = max(x0, 0), min(ix + reach + 1, w)
    cy0, cy1 = max(y0, 0), min(iy + reach + 1, h)
    shape = (n_sectors, nbins + 1)
    if cx1 <= cx0 or cy1 <= cy0:
        zeros = np.zeros((n_sectors, nbins))
        return RadialProfile(_cumulative(zeros), _cumulative(zeros), geo.totals)
    sub_bins = geo.bins[cy0 - y0 : cy1 - y0, cx0 - x0 : cx1 - x0]
    sub_valid = valid[cy0:cy1, cx0:cx1]
    patch = image[cy0:cy1, cx0:cx1]
    whole = sub_bins.shape == geo.bins.shape
    if sub_valid.all():
        sel, vals = sub_bins.ravel(), patch.ravel()
    else:
        whole = False
        sel, vals = sub_bins[sub_valid], patch[sub_valid]
    # bincount's weighted sums are float64 already (asarray: no copy).
    sums = np.asarray(np.bincount(sel, weights=vals, minlength=geo.size), np.float64
                      ).reshape(shape)[:, :nbins]
    if whole:  # every pixel of the patch is valid and inside the image: counts = totals
        return RadialProfile(_cumulative(sums), geo.totals, geo.totals)
    counts = np.bincount(sel, minlength=geo.size).reshape(shape)[:, :nbins]
    return RadialProfile(_cumulative(sums), _cumulative(counts.astype(np.float64)), geo.totals)
