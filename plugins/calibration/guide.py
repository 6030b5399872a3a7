"""Needle-guide calibration (paper, Sec. II-E): sweep the guide angle, find the needle's entry
pixel in each ultrasound frame, and fit the angle-to-pixel relation by linear regression.

**Pixel convention** (:mod:`autobiopsy.imaging`): pixel (x, y) is column x, row y; the probe
frame U has x lateral along the columns and z along the beam, ``x_U = (x − ox)·Sx``,
``z_U = (y − oy)·Sy`` (``origin_px`` = (ox, oy) = (256, 0): row 0 is the plane of the probe
face's centre). The guide turns in the image plane about ``needle_guide.pivot_u``; at guide
angle θ the needle leaves the pivot along ``(sin θ, 0, cos θ)``.

**Entry pixel**: the column ``x_e`` at which the needle's line crosses row ``y = oy`` (the face
plane ``z_U = 0``, where the needle enters the skin under the probe), found from the needle
segmented in the image and extrapolated to that row where the image does not cover it (the
convex sector starts below the face at the guide's side). With the nominal geometry
``x_e(θ) = ox + (p_x + (−p_z)·tan θ)/Sx`` (pivot ``p`` in mm): over the paper's 30–40° sweep
about 1.3 px per degree with the default guide.

**Fit**: ``x_e = slope · θ + intercept`` (θ the commanded angle) by least squares over the
sweep, stored as :class:`~autobiopsy.calibration.model.GuideFit`; the paper's form
``θ[°] = β0 · pixel + β1`` is kept in ``extra`` (``beta0_deg_per_px``, ``beta1_deg``). The
systematic guide offset (true − commanded) is the mean of ``θ_seen − θ_commanded`` over the
sweep, ``θ_seen`` the angle the nominal geometry gives the measured entry pixel
(``atan((x_U(x_e) − p_x)/(−p_z))``); the planner's angle is then commanded as ``θ − offset``.

The paper publishes β0 = 0.03682, β1 = 47.3703 (its image convention, not stated): they do not
map onto its own 30–40° sweep here (θ = 30° would need pixel −472), so they are quoted, never
used as defaults: every rig is fitted.

Needle segmentation (:func:`find_needle_line`): in a corridor around the line the commanded
angle predicts, pixels brighter than midway between the corridor's median and its 99.5th
percentile; a RANSAC line through them (direction within ``max_angle_error_rad`` of the
prediction: speckle and echo blobs are not lines); then an intensity-weighted principal-axis
fit to the pixels within a few pixels of it, twice.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, model_validator

from autobiopsy.calibration.model import CalibrationResult, GuideFit, Views
from autobiopsy.context import BuildContext
from autobiopsy.devices import takes_wait
from autobiopsy.errors import CalibrationError
from autobiopsy.model import Config, Pose
from autobiopsy.stages import Calibrator
from autobiopsy.tool import NeedleGuideGeometry

FloatArray = NDArray[np.float64]

__all__ = [
    "PAPER_BETA0",
    "PAPER_BETA1",
    "BentNeedles",
    "GuideCalibrator",
    "GuideConfig",
    "GuideSweepFit",
    "NeedleLine",
    "bent_needle_angles",
    "entry_pixel",
    "find_needle_line",
    "fit_guide",
    "nominal_entry_px",
]

PAPER_BETA0 = 0.03682
"""The paper's published slope, degrees per pixel (its own convention; quoted, not used)."""
PAPER_BETA1 = 47.3703
"""The paper's published intercept, degrees (quoted, not used)."""


