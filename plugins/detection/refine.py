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

import cv2
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

RAYS_PER_DIRECTION = 4
"""Polar rays averaged into one edge direction."""


def fit_circle(points: FloatArray) -> tuple[float, float, float] | None:
    """Algebraic least-squares circle (Kåsa) through points (N, 2); None if degenerate."""
    if len(points) < 3:
        return None
    x, y = points[:, 0], points[:, 1]
    A = np.column_stack([x, y, np.ones(len(x))])
    b = x * x + y * y
    try:  # normal equations of the 3-parameter linear fit (cheaper than lstsq)
        sol = np.linalg.solve(A.T @ A, A.T @ b)
    except np.linalg.LinAlgError:
        return None
    cx, cy = sol[0] / 2.0, sol[1] / 2.0
    r2 = sol[2] + cx * cx + cy * cy
    if not np.isfinite(r2) or r2 <= 0:
        return None
    return float(cx), float(cy), float(np.sqrt(r2))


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
    drop = sign * (mean[:, :-2] - mean[:, 2:])  # drop across sample j + 1
    centres = radii[1:-1]
    window = (centres >= lo * r) & (centres <= hi * r)
    if not window.any():
        return np.zeros((0, 2))
    drop = np.where(window[None, :] & np.isfinite(drop), drop, -np.inf)
    best = np.argmax(drop, axis=1)
    value = drop[np.arange(directions), best]
    ok = np.isfinite(value) & (value > 0)
    angles = (np.arange(directions) * per + (per - 1) / 2.0) * (2.0 * np.pi / n_a)
    rho = centres[best]
    pts = np.column_stack([x + rho * np.cos(angles), y + rho * np.sin(angles)])
    return pts[ok]


def refine_circle(level: NDArray[np.generic], valid: NDArray[np.bool_], x: float, y: float,
                  r: float, sign: float, directions: int = 12, lo: float = 0.5,
                  hi: float = 1.6, r_max: float = np.inf) -> tuple[float, float, float] | None:
    """The refined circle (x, y, r), or None when the edge does not support a plausible one
    (also when its radius exceeds ``r_max``)."""
    pts = edge_points(level, valid, x, y, r, sign, directions, lo, hi)
    if len(pts) < max(5, directions // 2):
        return None
    fit = fit_circle(pts)
    if fit is None:
        return None
    resid = np.abs(np.hypot(pts[:, 0] - fit[0], pts[:, 1] - fit[1]) - fit[2])
    keep = resid <= np.sort(resid)[(2 * len(resid)) // 3]
    if keep.sum() >= 5:
        fit = fit_circle(pts[keep]) or fit
    cx, cy, rr = fit
    if not (lo * r <= rr <= min(hi * r, r_max)) or np.hypot(cx - x, cy - y) > 0.5 * r:
        return None
    return cx, cy, rr
