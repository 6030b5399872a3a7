"""Probe calibration (``T_E^U``) with a point target: the classic bead calibration.

The probe images small bright beads (two, at different depths, by default) from
``ProbeConfig.views`` poses, aimed at each bead in turn. Every pose keeps the
bead on the probe's image plane: it is a rotation of the probe *about the bead* (rocking in the
image plane, tilting out of it, spinning about the beam) with the bead placed at a different
lateral position in the image, the probe face on the skin above it (``contact``).

**Why the poses must vary in rotation.** A point seen in a plane gives two in-plane
coordinates per view; the bead lies on the plane only within the slice thickness. With the
bead always at the same image point, only ``T_E^U`` applied to that point is determined (as in
a pivot calibration), not the transform; translations of the probe alone do not change that.
Rotations about different axes, with the bead at different image positions, make the rotation
and the translation of ``T_E^U`` observable, but one more degeneracy stays: a tilt of the
image plane about its lateral axis and a shift along its normal leave every point at one
depth where it was, hence **beads at two depths** (a single bead would need views that see it
at very different depths, which a probe on the skin cannot give). The elevation
(out-of-plane) coordinate is not in the image at all: each view therefore **sweeps the
probe across the bead** along its elevation axis (``sweep_m``, ``sweep_steps``) and takes the
bead's elevation as the midpoint of where it appears and disappears (:func:`slice_centre`).
Frames are taken with the probe at rest (``dwell_s``), so the stream's latency does not
matter.

Each frame's bead pixel is the brightest compact blob near where the bead is expected (the
smoothed image's maximum in a window, then the intensity-weighted centroid of the pixels above
half its height over the local background: sub-pixel); it is lifted to the probe frame by the
nominal pixel mapping (:func:`autobiopsy.imaging.pixels_to_probe`). The bead positions in B and
``T_E^U`` are then solved jointly by least squares (``scipy.optimize.least_squares``) over
``T_B^E_k · T_E^U · q_k = p_bead`` for every view k. Residual: the RMS distance (mm) of the
lifted bead positions from their fitted point, with the nominal and with the calibrated
``T_E^U``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from autobiopsy import transforms as tf
from autobiopsy.calibration.apply import nominal_tool
from autobiopsy.calibration.model import CalibrationResult, Views
from autobiopsy.context import BuildContext
from autobiopsy.devices import Arm, UltrasoundSource
from autobiopsy.imaging import pixels_to_probe, probe_to_pixels
from autobiopsy.model import UltrasoundFrame
from autobiopsy.plugins.calibration.common import (
    FloatArray,
    from_vec,
    move_probe,
    need_views,
    rotation_deg,
    to_vec,
)
from autobiopsy.plugins.calibration.config import ProbeConfig
from autobiopsy.stages import Calibrator, Controller

if TYPE_CHECKING:
    from autobiopsy.engine.rig import Rig

__all__ = ["BeadView", "ProbeCalibrator", "find_bead", "outlier_views", "slice_centre",
           "solve_point_target"]


@dataclass(frozen=True)
class BeadView:
    """One usable view: the flange pose ``T_B_E`` (4, 4) of its reference frame, the bead
    in that frame's probe frame U, ``q_u`` (3,) metres (elevation from the sweep), which
    bead it is (``bead``, an index) and the view's number (``label``, for the log)."""

    T_B_E: FloatArray
    q_u: FloatArray
    bead: int = 0
    label: int = 0