class GuideConfig(Config):
    """Parameters of the guide calibration (metres, radians; the sweep in degrees as the paper).

    Attributes:
        probe_point_m: where the probe's face centre is put (B), pointing straight down
            (``-z`` of B), in a water bath, agar or the phantom's agar block: the needle must
            be in a uniform, weakly echoic medium at each angle, and the face coupled on the
            guide's side. Default: flat skin 5 mm deep in the default mannequin, beside its
            targets; ``profiles/sim-calibration.yaml`` puts it in its water bath instead, the
            face 10 mm under the surface (a convex face's edges sit 8 mm above its centre).
        medium: what the face is put into: ``tissue`` (skin, agar: the controller presses
            the probe on it, ``move_to(contact=True)``) or ``water`` (a bath: nothing to
            press on, so the probe is moved there as a free-space target,
            ``contact=False``; the water couples the face).
        yaw_rad: the probe's turn about the vertical (its x axis from base x).
        start_deg, stop_deg, step_deg: the sweep (paper: 30° to 40° in 1° steps).
        insertion_depth_m: how far the needle is inserted at each angle, from the pivot (short:
            a long needle bends, which tilts the fitted line).
        min_views: fewest angles with a needle found for a result.
        corridor_px: half-width of the search corridor around the predicted needle line.
        fit_length_px: length of needle, from where it is first seen, fitted by a line.
        max_angle_error_rad: largest difference between the predicted and the found needle
            direction.
        min_pixels: fewest bright needle pixels for a frame to count.
        surface_depth_m: how deep the probe face sits below the surface of the medium the
            needle enters (water, agar, skin), where its bend begins; the needle's angle is
            taken there (:func:`bent_needle_angles`). Default: the 5 mm of ``probe_point_m``.
        window_px: half-width across the needle within which its centre is taken
            (:func:`find_needle_line`); None: 5 px in tissue, 8 px in water. In water the
            needle's echo is brighter (no tissue loss before it, the TGC set for tissue:
            3.5 dB per cm of depth) and, log-compressed, wider: on ``sim-calibration``'s
            rig its mean profile falls to half its height 9–12 px from its peak (6–9 px in
            the slab frames of ``test_guide.py``); with 5 px the centroid sat on its flat
            top, the RANSAC line's tilt stayed and single frames were off by up to 1°. 8 px
            gave the smallest offset error of 5, 7, 8, 10, 12 and 16 px on 6 seeds
            (docs/calibration.md).
        fit_bend: fit the sweep's needle bend and take each needle's angle where it enters
            (:func:`bent_needle_angles`), instead of the straight fits' directions (right in
            water only). Off by default: without speckle it recovers the offset within 0.25°
            (rendered slab frames and the simulated rig), but in tissue the speckle under the
            needle moves the centre line found by ~0.1-0.5 px, the same way in every frame of
            a sweep (the needles share the tissue near the entry), so one sweep's bend is off
            by ~0.27 /m SD and its offset by ~0.7° SD on the rig: worse than the straight
            fits (docs/calibration.md).
    """

    probe_point_m: tuple[float, float, float] = (0.64, 0.063, 0.186)
    medium: Literal["tissue", "water"] = "tissue"
    yaw_rad: float = 0.0
    start_deg: float = Field(default=30.0, ge=0.0, le=89.0)
    stop_deg: float = Field(default=40.0, ge=0.0, le=89.0)
    step_deg: float = Field(default=1.0, gt=0.0, le=30.0)
    insertion_depth_m: float = Field(default=0.05, gt=0.0, le=0.1)
    min_views: int = Field(default=6, ge=3, le=200)
    corridor_px: float = Field(default=30.0, gt=2.0, le=200.0)
    fit_length_px: float = Field(default=120.0, gt=10.0, le=1000.0)
    max_angle_error_rad: float = Field(default=0.06, gt=0.0, le=0.5)
    min_pixels: int = Field(default=40, ge=5)
    surface_depth_m: float = Field(default=0.005, ge=0.0, le=0.05)
    fit_bend: bool = False
    window_px: float | None = Field(default=None, gt=1.0, le=30.0)

    def centre_window_px(self) -> float:
        """``window_px``, else 5 px in tissue and 8 px in water (see ``window_px``)."""
        if self.window_px is not None:
            return float(self.window_px)
        return 8.0 if self.medium == "water" else 5.0

    @model_validator(mode="after")
    def _sweep(self) -> GuideConfig:
        if self.stop_deg < self.start_deg:
            raise ValueError("stop_deg must not be below start_deg")
        return self

    def angles_rad(self) -> list[float]:
        """The sweep's commanded angles, radians."""
        n = math.floor((self.stop_deg - self.start_deg) / self.step_deg + 1e-9) + 1
        return [math.radians(self.start_deg + k * self.step_deg) for k in range(n)]


