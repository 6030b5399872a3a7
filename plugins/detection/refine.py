"""Circle refinement: re-estimate a Hough circle from the lesion edge seen in every direction.

The Hough accumulator places circles from edge votes, and on attenuating lesions (bright top,
darker bottom, acoustic shadow below) or in speckle its centre and radius are often off by a
few millimetres. Here the edge is located along ``directions`` rays from the candidate centre:
in each angular sector, the radius at which the sector's ring mean falls most steeply (rises,
in hypoechoic mode) between ``lo·r`` and ``hi·r``. A least-squares circle through those edge
points — refitted once without the worst third of them — replaces the candidate if it is
plausible (radius within ``[lo, hi]·r``, centre moved by less than ``r/2``).

All lengths are working-resolution pixels.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from autobiopsy.plugins.detection.rings import BIN_PX, radial_profile

FloatArray = NDArray[np.float64]


def fit_circle(points: FloatArray) -> tuple[float, float, float] | None:
    """Algebraic least-squares circle (Kåsa) through points (N, 2); None if degenerate."""
    if len(points) < 3:
        return None
    x, y = points[:, 0], points[:, 1]
    A = np.column_stack([x, y, np.ones(len(x))])
    b = x * x + y * y
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    cx, cy = sol[0] / 2.0, sol[1] / 2.0
    r2 = sol[2] + cx * cx + cy * cy
    if not np.isfinite(r2) or r2 <= 0:
        return None
    return float(cx), float(cy), float(np.sqrt(r2))


def edge_points(level: NDArray[np.generic], valid: NDArray[np.bool_], x: float, y: float,
                r: float, sign: float, directions: int = 16, lo: float = 0.5,
                hi: float = 1.6, step_px: float = 1.0) -> FloatArray:
    """Edge point (x, y) per direction around (x, y): where the sector's ring mean drops most
    steeply (``sign`` −1: rises) between ``lo·r`` and ``hi·r``. Directions without a valid drop
    are left out; returns (K, 2)."""
    reach = hi * r + 2.0 * step_px
    p = radial_profile(level, valid, (x, y), reach, directions)
    k = max(1, round(step_px / BIN_PX))
    cols = np.arange(0, p.sums.shape[1], k)
    s = np.diff(p.sums[:, cols], axis=1)
    n = np.diff(p.counts[:, cols], axis=1)
    mean = np.divide(s, n, out=np.full(s.shape, np.nan), where=n > 0)  # ring j: [j, j+1)·step
    radii = (np.arange(mean.shape[1]) + 0.5) * k * BIN_PX
    drop = sign * (mean[:, :-2] - mean[:, 2:])  # drop across ring j+1, centred at radii[j+1]
    centres = radii[1:-1]
    window = (centres >= lo * r) & (centres <= hi * r)
    if not window.any():
        return np.zeros((0, 2))
    drop = np.where(window[None, :], drop, -np.inf)
    drop = np.nan_to_num(drop, nan=-np.inf)
    best = np.argmax(drop, axis=1)
    ok = np.isfinite(drop[np.arange(directions), best]) & (
        drop[np.arange(directions), best] > 0)
    angles = -np.pi + (np.arange(directions) + 0.5) * (2.0 * np.pi / directions)
    rho = centres[best]
    pts = np.column_stack([x + rho * np.cos(angles), y + rho * np.sin(angles)])
    return pts[ok]


def refine_circle(level: NDArray[np.generic], valid: NDArray[np.bool_], x: float, y: float,
                  r: float, sign: float, directions: int = 16, lo: float = 0.5,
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
    keep = resid <= np.quantile(resid, 2.0 / 3.0)
    if keep.sum() >= 5:
        fit = fit_circle(pts[keep]) or fit
    cx, cy, rr = fit
    if not (lo * r <= rr <= min(hi * r, r_max)) or np.hypot(cx - x, cy - y) > 0.5 * r:
        return None
    return cx, cy, rr