def find_bead(frame: UltrasoundFrame, near_px: FloatArray | None, window_px: int,
              min_contrast: float) -> tuple[FloatArray, float] | str:
    """The bead in ``frame``: (sub-pixel (x, y), its height over the background in grey
    levels), or why not.

    Args:
        near_px: where the bead is expected (x, y), or None to search the whole image.
        window_px: half-size of the search window around ``near_px``.
        min_contrast: the smoothed peak must exceed this many times the image's median.
    """
    import cv2

    image = np.asarray(frame.image, dtype=np.float32)
    smooth = cv2.GaussianBlur(image, (0, 0), 1.5)
    H, W = image.shape
    x0, y0, x1, y1 = 0, 0, W, H
    if near_px is not None:
        cx, cy = (round(float(v)) for v in near_px)
        x0, y0 = max(0, cx - window_px), max(0, cy - window_px)
        x1, y1 = min(W, cx + window_px + 1), min(H, cy + window_px + 1)
        if x1 - x0 < 5 or y1 - y0 < 5:
            return "the expected bead position is outside the image"
    sub = smooth[y0:y1, x0:x1]
    iy, ix = np.unravel_index(int(np.argmax(sub)), sub.shape)
    peak = float(sub[iy, ix])
    median = float(np.median(smooth[smooth > 0])) if np.any(smooth > 0) else 0.0
    if peak <= min_contrast * max(median, 1.0):
        return f"no bead: peak {peak:.0f} <= {min_contrast:g} x median {median:.0f}"
    px, py = ix + x0, iy + y0
    r = 12
    ya, yb, xa, xb = max(0, py - r), min(H, py + r + 1), max(0, px - r), min(W, px + r + 1)
    patch = smooth[ya:yb, xa:xb]
    ring = np.concatenate([patch[0], patch[-1], patch[:, 0], patch[:, -1]])
    background = float(np.median(ring))
    height = peak - background
    weights = np.clip(patch - (background + 0.5 * height), 0.0, None)
    if height <= 0 or weights.sum() <= 0:
        return "no bead: flat peak"
    yy, xx = np.mgrid[ya:yb, xa:xb]
    centroid = np.array([float((xx * weights).sum() / weights.sum()),
                         float((yy * weights).sum() / weights.sum())])
    return centroid, height


def slice_centre(ys: FloatArray, heights: FloatArray) -> float | str:
    """Where the slice is centred on the bead (U y of the sweep, metres), or why the sweep
    does not show it.

    First the midpoint of the two elevations at which the bead's height crosses half its
    maximum (linear interpolation between frames): for a slice profile symmetric about the
    image plane the two edges are symmetric about the bead, whatever the profile's shape.
    Then, when at least two frames on each side of it lie on the profile's flanks (between
    40 % and 97 % of the maximum: neither in the noise nor clipped at white), the vertex of a
    parabola fitted to them: a point reflector's height in the log-compressed image is the
    log of the Gaussian elevation beam, a parabola in the elevation, and the fit uses every
    flank frame instead of the four around the two edges (less noise)."""
    h = np.asarray(heights, dtype=float)
    y = np.asarray(ys, dtype=float)
    if h.max() <= 0:
        return "bead not seen in the sweep"
    half = 0.5 * h.max()
    above = np.flatnonzero(h >= half)
    i, j = int(above[0]), int(above[-1])
    if i == 0 or j == len(h) - 1:
        return "the bead is still visible at an end of the sweep (widen sweep_m)"

    def cross(a: int, b: int) -> float:
        t = (half - h[a]) / (h[b] - h[a]) if h[b] != h[a] else 0.5
        return float(y[a] + t * (y[b] - y[a]))

    mid = 0.5 * (cross(i - 1, i) + cross(j + 1, j))
    flank = (h >= 0.4 * h.max()) & (h < 0.97 * h.max())
    if np.sum(flank & (y < mid)) >= 2 and np.sum(flank & (y > mid)) >= 2:
        c2, c1, _ = np.polyfit(y[flank] - mid, h[flank], 2)
        half_width = 0.5 * (cross(j + 1, j) - cross(i - 1, i))
        if c2 < 0 and abs(c1 / (2 * c2)) < 0.5 * half_width:
            return float(mid - c1 / (2 * c2))
    return mid


REFINE_PX = 10
"""Half-size (pixels) of the second search of a sweep's frames, around the bead's median
pixel over the frames that see it clearly (see :func:`_refine`)."""


def _refine(frames: list[tuple[FloatArray, FloatArray, float]], images: list[UltrasoundFrame],
            min_contrast: float) -> list[tuple[FloatArray, FloatArray, float]]:
    """A sweep's ``(T_B_E, pixel, height)`` per frame, searched again within
    :data:`REFINE_PX` of the median pixel of the frames whose bead is at least half the
    sweep's brightest: the probe moves along its elevation axis only, so the bead stays at
    one pixel, and a frame in which the first, wide search found something else (a brighter
    speckle or clutter blob while the slice is off the bead) then gets the bead's own,
    smaller height (or 0) instead of that blob's position and height."""
    heights = np.array([h for _, _, h in frames])
    if heights.max() <= 0:
        return frames
    strong = heights >= 0.5 * heights.max()
    anchor = np.median(np.array([px for (_, px, _), ok in zip(frames, strong, strict=True)
                                 if ok]), axis=0)
    out = []
    for (T_B_E, _, _), frame in zip(frames, images, strict=True):
        found = find_bead(frame, anchor, REFINE_PX, min_contrast)
        if isinstance(found, str) or np.max(np.abs(found[0] - anchor)) > REFINE_PX:
            out.append((T_B_E, anchor, 0.0))
        else:
            out.append((T_B_E, found[0], found[1]))
    return out


