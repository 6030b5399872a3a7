"""``us-needle`` evaluator (the lab's method; reads no ground truth): the needle segmented in the
ultrasound frames taken at the insertion pose, lifted to 3-D and fitted with a line by PCA; the
targeting error is the distance from the planned target (the lesion centroid the plan aimed at)
to that line (paper, Sec. III: the needle pixels in the saved US images, a PCA line fit and the
target's distance to it).

Segmentation, per frame (no clicks, no ground truth), in image pixels:

1. The expected needle line: the plan's skin entry point and target, mapped into the frame
   through its stamped probe pose (``T_B^U``) and :func:`autobiopsy.imaging.probe_to_pixels`.
2. Ridge filters oriented along that line: kernels that average ``ridge_length_m`` along
   the line and are a Mexican hat (negative second derivative of a Gaussian of SD
   ``ridge_sigma_m`` × 1, 2, …) across it, so a bright line about as wide as the needle's
   echo responds and flat speckle, broad bright lesions and edges across the line do not.
3. Candidates: pixels of the corridor (within ``corridor_m`` of the expected line, from
   ``margin_m`` before the entry to ``overshoot_m`` beyond the target, inside the image
   sector) whose response at some scale exceeds ``threshold_mad`` robust SDs (1.4826 · MAD)
   above the median over the whole image sector at that scale.
4. RANSAC (seeded, so reproducible) for the line with most candidates within ``inlier_m``,
   its direction within ``max_angle_rad`` of the expected one.
5. Along that line, the stretch where the image is brighter than on both sides
   (``side_m`` away) by at least half its typical contrast, with no gap over ``max_gap_m``;
   the centreline along it is the sub-pixel peak of the image smoothed across the line. The
   needle is *visible* in the frame when that centreline is at least ``min_length_m`` long
   and straight (RMS off a straight line at most ``max_wiggle_m``).

The run's pixels of every frame where the needle is visible are lifted to the base frame
(:func:`autobiopsy.imaging.pixels_to_base`) and a line is fitted to all of them by PCA (their
mean and first principal direction). Not visible in any frame: a result with
``needle_visible=False`` and no error, not an exception. ``hit``: the error is at most the
lesion's radius estimate (half the mean of the cluster's extent).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import map_coordinates

from autobiopsy.errors import EvaluationFailed
from autobiopsy.imaging import pixels_to_base, probe_to_pixels
from autobiopsy.model import Insertion, Lesion, TargetingResult, UltrasoundFrame
from autobiopsy.plugins.evaluation.config import UsNeedleConfig
from autobiopsy.stages import Evaluator

__all__ = ["NeedleSegment", "UsNeedleConfig", "UsNeedleEvaluator", "fit_line_pca",
           "segment_needle"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class NeedleSegment:
    """The line found in one frame: its centreline pixels (K, 2) (x, y), its length and the
    RMS distance of the centreline from a straight line (metres; 0 with no pixels)."""

    pixels_xy: FloatArray
    length_m: float
    wiggle_m: float = 0.0

    def visible(self, config: UsNeedleConfig) -> bool:
        """Whether this is the needle: long enough and straight."""
        return self.length_m >= config.min_length_m and self.wiggle_m <= config.max_wiggle_m


def _ridge_kernel(direction: FloatArray, sigma_px: float, length_px: float) -> NDArray[np.float32]:
    """Zero-sum 2-D kernel: a box of ``length_px`` along unit ``direction`` (pixels) times a
    Mexican hat of SD ``sigma_px`` across it."""
    half = int(np.ceil(max(length_px / 2.0, 3.0 * sigma_px))) + 1
    dy, dx = np.mgrid[-half:half + 1, -half:half + 1].astype(np.float64)
    u = dx * direction[0] + dy * direction[1]
    v = -dx * direction[1] + dy * direction[0]
    q = (v / sigma_px) ** 2
    k = (1.0 - q) * np.exp(-0.5 * q) * (np.abs(u) <= length_px / 2.0)
    band = np.abs(u) <= length_px / 2.0
    k[band] -= k[band].mean()  # a flat image gives no response
    k /= np.abs(k).sum()
    return k.astype(np.float32)


def _longest_run(t: FloatArray, max_gap: float) -> NDArray[np.bool_]:
    """Mask of the points whose sorted coordinates ``t`` form the longest chain with no gap
    above ``max_gap``."""
    order = np.argsort(t)
    ts = t[order]
    breaks = np.flatnonzero(np.diff(ts) > max_gap)
    starts = np.r_[0, breaks + 1]
    ends = np.r_[breaks, len(ts) - 1]
    k = int(np.argmax(ts[ends] - ts[starts]))
    mask = np.zeros(len(t), dtype=bool)
    mask[order[starts[k]:ends[k] + 1]] = True
    return mask


def segment_needle(image: NDArray[np.uint8], entry_px: FloatArray, target_px: FloatArray,
                   spacing_mm: tuple[float, float], config: UsNeedleConfig,
                   seed: int = 0) -> NeedleSegment:
    """Find the needle in one B-mode ``image`` near the expected line from ``entry_px`` to
    ``target_px`` (pixels (x, y); see the module docstring, steps 2–5).

    Args:
        image: (H, W) uint8 B-mode frame.
        entry_px, target_px: the expected line's skin entry and target, pixels.
        spacing_mm: (Sx, Sy) pixel size, millimetres (the filter sizes are in metres).
        config: the evaluator's parameters.
        seed: seeds RANSAC.

    Returns:
        The centreline of the line found, its length and straightness (an empty segment
        when no line is found; :meth:`NeedleSegment.visible` says whether it is the needle).
    """
    empty = NeedleSegment(np.zeros((0, 2)), 0.0)
    px_m = 1e-3 * float(np.mean(spacing_mm))
    sx, sy = (1e-3 * float(v) for v in spacing_mm)
    entry = np.asarray(entry_px, dtype=np.float64)
    target = np.asarray(target_px, dtype=np.float64)
    # Work in isotropic metres-per-pixel units for directions and distances.
    scale = np.array([sx, sy])
    d_m = (target - entry) * scale
    span = float(np.linalg.norm(d_m))
    if span < 1e-6:
        return empty
    d_m /= span
    d_px = d_m / scale
    d_px /= np.linalg.norm(d_px)
    img = image.astype(np.float32)
    h, w = image.shape
    ys, xs = np.mgrid[0:h, 0:w]
    rel = (np.stack([xs, ys], axis=-1) - entry) * scale  # metres from the entry
    along = rel @ d_m
    across = rel @ np.array([-d_m[1], d_m[0]])
    sector = image > 0
    corridor = ((np.abs(across) <= config.corridor_m) & (along >= -config.margin_m)
                & (along <= span + config.overshoot_m) & sector)
    if corridor.sum() < 10:
        return empty
    # The needle's echo is thin or broad by its angle to the beam (the lateral PSF is wider
    # than the axial one): one ridge scale per width, each as robust z-scores over the image
    # sector (the needle is a small part of it; in the corridor it can be most of the bright
    # response and would inflate the spread).
    zscore = np.full(image.shape, -np.inf, dtype=np.float32)
    for k in range(config.ridge_scales):
        response = cv2.filter2D(img, cv2.CV_32F,
                                _ridge_kernel(d_px, (2 ** k) * config.ridge_sigma_m / px_m,
                                              config.ridge_length_m / px_m),
                                borderType=cv2.BORDER_REFLECT)
        r = response[sector]
        med = float(np.median(r))
        mad = max(float(np.median(np.abs(r - med))) * 1.4826, 1e-6)
        z = np.where(response > 0, (response - med) / mad, -np.inf)
        zscore = np.maximum(zscore, z.astype(np.float32))
    cand = corridor & (zscore > config.threshold_mad)
    pts = np.column_stack([xs[cand], ys[cand]]).astype(np.float64) * scale  # metres
    if len(pts) < 2:
        return empty
    rng = np.random.default_rng(seed)
    cos_min = float(np.cos(config.max_angle_rad))
    best: NDArray[np.bool_] | None = None
    best_count = 0
    for _ in range(config.ransac_iterations):
        i, j = rng.choice(len(pts), size=2, replace=False)
        v = pts[j] - pts[i]
        n = float(np.linalg.norm(v))
        if n < 2 * config.inlier_m or abs(float(v @ d_m)) / n < cos_min:
            continue
        v /= n
        dist = np.abs((pts - pts[i]) @ np.array([-v[1], v[0]]))
        inl = dist <= config.inlier_m
        c = int(inl.sum())
        if c > best_count:
            best, best_count = inl, c
    if best is None or best_count < 2:
        return empty
    # Refine the line on the inliers (PCA), take the inliers of the refined line.
    q = pts[best]
    centre = q.mean(axis=0)
    v = np.linalg.svd(q - centre, full_matrices=False)[2][0]
    inl = np.abs((pts - centre) @ np.array([-v[1], v[0]])) <= config.inlier_m
    if float(v @ d_m) < 0:
        v = -v
    normal = np.array([-v[1], v[0]])
    t_inl = (pts[inl] - centre) @ v
    if len(t_inl) < 2:
        return empty
    # 5. Where along the fitted line the needle is: the image smoothed to the needle's width,
    #    its brightest value within ±inlier_m across the line at each step along it, minus
    #    the brighter of the image's values beside the line (``side_m`` away on either side:
    #    a local background, so brighter tissue along the way or the edge of a brighter
    #    region is not taken for the needle), above half the inliers' median contrast; the
    #    longest stretch with no gap over max_gap_m. This finds the tip, which the ridge
    #    filter's length blurs.
    sigma_px = config.ridge_sigma_m / px_m
    smooth = cv2.GaussianBlur(img, (0, 0), sigma_px)
    step = px_m

    def sample(ts: FloatArray, offs: FloatArray) -> FloatArray:
        grid = (centre + ts[:, None, None] * v + offs[None, :, None] * normal) / scale
        return np.asarray(map_coordinates(smooth, [grid[..., 1], grid[..., 0]], order=1,
                                          mode="constant", cval=0.0))

    t_lo = float((entry * scale - centre) @ v) - config.margin_m
    t_hi = float((target * scale - centre) @ v) + config.overshoot_m
    ts = np.arange(t_lo, t_hi + step / 2, step)
    across = np.arange(-config.inlier_m, config.inlier_m + step / 2, step / 2)
    sides = np.array([-config.side_m, config.side_m])
    # Brighter than both sides: a line, not the edge of a brighter region.
    contrast = sample(ts, across).max(axis=1) - sample(ts, sides).max(axis=1)
    on_run = (ts >= t_inl.min()) & (ts <= t_inl.max())
    typical = float(np.median(contrast[on_run])) if on_run.any() else 0.0
    if typical <= 0:
        return empty
    bright = ts[contrast > 0.5 * typical]
    if len(bright) < 2:
        return empty
    run = _longest_run(bright, config.max_gap_m)
    t0, t1 = float(bright[run].min()), float(bright[run].max())
    #    The centreline along that stretch: the sub-pixel peak of the smoothed image across
    #    the line (the thresholded ridge pixels are biased by the needle's shadow).
    ts = np.arange(t0, t1 + step / 2, step)
    offs = np.arange(-2 * config.inlier_m, 2 * config.inlier_m + step / 8, step / 4)
    prof = sample(ts, offs)
    k = np.clip(np.argmax(prof, axis=1), 1, len(offs) - 2)
    rows = np.arange(len(ts))
    y0, y1, y2 = prof[rows, k - 1], prof[rows, k], prof[rows, k + 1]
    den = y0 - 2 * y1 + y2
    frac = np.where(den < 0, 0.5 * (y0 - y2) / np.where(den < 0, den, -1.0), 0.0)
    peak = offs[k] + np.clip(frac, -1, 1) * (offs[1] - offs[0])
    line_px = (centre + ts[:, None] * v + peak[:, None] * normal) / scale
    resid = peak - np.polyval(np.polyfit(ts, peak, 1), ts) if len(ts) > 2 else peak * 0.0
    return NeedleSegment(line_px, t1 - t0, float(np.sqrt(np.mean(resid ** 2))))


def fit_line_pca(points: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Line through points (N, 3): their mean and unit first principal direction."""
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    centre = P.mean(axis=0)
    axis = np.linalg.svd(P - centre, full_matrices=False)[2][0]
    return centre, axis / np.linalg.norm(axis)