@dataclass(frozen=True)
class NeedleLine:
    """A needle found in an image (pixels): its centre line as a curve in the frame of a line
    through ``point`` along ``direction``: at distance ``t`` along it, the needle is
    ``a + b·t + c·t²`` pixels across (towards ``(-direction[1], direction[0])``).

    Attributes:
        point: (2,) origin of the line frame (x, y); direction: (2,) unit direction, +y.
        coefficients: (a, b, c) of the across-offset; t_range: the (first, last) t seen.
        samples: how many centre-line samples were fitted; rms_px: their RMS residual.
        centre_px: (N, 2) the centre-line samples themselves (x, y pixels, from the entry
            side), for :func:`bent_needle_angles`; empty if not kept.
    """

    point: FloatArray
    direction: FloatArray
    coefficients: tuple[float, float, float]
    t_range: tuple[float, float]
    samples: int
    rms_px: float
    centre_px: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))

    def angle_rad(self, spacing_mm: Sequence[float] = (0.2, 0.2)) -> float:
        """The needle's in-plane angle from the beam axis z_U towards +x_U, radians (the
        guide's convention), from the straight fit's direction and the pixel spacing."""
        sx, sy = (float(v) for v in spacing_mm)
        return math.atan2(float(self.direction[0]) * sx, float(self.direction[1]) * sy)

    def at(self, t: float | FloatArray) -> FloatArray:
        """Pixel(s) (…, 2) of the centre line at distance(s) ``t`` along the line frame."""
        t = np.asarray(t, dtype=float)
        a, b, c = self.coefficients
        n = np.array([-self.direction[1], self.direction[0]])
        out: FloatArray = (self.point + t[..., None] * self.direction
                           + (a + b * t + c * t * t)[..., None] * n)
        return out


def _pivot_px(guide: NeedleGuideGeometry, spacing_mm: Sequence[float],
              origin_px: Sequence[float]) -> FloatArray:
    sx, sy = (float(v) / 1000.0 for v in spacing_mm)
    p = np.asarray(guide.pivot_u, dtype=float)
    return np.array([p[0] / sx + float(origin_px[0]), p[2] / sy + float(origin_px[1])])


def _direction_px(angle_rad: float, spacing_mm: Sequence[float]) -> FloatArray:
    sx, sy = (float(v) for v in spacing_mm)
    d = np.array([math.sin(angle_rad) / sx, math.cos(angle_rad) / sy])
    out: FloatArray = d / np.linalg.norm(d)
    return out


def nominal_entry_px(guide: NeedleGuideGeometry, angle_rad: float | FloatArray,
                     spacing_mm: Sequence[float] = (0.2, 0.2),
                     origin_px: Sequence[float] = (256.0, 0.0)) -> FloatArray:
    """The entry pixel column (see the module docstring) the nominal geometry predicts for a
    needle at ``angle_rad`` (scalar or array)."""
    p = np.asarray(guide.pivot_u, dtype=float)
    sx, sy = (float(v) / 1000.0 for v in spacing_mm)
    z_face = (0.0 - float(origin_px[1])) * sy  # z_U of the entry row (0 by default)
    x_u = p[0] + (z_face - p[2]) * np.tan(np.asarray(angle_rad, dtype=float))
    out: FloatArray = np.asarray(x_u / sx + float(origin_px[0]), dtype=float)
    return out


def seen_angle_rad(guide: NeedleGuideGeometry, entry_px: float | FloatArray,
                   spacing_mm: Sequence[float] = (0.2, 0.2),
                   origin_px: Sequence[float] = (256.0, 0.0)) -> FloatArray:
    """The guide angle the nominal geometry gives an entry pixel column (inverse of
    :func:`nominal_entry_px`), radians."""
    p = np.asarray(guide.pivot_u, dtype=float)
    sx, sy = (float(v) / 1000.0 for v in spacing_mm)
    z_face = (0.0 - float(origin_px[1])) * sy
    x_u = (np.asarray(entry_px, dtype=float) - float(origin_px[0])) * sx
    out: FloatArray = np.arctan2(x_u - p[0], z_face - p[2])
    return out


def _line_kernel(direction: FloatArray, length_px: int) -> NDArray[np.float32]:
    """A normalised line of ``length_px`` pixels along ``direction``, for averaging along it."""
    import cv2

    k = np.zeros((length_px, length_px), np.float32)
    c = (length_px - 1) / 2.0
    half = (length_px - 1) / 2.0
    p0 = (round(c - half * direction[0]), round(c - half * direction[1]))
    p1 = (round(c + half * direction[0]), round(c + half * direction[1]))
    cv2.line(k, p0, p1, 1.0, 1, lineType=cv2.LINE_AA)
    out: NDArray[np.float32] = k / k.sum()
    return out


