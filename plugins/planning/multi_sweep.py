"""The multi-sweep scan planner (paper, Sec. II-C).

The patch is described in a right-handed frame ``(a1, a2, a3)``: ``a3`` its mean outward
normal, ``a1`` the sweep direction (a base axis projected onto the patch plane, base y by
default, or the patch's principal in-plane axis; signed so that ``a1 · y_B ≥ 0``),
``a2 = a3 × a1``. The planner lays ``n`` parallel sweep lines along ``a1`` across ``a2``: the
centres of ``sweeps`` equal bands of the patch's width, or, without a count, lines
``sweep_spacing_m`` apart whose ±spacing/2 bands cover the width. Each line is clipped to the
patch's convex hull and gets ``m`` poses from end to end (``poses_per_sweep``, or one every
``step_m``, centred). Sweeps run in serpentine order (even sweeps along +a1, odd ones back).
Each position is the smoothed skin surface under the grid point
(:class:`~autobiopsy.plugins.planning.surface.SkinSurface`), and the probe z axis is the
inward normal there (tilt from ``-a3`` limited to ``max_tilt_rad``).

Orientation (the paper's equation, :func:`autobiopsy.transforms.look_rotation`):
``x = z × r / |z × r|``, ``y = z × x``, with the reference ``r``:

- ``image_plane: across`` (default): ``r = a1``, the sweep direction. The image plane (U x–z)
  is then perpendicular to the sweep and the probe moves along its elevation axis
  (``y_U ≈ −a1``): consecutive frames are parallel slices, the usual way to build a 3-D volume
  from a 2-D probe. With ``sweep_axis: y`` on a level patch ``r`` is the base y axis, exactly
  the paper's ``y_global`` (the default).
- ``image_plane: along``: ``r = a2``; the image plane contains the sweep direction
  (``x_U ≈ a1``).

All poses of a plan share the reference, so the probe never spins between sweeps.
``ScanPath.index`` is the visiting order within a sweep. Metres, radians, base frame B.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.errors import PlanningFailed
from autobiopsy.model import ScanPath, SkinPatch
from autobiopsy.plugins.planning.config import (  # noqa: F401 (bounds re-exported)
    MAX_POSES_PER_SWEEP,
    MAX_SWEEPS,
    MIN_SPACING_M,
    MIN_STEP_M,
    MultiSweepConfig,
)
from autobiopsy.plugins.planning.surface import SkinSurface
from autobiopsy.stages import ScanPlanner

FloatArray = NDArray[np.float64]

__all__ = ["MultiSweepConfig", "MultiSweepPlanner", "PatchFrame", "patch_frame"]


class PatchFrame:
    """The patch's planning frame: centroid and rows ``(a1, a2, a3)`` (see module doc)."""

    def __init__(self, centroid: FloatArray, axes: FloatArray) -> None:
        self.centroid = centroid
        self.axes = axes

    def coords(self, points: FloatArray) -> FloatArray:
        """(N, 3) points in B to (u, v, h) along (a1, a2, a3)."""
        out: FloatArray = (np.asarray(points, dtype=np.float64) - self.centroid) @ self.axes.T
        return out

    def point(self, u: float, v: float, h: float = 0.0) -> FloatArray:
        """Base-frame point at planning coordinates (u, v, h)."""
        out: FloatArray = self.centroid + np.array([u, v, h]) @ self.axes
        return out


def _unit(v: FloatArray) -> FloatArray:
    out: FloatArray = v / np.linalg.norm(v)
    return out


def patch_frame(surface: SkinSurface, axis: Literal["principal", "x", "y"]) -> PatchFrame:
    """Planning frame of a patch. Raises :class:`PlanningFailed` if the sweep axis is
    undefined (e.g. a base axis along the patch normal)."""
    a3 = surface.mean_normal
    centroid = surface.points.mean(axis=0)
    if axis == "principal":
        flat = surface.points - centroid
        flat = flat - np.outer(flat @ a3, a3)
        _, _, vt = np.linalg.svd(flat, full_matrices=False)
        a1 = vt[0]
    else:
        base = np.array([1.0, 0.0, 0.0]) if axis == "x" else np.array([0.0, 1.0, 0.0])
        a1 = base - a3 * float(base @ a3)
        if np.linalg.norm(a1) < 1e-3:
            raise PlanningFailed(f"base {axis} axis is along the patch normal")
    a1 = _unit(a1 - a3 * float(a1 @ a3))
    # Deterministic sign: towards +y_B (or +x_B when a1 is nearly along x).
    key = a1[1] if abs(a1[1]) > 1e-6 else a1[0]
    if key < 0:
        a1 = -a1
    a2 = np.cross(a3, a1)
    return PatchFrame(centroid, np.vstack([a1, a2, a3]))


def _positions(lo: float, hi: float, count: int | None, spacing: float) -> FloatArray:
    """Poses along a sweep over [lo, hi], ends included: ``count`` of them, or one every
    ``spacing`` centred on the interval."""
    if count is not None:
        if count == 1:
            return np.array([(lo + hi) / 2.0])
        return np.linspace(lo, hi, count)
    n = int(np.floor((hi - lo) / spacing + 1e-9)) + 1
    mid = (lo + hi) / 2.0
    out: FloatArray = mid + (np.arange(n, dtype=np.float64) - (n - 1) / 2.0) * spacing
    return out