class UsNeedleEvaluator(Evaluator):
    """The needle segmented in the insertion frames, a PCA line, the target's distance to it
    (see the module docstring). Reads no ground truth."""

    config: UsNeedleConfig

    def evaluate(self, insertion: Insertion, lesion: Lesion,
                 frames: list[UltrasoundFrame]) -> TargetingResult:
        """Distance from ``insertion.plan.target`` to the needle line seen in ``frames``.

        Returns:
            A measured result (``needle_visible`` True), or, when the needle is visible in
            none of the frames, ``needle_visible`` False with no error.

        Raises:
            EvaluationFailed: a frame carries no probe pose (it cannot be lifted to 3-D).
        """
        plan = insertion.plan
        target = np.asarray(plan.target, dtype=np.float64)
        entry = np.asarray(plan.insertion_point, dtype=np.float64)
        cloud: list[FloatArray] = []
        lengths: list[float] = []
        for k, frame in enumerate(frames):
            if frame.probe_pose is None:
                raise EvaluationFailed(f"frame {frame.index} has no probe pose")
            ends_u = frame.probe_pose.inverse().apply(np.vstack([entry, target]))
            ends_px = probe_to_pixels(ends_u, frame.spacing_mm, frame.origin_px)
            seg = segment_needle(frame.image, ends_px[0], ends_px[1], frame.spacing_mm,
                                 self.config, seed=self.context.seed + k)
            lengths.append(seg.length_m if seg.wiggle_m <= self.config.max_wiggle_m else 0.0)
            if seg.visible(self.config):
                cloud.append(pixels_to_base(frame, seg.pixels_xy))
        radius = float(np.mean(lesion.extent)) / 2.0
        if not cloud:
            longest = max(lengths, default=0.0)
            return TargetingResult(
                lesion_label=lesion.label, error_m=None, tip_error_m=None, needle_axis=None,
                needle_point=None, target_true=target, hit=False, method="us-pca",
                needle_visible=False,
                note=(f"needle not visible in {len(frames)} frame(s): longest straight line "
                      f"{longest * 1e3:.1f} mm < {self.config.min_length_m * 1e3:.1f} mm"))
        points = np.concatenate(cloud, axis=0)
        centre, axis = fit_line_pca(points)
        if float(axis @ (target - entry)) < 0:
            axis = -axis  # from the entry towards the target
        error = float(np.linalg.norm(np.cross(target - centre, axis)))
        tip = centre + float(np.max((points - centre) @ axis)) * axis
        return TargetingResult(
            lesion_label=lesion.label, error_m=error,
            tip_error_m=float(np.linalg.norm(tip - target)), needle_axis=axis,
            needle_point=centre, target_true=target, hit=error <= radius, method="us-pca",
            needle_visible=True,
            note=f"{len(cloud)}/{len(frames)} frame(s), {len(points)} needle pixels")