def find_needle_line(image: NDArray[Any], predicted_point: FloatArray,
                     predicted_direction: FloatArray, *, corridor_px: float = 30.0,
                     max_angle_error_rad: float = 0.06, min_pixels: int = 40,
                     fit_length_px: float = 120.0, min_contrast: float = 55.0,
                     max_along_px: float | None = None, trim_px: float = 15.0,
                     window_px: float = 5.0, seed: int = 0) -> NeedleLine | None:
    """The needle's centre line in ``image`` (H, W), searched within ``corridor_px`` of the
    line through ``predicted_point`` along ``predicted_direction`` (pixels, direction towards
    +y) and, with ``max_along_px``, no further along it than that (the inserted needle's
    length); None when no needle of at least ``min_pixels`` bright pixels is found.

    Steps: the image averaged along the predicted direction over 21 px (speckle averages out,
    a needle does not); in the corridor, the pixels brighter than midway between its median
    and its 99.9th percentile (which must exceed the median by ``min_contrast`` grey levels:
    averaged speckle alone reaches ~35, a needle ~85); a RANSAC line through them (direction within
    ``max_angle_error_rad`` of the prediction), kept over its longest run without gaps of 10
    px; across it, every pixel along, the centroid of the averaged brightness above the
    median within ``window_px`` (5 px; :attr:`GuideConfig.window_px`); a straight line fitted
    to the ``fit_length_px`` of them nearest the entry (a needle bends in tissue, c·s² from
    where it enters: the shallow part is the straightest). A window narrower than the echo
    sits on its flat top, where the centroid hardly moves off the RANSAC line, whose tilt
    then stays in the result.
    """
    import cv2

    img = np.asarray(image, dtype=np.float32)
    h, w = img.shape
    d0 = np.asarray(predicted_direction, dtype=float)
    d0 = d0 / np.linalg.norm(d0)
    n0 = np.array([-d0[1], d0[0]])
    yy, xx = np.mgrid[0:h, 0:w]
    rel_x, rel_y = xx - predicted_point[0], yy - predicted_point[1]
    across = rel_x * n0[0] + rel_y * n0[1]
    along = rel_x * d0[0] + rel_y * d0[1]
    corridor = (np.abs(across) <= corridor_px) & (along > 0) & (img > 0)
    if max_along_px is not None:  # no further than the needle's tip (and a margin)
        corridor &= along <= max_along_px
    # normalised: pixels outside the imaged sector (0) do not darken the needle's ends
    kernel = _line_kernel(d0, 21)
    inside = (img > 0).astype(np.float32)
    cover = cv2.filter2D(inside, -1, kernel, borderType=cv2.BORDER_CONSTANT)
    smooth = cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_CONSTANT)
    smooth = np.where(cover > 0.5, smooth / np.maximum(cover, 1e-6), 0.0).astype(np.float32)
    vals = smooth[corridor]
    if vals.size < min_pixels:
        return None
    background = float(np.median(vals))
    top = float(np.percentile(vals, 99.9))
    if top < background + min_contrast:  # no needle: speckle alone, averaged along a line
        return None
    bright = corridor & (smooth >= 0.5 * (background + top))
    pts = np.column_stack([xx[bright], yy[bright]]).astype(float)
    if len(pts) < min_pixels:
        return None
    rng = np.random.default_rng(seed)
    best: tuple[int, FloatArray, FloatArray] | None = None
    cos_max = math.cos(max_angle_error_rad)
    for _ in range(300):
        i, j = rng.choice(len(pts), size=2, replace=False)
        v = pts[j] - pts[i]
        norm = float(np.linalg.norm(v))
        if norm < 10.0:
            continue
        v = v / norm
        if v[1] < 0:
            v = -v
        if float(v @ d0) < cos_max:
            continue
        nv = np.array([-v[1], v[0]])
        count = int(np.count_nonzero(np.abs((pts - pts[i]) @ nv) <= 2.0))
        if best is None or count > best[0]:
            best = (count, pts[i], v)
    if best is None or best[0] < min_pixels:
        return None
    _, point, direction = best
    nv = np.array([-direction[1], direction[0]])
    t_in = np.sort((pts - point)[np.abs((pts - point) @ nv) <= 2.0] @ direction)
    runs = np.split(t_in, np.flatnonzero(np.diff(t_in) > 10.0) + 1)
    run = max(runs, key=len)
    if len(run) < min_pixels:
        return None
    t = np.arange(float(run[0]), float(run[-1]) + 0.5, 1.0)
    offs = np.arange(-window_px, window_px + 0.01, 0.5)
    rms, samples = 0.0, 0
    for _ in range(4):  # re-centre the window on the found line until it settles
        nv = np.array([-direction[1], direction[0]])
        sample = (point[None, None, :] + t[:, None, None] * direction
                  + offs[None, :, None] * nv).astype(np.float32)
        prof = cv2.remap(smooth, sample[..., 0], sample[..., 1], cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0.0).astype(float)
        wgt = np.clip(prof - background, 0.0, None)
        ok = wgt.max(axis=1) >= 0.3 * (top - background)
        if ok.sum() < 10:
            return None
        u = (wgt[ok] * offs).sum(axis=1) / wgt[ok].sum(axis=1)
        tt = t[ok]
        t_seen = tt  # the whole needle seen, for the bend below
        near = tt <= tt[0] + fit_length_px
        u, tt = u[near], tt[near]
        keep = np.ones(len(tt), bool)
        coef = np.zeros(2)
        resid = np.zeros(len(tt))
        for _ in range(2):
            coef = np.polyfit(tt[keep], u[keep], 1)
            resid = u - np.polyval(coef, tt)
            keep = np.abs(resid) <= max(1.0, 3.0 * float(np.std(resid[keep])))
        rms, samples = float(np.sqrt(np.mean(resid[keep] ** 2))), int(keep.sum())
        slope, shift = float(coef[0]), float(coef[1])
        point = point + shift * nv
        direction = direction + slope * nv
        direction = direction / np.linalg.norm(direction)
        t = t[(t >= tt[0] - 5.0) & (t <= tt[-1] + 5.0)] if len(tt) > 10 else t
        if abs(shift) < 0.01 and abs(slope) < 1e-4:
            break
    # The bend: the centre line found again with the window following a quadratic in the
    # settled line's frame (a window centred on the straight line pulls each centroid towards
    # its middle and shrinks a bend to about half), refitted until it settles. Each pass takes
    # back only part of the bend still missing: 4 passes left 25-35 % of it (speckle-free frames,
    # tests/calibration/test_guide.py), 12 leave 5-20 % (30: the same).
    nv = np.array([-direction[1], direction[0]])
    quad = np.zeros(3)
    tq, uq = tt[keep], np.zeros(int(keep.sum()))
    tt = t_seen[(t_seen >= t_seen[0] + trim_px) & (t_seen <= t_seen[-1] - trim_px)]
    if len(tt) < 20:
        tt = t_seen
    for _ in range(12):
        base = np.polyval(quad, tt)
        sample = (point[None, None, :] + tt[:, None, None] * direction
                  + (base[:, None] + offs[None, :])[..., None] * nv).astype(np.float32)
        prof = cv2.remap(smooth, sample[..., 0], sample[..., 1], cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0.0).astype(float)
        wgt = np.clip(prof - background, 0.0, None)
        good = (wgt.max(axis=1) >= 0.3 * (top - background)) & (wgt.sum(axis=1) > 0)
        if good.sum() < 10:
            break
        u_c = base[good] + (wgt[good] * offs).sum(axis=1) / wgt[good].sum(axis=1)
        t_c = tt[good]
        sel = np.ones(len(t_c), bool)
        new = quad
        for _ in range(2):
            new = np.polyfit(t_c[sel], u_c[sel], 2)
            res_c = u_c - np.polyval(new, t_c)
            sel = np.abs(res_c) <= max(1.0, 3.0 * float(np.std(res_c[sel])))
        tq, uq = t_c[sel], u_c[sel]
        change = float(np.max(np.abs(np.polyval(new, tt) - np.polyval(quad, tt))))
        quad = new
        if change < 0.01:
            break
    c2, c1, c0 = (float(v) for v in quad)
    centre = point + tq[:, None] * direction + uq[:, None] * nv
    t_range = (float(t_seen[0]), float(t_seen[-1]))
    return NeedleLine(point=np.asarray(point, dtype=float),
                      direction=np.asarray(direction, dtype=float), coefficients=(c0, c1, c2),
                      t_range=t_range, samples=samples, rms_px=rms,
                      centre_px=np.asarray(centre, dtype=float))