def _sweep_lines(lo: float, hi: float, count: int | None, spacing: float) -> FloatArray:
    """Sweep-line offsets across [lo, hi]: the centres of ``count`` equal bands, or, without
    a count, as many lines ``spacing`` apart as it takes for their bands to cover the width
    (each line covers ±spacing/2), centred on the interval."""
    width = hi - lo
    n = count if count is not None else max(1, int(np.ceil(width / spacing - 1e-9)))
    pitch = width / n if count is not None else spacing
    mid = (lo + hi) / 2.0
    out: FloatArray = mid + (np.arange(n, dtype=np.float64) - (n - 1) / 2.0) * pitch
    return out


def _chord(hull_uv: FloatArray, v: float) -> tuple[float, float] | None:
    """(u_min, u_max) where the line ``v = const`` crosses the convex polygon ``hull_uv``
    (K, 2), or None if it misses."""
    a = hull_uv
    b = np.roll(hull_uv, -1, axis=0)
    us: list[float] = []
    for (ua, va), (ub, vb) in zip(a, b, strict=True):
        if (va - v) * (vb - v) <= 0.0:
            if abs(vb - va) < 1e-15:
                us += [float(ua), float(ub)]
            else:
                us.append(float(ua + (v - va) / (vb - va) * (ub - ua)))
    return (min(us), max(us)) if us else None


def _limit_tilt(n: FloatArray, a3: FloatArray, max_tilt: float) -> FloatArray:
    """``n`` rotated towards ``a3`` so that their angle is at most ``max_tilt``."""
    c = float(np.clip(n @ a3, -1.0, 1.0))
    if np.arccos(c) <= max_tilt:
        return n
    side = n - c * a3
    if np.linalg.norm(side) < 1e-12:
        return a3.copy()
    out: FloatArray = np.cos(max_tilt) * a3 + np.sin(max_tilt) * _unit(side)
    return out


class MultiSweepPlanner(ScanPlanner):
    """The ``multi-sweep`` scan planner (n sweeps × m poses, serpentine, normal-aligned)."""

    config: MultiSweepConfig

    def __init__(self, config: MultiSweepConfig, context: BuildContext) -> None:
        super().__init__(config, context)

    def plan(self, patch: SkinPatch) -> ScanPath:
        """Probe poses ``T_B^U`` over ``patch``; see the module docstring."""
        cfg = self.config
        try:
            surface = SkinSurface(patch, radius_m=cfg.smoothing_radius_m)
        except ValueError as exc:
            raise PlanningFailed(f"skin patch: {exc}") from None
        frame = patch_frame(surface, cfg.sweep_axis)
        uvh = frame.coords(surface.points)
        u, v = uvh[:, 0], uvh[:, 1]
        if float(u.max() - u.min()) - 2 * cfg.edge_margin_m < cfg.min_extent_m:
            raise PlanningFailed(f"patch is {1e3 * float(u.max() - u.min()):.1f} mm long along "
                                 f"the sweep; need {1e3 * cfg.min_extent_m:.1f} mm plus margins")
        try:
            hull = ConvexHull(uvh[:, :2])
        except QhullError:
            raise PlanningFailed("the patch is degenerate (its points lie on a line)") from None
        hull_uv = uvh[hull.vertices, :2]
        v_lo, v_hi = float(v.min()) + cfg.edge_margin_m, float(v.max()) - cfg.edge_margin_m
        if v_hi < v_lo:
            raise PlanningFailed("patch is narrower than twice the edge margin")
        lines = _sweep_lines(v_lo, v_hi, cfg.sweeps, cfg.sweep_spacing_m)
        ref = frame.axes[0] if cfg.image_plane == "across" else frame.axes[1]
        uv_basis = frame.axes[:2]
        a3 = frame.axes[2]
        h_top = float(uvh[:, 2].max()) + 0.05

        poses: list[FloatArray] = []
        sweep_ids: list[int] = []
        order: list[int] = []
        done = 0
        for v_i in lines:
            chord = _chord(hull_uv, float(v_i))
            if chord is None:
                continue
            u_lo, u_hi = chord[0] + cfg.edge_margin_m, chord[1] - cfg.edge_margin_m
            if u_hi < u_lo:
                u_lo = u_hi = (chord[0] + chord[1]) / 2.0
            us = _positions(u_lo, u_hi, cfg.poses_per_sweep, cfg.step_m)
            if cfg.serpentine and done % 2 == 1:
                us = us[::-1]
            origins = np.array([frame.point(uj, float(v_i), h_top) for uj in us])
            pts, nrms = surface.along(origins, -a3, uv_basis)
            for j, (p, n) in enumerate(zip(pts, nrms, strict=True)):
                z = -_limit_tilt(n, a3, cfg.max_tilt_rad)
                try:
                    R = tf.look_rotation(z, ref)
                except ValueError as exc:
                    raise PlanningFailed(f"orientation at sweep {done}, pose {j}: {exc}") from None
                poses.append(tf.make(R, p))
                sweep_ids.append(done)
                order.append(j)
            done += 1
        if not poses:
            raise PlanningFailed("no sweep line crosses the patch")
        self.context.log.info("multi-sweep: %d sweeps, %d poses over a %.0f × %.0f mm patch",
                              done, len(poses), 1e3 * float(u.max() - u.min()),
                              1e3 * float(v.max() - v.min()))
        return ScanPath(poses=np.array(poses), sweep=np.array(sweep_ids, dtype=np.int64),
                        index=np.array(order, dtype=np.int64))