def _lifted(views: list[BeadView], T_E_U: FloatArray) -> FloatArray:
    return np.array([(v.T_B_E @ T_E_U)[:3, :3] @ v.q_u + (v.T_B_E @ T_E_U)[:3, 3]
                     for v in views])


def solve_point_target(views: list[BeadView], T_E_U0: FloatArray
                       ) -> tuple[FloatArray, FloatArray, float]:
    """``(T_E_U, bead positions (n, 3) in B, RMS residual in metres)`` by least squares from
    the initial ``T_E_U0``; every bead index in ``views`` is one unknown point."""
    from scipy.optimize import least_squares

    index = np.array([v.bead for v in views])
    ids = sorted(set(index.tolist()))
    which = np.searchsorted(ids, index)
    first = _lifted(views, T_E_U0)
    p0 = np.array([first[which == i].mean(axis=0) for i in range(len(ids))])

    def residual(x: FloatArray) -> FloatArray:
        beads = x[6:].reshape(-1, 3)
        return (_lifted(views, from_vec(x[:6])) - beads[which]).ravel()

    sol = least_squares(residual, np.concatenate([to_vec(T_E_U0), p0.ravel()]), method="lm",
                        x_scale=np.r_[np.full(3, 0.01), np.full(3 + p0.size, 0.001)])
    rms = float(np.sqrt(np.mean(np.sum(residual(sol.x).reshape(-1, 3) ** 2, axis=1))))
    return from_vec(sol.x[:6]), sol.x[6:].reshape(-1, 3), rms


OUTLIER_FACTOR = 3.0
OUTLIER_FLOOR_M = 0.0003


def _view_residuals(views: list[BeadView], T_E_U: FloatArray, beads: FloatArray) -> FloatArray:
    """Distance (m) of every view's lifted bead from its fitted bead position."""
    index = np.searchsorted(sorted({v.bead for v in views}), [v.bead for v in views])
    return np.asarray(np.linalg.norm(_lifted(views, T_E_U) - beads[index], axis=1))


def outlier_views(views: list[BeadView], T_E_U: FloatArray, beads: FloatArray) -> list[int]:
    """Indices of the views whose lifted bead lies more than :data:`OUTLIER_FACTOR` times
    the median view's distance (and more than :data:`OUTLIER_FLOOR_M`) from its fitted
    position: a view whose sweep went wrong (on the simulated rig, one view in 16 came out
    2 mm off and pulled ``T_E^U`` by 0.5 mm / 0.2 deg) is left out and the fit repeated."""
    r = _view_residuals(views, T_E_U, beads)
    limit = max(OUTLIER_FACTOR * float(np.median(r)), OUTLIER_FLOOR_M)
    return [int(k) for k in np.flatnonzero(r > limit)]


def _spread(views: list[BeadView], T_E_U: FloatArray) -> float:
    """RMS distance of the lifted bead positions from their bead's mean, metres."""
    pts = _lifted(views, T_E_U)
    index = np.array([v.bead for v in views])
    d2 = [np.sum((pts[index == i] - pts[index == i].mean(axis=0)) ** 2, axis=1)
          for i in sorted(set(index.tolist()))]
    return float(np.sqrt(np.mean(np.concatenate(d2))))