def entry_pixel(line: NeedleLine, origin_px: Sequence[float] = (256.0, 0.0)) -> float:
    """The column at which the needle's straight fit, extended beyond where it is seen,
    crosses the entry row ``y = origin_px[1]`` (see the module docstring)."""
    row = float(origin_px[1])
    if abs(float(line.direction[1])) < 1e-6:
        raise CalibrationError("the needle runs along the image rows; no entry pixel")
    t = (row - float(line.point[1])) / float(line.direction[1])
    return float(line.point[0] + t * line.direction[0])


@dataclass(frozen=True)
class BentNeedles:
    """The result of :func:`bent_needle_angles`.

    Attributes:
        angles_rad: (K,) each needle's in-plane angle (guide convention: from z_U towards
            +x_U) at the entry row, radians: the tangent of its bent centre line there.
        entry_px: (K,) the column where each bent centre line crosses the entry row.
        curvature_per_m: the fitted in-plane bend ``u = C·t²`` shared by the sweep, 1/m
            (C = the needle's deflection coefficient times the cosine of its bend's
            direction out of the image plane).
        rms_px: RMS residual of the pooled fit, pixels.
    """

    angles_rad: FloatArray
    entry_px: FloatArray
    curvature_per_m: float
    rms_px: float


def bent_needle_angles(lines: Sequence[NeedleLine], spacing_mm: Sequence[float] = (0.2, 0.2),
                       origin_px: Sequence[float] = (256.0, 0.0),
                       surface_depth_m: float = 0.0) -> BentNeedles:
    """The needles' directions where they enter, with the sweep's bend fitted out.

    A needle bends in tissue by ``c·s²`` from where it enters (``s`` along it): a straight
    line fitted to the part an image shows, which begins a few millimetres below the skin,
    tilts by about ``c·(2 s0 + L)`` (0.5° for the default 0.3 /m over 24 mm), the bend's
    slope, not the guide's angle. The bend is the same at every angle of one sweep (the same
    needle in the same medium), so each frame's centre line (``NeedleLine.centre_px``, in
    millimetres of U) is fitted as ``u = a_k + b_k·t + C·t²`` with ``t`` measured along the
    frame's straight fit from where it crosses the entry row (``y = origin_px[1]``, the face
    plane) and ``C`` shared by every frame. The needle's angle where it enters the medium,
    ``surface_depth_m`` above the face plane (how deep the face sits in the water, agar or
    tissue; 0: the skin under a probe pressed on it), is the straight fit's turned by
    ``atan(b_k + 2·C·t_s)``, ``t_s`` the (negative) distance along the needle from the face
    plane up to that surface. The ends of each centre line are left out of it
    (:func:`find_needle_line`'s ``trim_px``): where the needle appears and where it ends the
    averaged image shifts the centre by ~0.1 px, as much as a bend's curvature shows.

    Raises:
        CalibrationError: a line without centre-line samples, or fewer than 2 lines.
    """
    if len(lines) < 2:
        raise CalibrationError("guide calibration: the bend fit needs 2 needles or more")
    sx, sy = (float(v) for v in spacing_mm)
    ox, oy = (float(v) for v in origin_px)
    rows_t, rows_u, frames, frames_info = [], [], [], []
    for k, line in enumerate(lines):
        c = np.asarray(line.centre_px, dtype=float)
        if len(c) < 10:
            raise CalibrationError(f"guide calibration: needle {k} has no centre line kept")
        pts = np.column_stack([(c[:, 0] - ox) * sx, (c[:, 1] - oy) * sy])  # (x_U, z_U) mm
        phi = line.angle_rad(spacing_mm)
        d = np.array([math.sin(phi), math.cos(phi)])
        n = np.array([math.cos(phi), -math.sin(phi)])  # +u turns the needle towards +angle
        # the straight fit's crossing of the entry row (z_U = 0)
        p0 = np.array([(float(line.point[0]) - ox) * sx, (float(line.point[1]) - oy) * sy])
        origin = p0 - (p0[1] / d[1]) * d
        rel = pts - origin
        rows_t.append(rel @ d)
        rows_u.append(rel @ n)
        frames.append(np.full(len(c), k))
        frames_info.append((phi, origin, n))
    t, u, f = np.concatenate(rows_t), np.concatenate(rows_u), np.concatenate(frames)
    K = len(lines)
    A = np.zeros((len(t), 2 * K + 1))
    A[np.arange(len(t)), f] = 1.0
    A[np.arange(len(t)), K + f] = t
    A[:, 2 * K] = t * t
    sol, *_ = np.linalg.lstsq(A, u, rcond=None)
    resid = u - A @ sol
    angles, entries = np.zeros(K), np.zeros(K)
    for k, (phi, origin, n) in enumerate(frames_info):
        t_s = -float(surface_depth_m) * 1e3 / math.cos(phi)  # mm along the needle, < 0
        angles[k] = phi + math.atan(float(sol[K + k]) + 2.0 * float(sol[2 * K]) * t_s)
        entry = origin + float(sol[k]) * n
        entries[k] = entry[0] / sx + ox
    rms_mm = float(np.sqrt(np.mean(resid ** 2)))
    return BentNeedles(angles_rad=angles, entry_px=entries,
                       curvature_per_m=1e3 * float(sol[2 * K]), rms_px=rms_mm / min(sx, sy))


