"""Circle refinement: re-estimate a Hough circle from the lesion edge seen in every direction.

The Hough accumulator places circles from edge votes, and on attenuating lesions (bright top,
darker bottom, acoustic shadow below) or in speckle its centre and radius are often off by a
few millimetres. Here the edge is located along ``directions`` rays from the candidate centre:
in each direction, the radius at which the radial profile (a polar resampling of the image,
averaged over the direction's rays) falls most steeply (rises, in hypoechoic mode) between
``lo·r`` and ``hi·r``. A least-squares circle through those edge
points — refitted once without the worst third of them — replaces the candidate if it is
plausible (radius within ``[lo, hi]·r``, centre moved by less than ``r/2``).

All lengths are working-resolution pixels.
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

RAYS_PER_DIRECTION = 4
"""Polar rays averaged into one edge direction."""
TIE_PX = 1e-9
"""Residuals (pixels) closer than this count as equal when the worst third is dropped."""


def fit_circle(points: FloatArray) -> tuple[float, float, float] | None:
    """Algebraic least-squares circle (Kåsa) through points (N, 2); None if degenerate."""
    if len(points) < 3:
        return None
    return _fit(points[:, 0].tolist(), points[:, 1].tolist())


def _fit(xs: list[float], ys: list[float]) -> tuple[float, float, float] | None:
    """:func:`fit_circle` on coordinate lists, in plain floats (a dozen points: far cheaper
    than array operations). The points are centred on their mean first, which decouples the
    normal equations of ``u² + v² = p·u + q·v + c`` into a 2 × 2 system for (p, q) and
    ``c = mean(u² + v²)`` — the same circle as the uncentred fit (the algebraic fit is
    translation invariant), with less cancellation."""
    n = len(xs)
    if n < 3:
        return None
    mx, my = math.fsum(xs) / n, math.fsum(ys) / n
    u = [x - mx for x in xs]
    v = [y - my for y in ys]
    z = [a * a + b * b for a, b in zip(u, v, strict=True)]
    suu = math.fsum(a * a for a in u)
    svv = math.fsum(b * b for b in v)
    suv = math.fsum(a * b for a, b in zip(u, v, strict=True))
    suz = math.fsum(a * c for a, c in zip(u, z, strict=True))
    svz = math.fsum(b * c for b, c in zip(v, z, strict=True))
    det = suu * svv - suv * suv
    if not det > 0.0:  # collinear (or coincident) points: no circle
        return None
    p = (suz * svv - svz * suv) / det
    q = (svz * suu - suz * suv) / det
    cx, cy = p / 2.0, q / 2.0
    r2 = math.fsum(z) / n + cx * cx + cy * cy
    if not math.isfinite(r2) or r2 <= 0:
        return None
    return mx + cx, my + cy, math.sqrt(r2)


def edge_points(level: NDArray[np.generic], valid: NDArray[np.bool_], x: float, y: float,
                r: float, sign: float, directions: int = 12, lo: float = 0.5,
                hi: float = 1.6, step_px: float = 1.0) -> FloatArray:
    """Edge point (x, y) per direction around (x, y): where the direction's radial profile
    drops most steeply (``sign`` −1: rises) between ``lo·r`` and ``hi·r``. The profiles come
    from a polar resampling (``cv2.warpPolar``, :data:`RAYS_PER_DIRECTION` rays averaged per
    direction); directions without a valid drop are left out. Returns (K, 2)."""
    reach = hi * r + 2.0 * step_px
    n_r = max(int(np.ceil(reach / step_px)), 4)
    per = RAYS_PER_DIRECTION
    n_a = directions * per
    flags = cv2.INTER_LINEAR | cv2.WARP_POLAR_LINEAR | cv2.WARP_FILL_OUTLIERS
    h, w = level.shape
    x0, y0 = max(int(x - reach) - 1, 0), max(int(y - reach) - 1, 0)
    x1, y1 = min(int(x + reach) + 2, w), min(int(y + reach) + 2, h)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return np.zeros((0, 2))
    centre = (float(x - x0), float(y - y0))
    sub_valid = valid[y0:y1, x0:x1]
    clipped = x - reach - 1 < 0 or y - reach - 1 < 0 or x + reach + 2 > w or y + reach + 2 > h
    src = level[y0:y1, x0:x1].astype(np.float32)
    if not clipped and sub_valid.all():
        num = cv2.warpPolar(src, (n_r, n_a), centre, reach, flags)
        mean = num.reshape(directions, per, n_r).mean(axis=1)
    else:  # normalised resampling: invalid pixels and pixels off the image carry no weight
        mask = sub_valid.astype(np.float32)
        num = cv2.warpPolar(src * mask, (n_r, n_a), centre, reach, flags)
        den = cv2.warpPolar(mask, (n_r, n_a), centre, reach, flags)
        num_d = num.reshape(directions, per, n_r).sum(axis=1)
        den_d = den.reshape(directions, per, n_r).sum(axis=1)
        mean = np.divide(num_d, den_d, out=np.full(num_d.shape, np.nan, np.float32),
                         where=den_d >= 0.5 * per)
    radii = np.arange(n_r) * (reach / n_r)  # warpPolar: column j at radius j·reach/n_r
    centres = radii[1:-1]  # the drop across sample j + 1
    inside = np.flatnonzero((centres >= lo * r) & (centres <= hi * r))
    if inside.size == 0:
        return np.zeros((0, 2))
    j0, j1 = int(inside[0]), int(inside[-1]) + 1  # the window is a run of samples
    drop = sign * (mean[:, j0:j1] - mean[:, j0 + 2:j1 + 2])
    drop[~np.isfinite(drop)] = -np.inf
    best = np.argmax(drop, axis=1)
    value = drop[np.arange(directions), best]
    ok = np.isfinite(value) & (value > 0)
    cos, sin = _directions(directions, per)
    rho = centres[best + j0]
    pts = np.column_stack([x + rho * cos, y + rho * sin])
    return pts[ok]


@lru_cache(maxsize=16)
def _directions(directions: int, per: int) -> tuple[FloatArray, FloatArray]:
    """Cosines and sines of the middle ray of each of ``directions`` directions of ``per``
    polar rays (read-only)."""
    n_a = directions * per
    angles = (np.arange(directions) * per + (per - 1) / 2.0) * (2.0 * np.pi / n_a)
    cos, sin = np.cos(angles), np.sin(angles)
    cos.setflags(write=False)
    sin.setflags(write=False)
    return cos, sin


def refine_circle(level: NDArray[np.generic], valid: NDArray[np.bool_], x: float, y: float,
                  r: float, sign: float, directions: int = 12, lo: float = 0.5,
                  hi: float = 1.6, r_max: float = np.inf) -> tuple[float, float, float] | None:
    """The refined circle (x, y, r), or None when the edge does not support a plausible one
    (also when its radius exceeds ``r_max``)."""
    pts = edge_points(level, valid, x, y, r, sign, directions, lo, hi)
    if len(pts) < max(5, directions // 2):
        return None
    xs, ys = pts[:, 0].tolist(), pts[:, 1].tolist()
    fit = _fit(xs, ys)
    if fit is None:
        return None
    resid = [abs(math.hypot(px - fit[0], py - fit[1]) - fit[2])
             for px, py in zip(xs, ys, strict=True)]
    # The best two thirds (and every point tied with the last of them: symmetric edge points
    # often have residuals equal but for rounding, which would otherwise decide).
    cut = sorted(resid)[(2 * len(resid)) // 3] + TIE_PX
    keep = [i for i, e in enumerate(resid) if e <= cut]
    if len(keep) >= 5:
        fit = _fit([xs[i] for i in keep], [ys[i] for i in keep]) or fit
    cx, cy, rr = fit
    if not (lo * r <= rr <= min(hi * r, r_max)) or math.hypot(cx - x, cy - y) > 0.5 * r:
        return None
    return cx, cy, rr