class ProbeCalibrator(Calibrator):
    """``T_E^U`` from a bead imaged from several poses (see the module docstring)."""

    measures = "probe"

    def __init__(self, config: ProbeConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self.config: ProbeConfig = config

    def rotations(self) -> list[tuple[float, float, float, float]]:
        """Per view: (tilt about U x, rock about U y, spin about U z) in radians and the
        bead's lateral position in the image (U x, metres). View k looks at bead
        ``k % len(beads_m)``."""
        t, lat = self.config.tilt_rad, self.config.lateral_m
        # ordered so that the first few already mix rocking, tilting and spinning: with 10
        # views (5 per bead) the rotation's standard deviation is 0.17 deg for 0.05 mm of
        # measurement noise, against 0.24 deg with the rockings and tiltings first
        base = [(0.0, 0.0, 0.0, 0.0), (0.0, t, 0.0, -lat), (t, 0.0, 0.0, 0.0),
                (0.0, 0.0, 0.5, lat), (-t / 2, t / 2, -0.3, lat), (0.0, -t, 0.0, lat),
                (-t, 0.0, 0.0, 0.0), (0.0, 0.0, -0.5, -lat), (t / 2, -t / 2, -0.3, -lat),
                (t / 2, t / 2, 0.3, 0.0), (-t / 2, -t / 2, 0.3, 0.0), (0.0, t / 2, 1.0, lat)]
        n = len(self.config.beads_m)
        return [base[(k // n) % len(base)] for k in range(self.config.views)]

    def view_pose(self, bead_b: FloatArray, view: tuple[float, float, float, float],
                  depth_m: float) -> FloatArray:
        """The probe pose ``T_B_U`` (4, 4) of one view: pointing down (U x = B x) then
        rotated about the bead (``depth_m`` below the skin), the bead at (lateral, 0, depth)
        in U."""
        a, b, c, lateral = view
        R0 = np.diag([1.0, -1.0, -1.0])  # z down, x along B x
        R = R0 @ tf.rotz(c) @ tf.rotx(a) @ tf.roty(b)
        depth = depth_m / max(np.cos(a) * np.cos(b), 0.5)
        return tf.make(R, bead_b - R @ np.array([lateral, 0.0, depth]))

    def _view(self, arm: Arm, ultrasound: UltrasoundSource, controller: Controller,
              T_B_U: FloatArray, tool_T_E_U: FloatArray, log: logging.Logger, k: int
              ) -> BeadView | str:
        """View ``k`` from the probe pose ``T_B_U``: a sweep across the bead; when the bead
        is still visible at one end (the probe slid sideways on the skin: a tilted probe
        pressing under impedance control moves along the surface), a second sweep centred
        where the first one saw it."""
        found = self._sweep(arm, ultrasound, controller, T_B_U, tool_T_E_U, log, k)
        if isinstance(found, tuple):
            log.info("probe view %d: sweep again, %.1f mm along U y", k, found[0] * 1e3)
            found = self._sweep(arm, ultrasound, controller,
                                T_B_U @ tf.translation([0.0, found[0], 0.0]), tool_T_E_U,
                                log, k, retry=False)
        return found if not isinstance(found, tuple) else found[1]

    def _sweep(self, arm: Arm, ultrasound: UltrasoundSource, controller: Controller,
               T_B_U: FloatArray, tool_T_E_U: FloatArray, log: logging.Logger, k: int,
               retry: bool = True) -> BeadView | str | tuple[float, str]:
        """Sweep the probe across the bead along U y at view ``k``: the view, why not, or
        (with ``retry``) ``(shift along U y, why)`` for a sweep that should be moved."""
        cfg = self.config
        n = cfg.sweep_steps
        shifts = np.linspace(-cfg.sweep_m, cfg.sweep_m, n)
        frames: list[tuple[FloatArray, FloatArray, float]] = []  # (T_B_E, pixel, height)
        images: list[UltrasoundFrame] = []
        for j, s in enumerate(shifts):
            target = T_B_U @ tf.translation([0.0, float(s), 0.0])
            why = move_probe(controller, arm, target, True, log, f"view {k} shift {j}")
            if why is not None:
                return why
            if cfg.dwell_s > 0:  # at rest, so that the frame's latency does not matter
                controller.hold(arm, cfg.dwell_s)
            T_B_E = np.asarray(arm.state().flange_pose.matrix, dtype=float)
            frame = ultrasound.frame()
            images.append(frame)
            T_U_bead = tf.inverse(T_B_E @ tool_T_E_U)
            expected = probe_to_pixels(tf.apply(T_U_bead, self._bead[None, :]),
                                       frame.spacing_mm, frame.origin_px)[0]
            found = find_bead(frame, expected, cfg.window_px, cfg.min_contrast)
            if isinstance(found, str):
                frames.append((T_B_E, expected, 0.0))
            else:
                frames.append((T_B_E, found[0], found[1]))
        frames = _refine(frames, images, cfg.min_contrast)
        heights = np.array([h for _, _, h in frames])
        # every frame's elevation, in the U of the sweep's middle frame (nominal tool)
        T_ref = frames[n // 2][0] @ tool_T_E_U
        ys = np.array([(tf.inverse(T_ref) @ T_B_E @ tool_T_E_U)[1, 3] for T_B_E, _, _ in frames])
        centre = slice_centre(ys, heights)
        log.debug("probe view %d sweep: elevations %s mm, heights %s", k,
                  np.round(ys * 1e3, 2).tolist(), np.round(heights).tolist())
        if isinstance(centre, str):
            seen_at = ys[heights >= 0.5 * heights.max()] if heights.max() > 0 else ys[:0]
            if retry and len(seen_at) and (heights[0] > 0 or heights[-1] > 0):
                # where the seen part of the sweep is, relative to the commanded centre
                shift = float(np.mean(seen_at)) - float(ys[n // 2])
                return (2.0 * shift, f"view {k}: {centre}")
            return f"view {k}: {centre}"
        seen = heights >= 0.5 * heights.max()
        spacing, origin = self._frame_geometry
        # the bead's in-plane position: the mean over the frames that see it (the probe moved
        # along U y only), each frame's pixel lifted and expressed in the middle frame's U
        # weighted by the bead's height (the frames nearest the slice centre are the least
        # disturbed by the speckle around the bead)
        qs, ws = [], []
        for (T_B_E, pixel, h), ok in zip(frames, seen, strict=True):
            if ok:
                q_j = pixels_to_probe(pixel[None, :], spacing, origin)
                qs.append(tf.apply(tf.inverse(T_ref) @ T_B_E @ tool_T_E_U, q_j)[0])
                ws.append(h)
        q = np.average(qs, axis=0, weights=ws)
        q[1] = centre
        log.info("probe view %d: bead at (%.1f, %.2f, %.1f) mm in U (%d frames)", k,
                 *(q * 1e3), len(qs))
        return BeadView(T_B_E=frames[n // 2][0], q_u=q, bead=self._bead_index, label=k)

    def calibrate(self, rig: Rig, log: logging.Logger) -> CalibrationResult:
        """Image the bead from every view, solve, and report (see the module docstring)."""
        cfg = self.config
        arm: Arm = rig.one("arm")
        ultrasound: UltrasoundSource = rig.one("ultrasound")
        controller: Controller = rig.one("controller")
        tool_T_E_U = np.asarray(arm.tool.T_E_U.matrix, dtype=float)
        probe = ultrasound.frame()
        self._frame_geometry = (probe.spacing_mm, probe.origin_px)
        views: list[BeadView] = []
        reasons: list[str] = []
        for k, view in enumerate(self.rotations()):
            self._bead_index = k % len(cfg.beads_m)
            self._bead = np.asarray(cfg.beads_m[self._bead_index], dtype=float)
            pose = self.view_pose(self._bead, view, cfg.depths_m[self._bead_index])
            found = self._view(arm, ultrasound, controller, pose, tool_T_E_U, log, k)
            if isinstance(found, str):
                log.warning("probe calibration: %s", found)
                reasons.append(found)
                continue
            views.append(found)
        try:
            controller.release(arm)
        finally:
            arm.stop()
        need_views("probe", len(views), cfg.min_views, reasons)
        T_E_U_nom = np.asarray(nominal_tool(arm).T_E_U.matrix, dtype=float)
        T_E_U, bead, rms = solve_point_target(views, T_E_U_nom)
        for _ in range(3):  # a gross outlier hides the smaller ones in the first fit
            outliers = outlier_views(views, T_E_U, bead)
            if not outliers:
                break
            residuals = _view_residuals(views, T_E_U, bead)
            for k in outliers:
                why = (f"view {views[k].label}: an outlier ({residuals[k] * 1e3:.2f} mm from "
                       "its bead after the fit)")
                log.warning("probe calibration: %s", why)
                reasons.append(why)
            views = [v for k, v in enumerate(views) if k not in outliers]
            need_views("probe", len(views), cfg.min_views, reasons)
            T_E_U, bead, rms = solve_point_target(views, T_E_U_nom)
        return CalibrationResult(
            kind="probe", method="probe", T_E_U=T_E_U,
            residual_before={"bead_rms_mm": _spread(views, T_E_U_nom) * 1e3},
            residual_after={"bead_rms_mm": rms * 1e3},
            views=Views(used=len(views), rejected=len(reasons), reasons=reasons),
            extra={"change_mm": float(np.linalg.norm(T_E_U[:3, 3] - T_E_U_nom[:3, 3]) * 1e3),
                   "change_deg": rotation_deg(T_E_U, T_E_U_nom),
                   "beads_b_m": [float(v) for v in bead.ravel()]})