@dataclass(frozen=True)
class GuideSweepFit:
    """The result of :func:`fit_guide`.

    Attributes:
        slope_px_per_rad, intercept_px: ``entry_px = slope · θ + intercept`` (θ commanded).
        beta0_deg_per_px, beta1_deg: the paper's form ``θ[°] = β0 · entry_px + β1``.
        offset_rad: systematic guide offset, true − commanded.
        rms_fit_px: RMS residual of the linear fit, pixels.
        rms_before_deg, rms_after_deg: RMS of ``θ_seen − θ_commanded`` before and after
            removing the offset, degrees.
        rms_before_px, rms_after_px: RMS of the measured entry pixel against the nominal
            prediction at the commanded angle, before and after adding the offset, pixels.
    """

    slope_px_per_rad: float
    intercept_px: float
    beta0_deg_per_px: float
    beta1_deg: float
    offset_rad: float
    rms_fit_px: float
    rms_before_deg: float
    rms_after_deg: float
    rms_before_px: float
    rms_after_px: float


def fit_guide(angles_rad: Sequence[float], entry_px: Sequence[float],
              guide: NeedleGuideGeometry, spacing_mm: Sequence[float] = (0.2, 0.2),
              origin_px: Sequence[float] = (256.0, 0.0), min_views: int = 3,
              line_angles_rad: Sequence[float] | None = None) -> GuideSweepFit:
    """Fit the commanded angles (rad) against the measured entry pixels (see the module
    docstring). The offset is the mean of ``θ_seen − θ_commanded`` with ``θ_seen`` the
    measured needle directions ``line_angles_rad`` when given (:attr:`NeedleLine.angle_rad`),
    else the angles the nominal geometry gives the entry pixels.

    Raises:
        CalibrationError: fewer than ``min_views`` (at least 3) angles, or all the same.
    """
    a = np.asarray(angles_rad, dtype=float)
    x = np.asarray(entry_px, dtype=float)
    need = max(3, int(min_views))
    if len(a) < need or len(a) != len(x):
        raise CalibrationError(f"guide calibration: {len(a)} usable angle(s) with a needle "
                               f"found; {need} needed")
    if float(np.ptp(a)) < 1e-6:
        raise CalibrationError("guide calibration: every view has the same guide angle")
    slope, intercept = np.polyfit(a, x, 1)
    beta0, beta1 = np.polyfit(x, np.rad2deg(a), 1)
    resid_fit = x - (slope * a + intercept)
    seen = (seen_angle_rad(guide, x, spacing_mm, origin_px) if line_angles_rad is None
            else np.asarray(line_angles_rad, dtype=float))
    if len(seen) != len(a):
        raise CalibrationError("guide calibration: one needle direction per angle needed")
    diff = seen - a
    offset = float(np.mean(diff))
    pred_before = nominal_entry_px(guide, a, spacing_mm, origin_px)
    pred_after = nominal_entry_px(guide, a + offset, spacing_mm, origin_px)
    rms = lambda v: float(np.sqrt(np.mean(np.square(v))))  # noqa: E731
    return GuideSweepFit(
        slope_px_per_rad=float(slope), intercept_px=float(intercept),
        beta0_deg_per_px=float(beta0), beta1_deg=float(beta1), offset_rad=offset,
        rms_fit_px=rms(resid_fit), rms_before_deg=rms(np.rad2deg(diff)),
        rms_after_deg=rms(np.rad2deg(diff - offset)), rms_before_px=rms(x - pred_before),
        rms_after_px=rms(x - pred_after))


class GuideCalibrator(Calibrator):
    """``calibration: guide``: the paper's guide sweep on the rig (see the module docstring).

    The controller puts the probe at ``probe_point_m`` (in contact in tissue, as a free-space
    target in water: ``GuideConfig.medium``); at each angle of the sweep
    the guide turns (needle out), the needle goes in by ``insertion_depth_m``, one frame is
    taken, the needle comes out. The guide is homed first if it is not.
    """

    measures = "guide"
    config: GuideConfig

    def __init__(self, config: GuideConfig, context: BuildContext) -> None:
        super().__init__(config, context)

    def probe_pose(self) -> Pose:
        """The probe pose of the sweep (B): face centre at ``probe_point_m``, beam down."""
        c, s = math.cos(self.config.yaw_rad), math.sin(self.config.yaw_rad)
        R = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])  # x turned by yaw, z down
        return Pose.from_rt(R, self.config.probe_point_m, parent="B", child="U")

    def calibrate(self, rig: Any, log: logging.Logger) -> CalibrationResult:
        """Sweep, find the needle in every frame, fit (see the class docstring).

        Raises:
            CalibrationError: fewer than ``min_views`` angles with a needle found.
        """
        cfg = self.config
        arm, ctl = rig.one("arm"), rig.one("controller")
        us, needle = rig.one("ultrasound"), rig.one("needle_driver")
        guide = arm.tool.needle_guide
        motion = ctl.move_to(arm, self.probe_pose(), contact=cfg.medium == "tissue")
        if motion.skipped or not motion.reached:
            raise CalibrationError(
                f"guide calibration: the probe did not reach the sweep pose "
                f"({motion.note or 'not reached'}: {1e3 * motion.position_error_m:.1f} mm "
                f"away, {motion.force_n:.1f} N)")
        hold = {"wait": lambda dt: ctl.hold(arm, dt)} if takes_wait(needle.insert) else {}
        if not needle.state().homed:
            needle.home()
        angles: list[float] = []
        entries: list[float] = []
        seen: list[float] = []
        lines: list[NeedleLine] = []
        reasons: list[str] = []
        try:
            for k, angle in enumerate(cfg.angles_rad()):
                needle.set_angle(angle, **hold)
                needle.insert(cfg.insertion_depth_m, **hold)
                frame = us.frame()
                needle.retract(**hold)
                line = find_needle_line(
                    frame.image, _pivot_px(guide, frame.spacing_mm, frame.origin_px),
                    _direction_px(angle, frame.spacing_mm), corridor_px=cfg.corridor_px,
                    max_angle_error_rad=cfg.max_angle_error_rad, min_pixels=cfg.min_pixels,
                    fit_length_px=cfg.fit_length_px,
                    max_along_px=1e3 * cfg.insertion_depth_m / min(frame.spacing_mm) + 20.0,
                    window_px=cfg.centre_window_px(), seed=k)
                if line is None:
                    reasons.append(f"view {k} ({math.degrees(angle):.1f}°): no needle found")
                    continue
                angles.append(angle)
                lines.append(line)
                entries.append(entry_pixel(line, frame.origin_px))
                seen.append(line.angle_rad(frame.spacing_mm))
                log.info("guide: %.1f° -> entry pixel %.2f, needle at %.2f° (%d samples, "
                         "rms %.2f px)", math.degrees(angle), entries[-1],
                         math.degrees(seen[-1]), line.samples, line.rms_px)
        finally:
            needle.retract(**hold)
            arm.stop()
        if len(angles) < cfg.min_views:
            raise CalibrationError(f"guide calibration: {len(angles)} of "
                                   f"{len(cfg.angles_rad())} angles with a needle found; "
                                   f"{cfg.min_views} needed ({'; '.join(reasons)})")
        spacing, origin = frame.spacing_mm, frame.origin_px
        bend: dict[str, float] = {}
        if cfg.fit_bend:  # the needle's angles where it enters, its bend fitted out
            bent = bent_needle_angles(lines, spacing, origin, cfg.surface_depth_m)
            log.info("guide: in-plane bend %.3f /m; straight fits' mean angle %.3f° -> "
                     "%.3f° where the needle enters", bent.curvature_per_m,
                     math.degrees(float(np.mean(seen))),
                     math.degrees(float(np.mean(bent.angles_rad))))
            seen, entries = [float(v) for v in bent.angles_rad], [float(v)
                                                                  for v in bent.entry_px]
            bend = {"bend_per_m": bent.curvature_per_m, "bend_fit_rms_px": bent.rms_px}
        fit = fit_guide(angles, entries, guide, spacing, origin, cfg.min_views,
                        line_angles_rad=seen)
        log.info("guide: offset %.3f°, fit rms %.2f px", math.degrees(fit.offset_rad),
                 fit.rms_fit_px)
        return CalibrationResult(
            kind="guide", method="guide",
            guide=GuideFit(slope_px_per_rad=fit.slope_px_per_rad,
                           intercept_px=fit.intercept_px, offset_rad=fit.offset_rad),
            residual_before={"rms_deg": fit.rms_before_deg, "rms_px": fit.rms_before_px},
            residual_after={"rms_deg": fit.rms_after_deg, "rms_px": fit.rms_after_px},
            views=Views(used=len(angles), rejected=len(reasons), reasons=reasons),
            extra={"beta0_deg_per_px": fit.beta0_deg_per_px, "beta1_deg": fit.beta1_deg,
                   "fit_rms_px": fit.rms_fit_px, "angles_deg": [math.degrees(a) for a in angles],
                   "entry_px": entries, **bend})


def make_guide_calibrator(config: GuideConfig, context: BuildContext) -> GuideCalibrator:
    """Factory of ``calibration: guide``."""
    return GuideCalibrator(config, context)
