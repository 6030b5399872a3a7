"""The circle pipeline shared by the ``hough`` and ``cht-cir`` detectors.

Pipeline per frame (Section II-D of the paper):

1. **Valid region**: pixels of value 0 connected to the image border are outside the imaged
   sector (or under scan lines whose footprint lost contact); they never count as signal.
2. **Denoising**: area downsampling by ``downsample`` (speckle averaging, and a 4x cheaper
   Hough), invalid pixels filled with the mean of the valid ones (so the sector border is not
   an edge), then a Gaussian blur of ``blur_sigma_px``.
3. **Polarity**: for hypoechoic (dark) lesions the signal is the inverted image, so "inside
   brighter than outside" always means "lesion-like".
4. **Circle Hough Transform**: ``cv2.HoughCircles`` on the denoised signal.
5. **Radial profiles** of every candidate (:mod:`.rings`), by default on the denoised signal
   itself (``profile_domain: smoothed``), or on the unblurred downsampled image as grey levels
   (``db``) or as echo power (``power``: grey levels mapped back through the log compression,
   the maximum-likelihood echo level under fully developed speckle). Means are compared in dB,
   with the sign flipped in hypoechoic mode.
6. **Target pixels**: every frame pixel inside an accepted circle whose lightly denoised
   signal (``fine_sigma_px``) exceeds the threshold ``I0`` (Section II-D) — these are lifted
   to 3-D later.

The ``hough`` detector returns every Hough circle (the comparison baseline); ``cht-cir``
(:mod:`.cht_cir`) adds the circular-intensity rejection test.

Units: lengths are set in millimetres (``*_mm``) and converted per frame through its
``spacing_mm`` (:mod:`.scale`); the denoising σ is, by default, a multiple of the speckle size
measured in the frame (``blur_speckles``). Each length also has a ``*_px`` override in pixels
of the full-resolution frame (None: from the millimetres). Intensities are grey levels of the
8-bit log-compressed image, and ``dynamic_range_db`` converts grey levels to dB.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from autobiopsy.errors import DetectionFailed
from autobiopsy.model import Detection, UltrasoundFrame
from autobiopsy.plugins.detection.config import HoughConfig
from autobiopsy.plugins.detection.rings import RadialProfile, radial_profile
from autobiopsy.plugins.detection.scale import MIN_SPECKLE_DB, PixelScale, speckle_size_px
from autobiopsy.stages import LesionDetector

SCORE_HALF_DB = 3.0
"""Lesion contrast (dB) at which a detection's score is 0.5 (score = c / (c + 3 dB))."""


@dataclass
class Prepared:
    """One frame after denoising, at the working resolution.

    Attributes:
        signal: (h, w) uint8 denoised signal (inverted for hypoechoic polarity).
        level: (h, w) level per working pixel the profiles average: the denoised grey levels
            before the polarity flip (``domain == "smoothed"``), unblurred grey levels
            (``"db"``) or unblurred echo power, grey g ↦ 10^(g·DR/2550) (``"power"``).
        valid: (h, w) bool, pixels inside the imaged sector.
        scale: working-to-frame pixel factor (``downsample``).
        frame_shape: (H, W) of the frame.
        sign: +1 hyperechoic, −1 hypoechoic (multiplies dB differences).
        db_per_grey: dB per grey level (``dynamic_range_db / 255``).
        domain: what :attr:`level` holds.
        filled: (h, w) uint8 downsampled image with invalid pixels filled, before the blur.
        fine: lightly denoised ``filled`` (grey levels), made on first use by
            :func:`fine_image`.
        px: the configuration's lengths in this frame's pixels.
    """

    signal: NDArray[np.uint8]
    level: NDArray[np.generic]
    valid: NDArray[np.bool_]
    scale: int
    frame_shape: tuple[int, int]
    sign: float = 1.0
    db_per_grey: float = 50.0 / 255.0
    domain: str = "db"
    filled: NDArray[np.uint8] | None = None
    fine: NDArray[np.uint8] | None = None
    px: PixelScale | None = None

    @property
    def lengths(self) -> PixelScale:
        """:attr:`px`, which :func:`prepare` always sets."""
        if self.px is None:
            raise RuntimeError("Prepared without pixel lengths")
        return self.px

    def db(self, level: float | NDArray[np.floating]) -> NDArray[np.float64]:
        """Signed dB of profile means of :attr:`level` (NaN stays NaN)."""
        p = np.asarray(level, dtype=np.float64)
        if self.domain != "power":
            return self.sign * self.db_per_grey * p
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.sign * 10.0 * np.log10(np.maximum(p, 1e-30))

    def to_frame(self, x: float, y: float) -> tuple[float, float]:
        """Working-resolution pixel (x, y) to frame pixel coordinates."""
        off = (self.scale - 1) / 2.0
        return x * self.scale + off, y * self.scale + off

    def to_work(self, x: float, y: float) -> tuple[float, float]:
        """Frame pixel (x, y) to working-resolution pixel coordinates."""
        off = (self.scale - 1) / 2.0
        return (x - off) / self.scale, (y - off) / self.scale


@dataclass(frozen=True)
class Candidate:
    """A Hough circle with its radial profile, in working-resolution pixels."""

    x: float
    y: float
    r: float
    profile: RadialProfile


def _check_frame(frame: UltrasoundFrame) -> NDArray[np.uint8]:
    if not isinstance(frame, UltrasoundFrame):
        raise DetectionFailed(f"expected an UltrasoundFrame, got {type(frame).__name__}")
    img = frame.image
    if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim != 2:
        got = (f"{img.dtype} array of shape {img.shape}" if isinstance(img, np.ndarray)
               else type(img).__name__)
        raise DetectionFailed(f"expected a 2-D uint8 B-mode image, got {got}")
    if min(img.shape) < 16:
        raise DetectionFailed(f"image {img.shape} is too small (at least 16 x 16)")
    return img


_SECTORS: dict[tuple[int, int], tuple[NDArray[np.bool_], NDArray[np.bool_]]] = {}
"""The last zero mask and valid region per image shape (:func:`valid_region`)."""


def valid_region(image: NDArray[np.uint8]) -> NDArray[np.bool_]:
    """Pixels carrying signal: everything but the zero-valued regions touching the border
    (read-only).

    A stream's imaged sector does not change from frame to frame, so the region of the last
    zero mask seen at this image shape is kept and reused when the frame's zero mask is the
    same (the region depends on nothing else): the check costs a comparison, the flood fill
    runs only when the geometry (or the zero pixels) change."""
    zero = image == 0
    if not zero.any():
        return np.ones(image.shape, dtype=bool)
    key = (int(image.shape[0]), int(image.shape[1]))
    last = _SECTORS.get(key)
    if last is not None and np.array_equal(last[0], zero):
        return last[1]
    # One flood fill from a zero-valued frame around the image reaches exactly the zero
    # regions that touch the border (4-connected).
    h, w = image.shape
    canvas = np.zeros((h + 2, w + 2), np.uint8)
    canvas[1:-1, 1:-1] = ~zero  # 1 where there is signal, 0 where the image is 0
    mask = np.zeros((h + 4, w + 4), np.uint8)
    cv2.floodFill(canvas, mask, (0, 0), 2, 0, 0, 4)
    valid = np.asarray(canvas[1:-1, 1:-1] != 2)
    zero.setflags(write=False)
    valid.setflags(write=False)
    if len(_SECTORS) >= 8:  # bounded: streams have one shape, tests a few
        _SECTORS.clear()
    _SECTORS[key] = (zero, valid)
    return valid


def smooth(image: NDArray[np.uint8], sigma_px: float) -> NDArray[np.uint8]:
    """Gaussian blur of σ ``sigma_px``; wide blurs run on a coarser copy (area-downsampled by
    powers of two while σ stays ≥ 2 px there) and are upsampled bilinearly, which is several
    times cheaper than a wide kernel and indistinguishable after the blur."""
    if sigma_px <= 0:
        return image
    h, w = image.shape
    f = 1
    while sigma_px / (2 * f) >= 2.0 and min(h, w) // (2 * f) >= 32:
        f *= 2
    if f == 1:
        return np.asarray(cv2.GaussianBlur(image, (0, 0), sigmaX=sigma_px, sigmaY=sigma_px),
                          np.uint8)
    tiny = cv2.resize(image, (w // f, h // f), interpolation=cv2.INTER_AREA)
    # The area filter already smoothed with variance (f² − 1) / 12 (input pixels²).
    sig = float(np.sqrt(max(sigma_px**2 - (f * f - 1) / 12.0, 0.25))) / f
    tiny = cv2.GaussianBlur(tiny, (0, 0), sigmaX=sig, sigmaY=sig)
    return np.asarray(cv2.resize(tiny, (w, h), interpolation=cv2.INTER_LINEAR), np.uint8)


@lru_cache(maxsize=16)
def _power_lut(dynamic_range_db: float) -> NDArray[np.float32]:
    return np.power(10.0, np.arange(256) * (dynamic_range_db / 2550.0)).astype(np.float32)


def pixel_scale(cfg: HoughConfig, image: NDArray[np.uint8], valid: NDArray[np.bool_] | None,
                spacing_mm: tuple[float, float] = (0.2, 0.2)) -> PixelScale:
    """``cfg``'s lengths in pixels of a frame of ``spacing_mm`` (mm per pixel; square pixels
    are assumed, their geometric mean is used). The denoising σ comes from the speckle of
    ``image`` measured over ``valid`` (full resolution; None: every non-zero pixel) unless
    ``blur_sigma_px`` is set or ``blur_speckles`` is None."""
    mm = float(np.sqrt(spacing_mm[0] * spacing_mm[1]))

    def length(px: float | None, value_mm: float) -> float:
        return float(px) if px is not None else value_mm / mm

    s = cfg.downsample or int(min(max(round(cfg.work_spacing_mm / mm), 1), 4))
    speckle = float("nan")
    if cfg.blur_sigma_px is not None:
        blur = float(cfg.blur_sigma_px)
    else:
        blur = cfg.blur_sigma_mm / mm
        if cfg.blur_speckles is not None:
            size = speckle_size_px(image, valid,
                                   min_std_grey=MIN_SPECKLE_DB * 255.0 / cfg.dynamic_range_db)
            if size is not None:
                speckle = float(np.sqrt(size[0] * size[1]))
                lo, hi = cfg.blur_sigma_range_mm
                blur = float(np.clip(cfg.blur_speckles * speckle, lo / mm, hi / mm))
    lo_r = length(cfg.min_radius_px, cfg.min_radius_mm)
    hi_r = length(cfg.max_radius_px, cfg.max_radius_mm)
    if hi_r <= lo_r:
        raise DetectionFailed(f"radius range {lo_r:.1f}–{hi_r:.1f} px is empty at "
                              f"{mm:g} mm/pixel")
    if cfg.hough_factor is not None:
        hf = float(cfg.hough_factor)
    elif cfg.hough_spacing_mm is not None:
        hf = float(min(max(cfg.hough_spacing_mm / (s * mm), 1.0), 4.0))
    else:
        hf = 1.0
    return PixelScale(downsample=s, min_radius_px=lo_r, max_radius_px=hi_r,
                      delta_px=length(cfg.delta_px, cfg.delta_mm),
                      min_dist_px=length(cfg.min_dist_px, cfg.min_dist_mm),
                      blur_sigma_px=blur,
                      fine_sigma_px=length(cfg.fine_sigma_px, cfg.fine_sigma_mm),
                      speckle_px=speckle, hough_factor=hf)


def prepare(image: NDArray[np.uint8], cfg: HoughConfig,
            spacing_mm: tuple[float, float] = (0.2, 0.2)) -> Prepared:
    """Steps 1–3 of the pipeline (valid region, denoising, polarity) and the profile level,
    for a frame of ``spacing_mm`` (mm per pixel, lateral and axial)."""
    h, w = image.shape
    px = pixel_scale(cfg, image, None, spacing_mm)
    s = px.downsample
    level: NDArray[np.generic] | None = None
    if cfg.profile_domain != "smoothed":
        full = (_power_lut(cfg.dynamic_range_db)[image] if cfg.profile_domain == "power"
                else image.astype(np.float32))
        level = np.asarray(full if s == 1 else
                           cv2.resize(full, (w // s, h // s), interpolation=cv2.INTER_AREA),
                           np.float32)
    small: NDArray[np.uint8] = (
        image if s == 1 else np.asarray(cv2.resize(image, (w // s, h // s),
                                                   interpolation=cv2.INTER_AREA), np.uint8))
    valid = valid_region(small)
    work = small.copy()
    if not valid.all():
        # The valid pixels' mean: their exact sum over their count, as numpy's mean of
        # small[valid] (several times cheaper through OpenCV).
        mask = valid.view(np.uint8)
        count = cv2.countNonZero(mask)
        total = cv2.sumElems(cv2.bitwise_and(small, small, mask=mask))[0]
        fill = total / count if count else 0.0
        work[~valid] = round(fill)
    filled = work
    work = smooth(work, px.blur_sigma_px / s)
    if level is None:
        level = work
    sign = 1.0
    if cfg.polarity == "hypoechoic":
        work = np.subtract(255, work, dtype=np.uint8)
        sign = -1.0
    return Prepared(signal=work, level=level, valid=valid, scale=s, frame_shape=(h, w),
                    sign=sign, db_per_grey=cfg.dynamic_range_db / 255.0,
                    domain=cfg.profile_domain, filled=filled, px=px)


def fine_image(prep: Prepared, sigma_px: float) -> NDArray[np.uint8]:
    """The lightly denoised working image (grey levels, not inverted), blurred by
    ``sigma_px`` frame pixels; computed once per frame."""
    if prep.fine is None:
        base = prep.filled if prep.filled is not None else prep.signal
        prep.fine = smooth(base, sigma_px / prep.scale)
    return prep.fine


def hough_candidates(prep: Prepared, cfg: HoughConfig, n_sectors: int = 1) -> list[Candidate]:
    """Step 4: Hough circles (strongest first, at most ``max_candidates``) with their radial
    profiles (``n_sectors`` angular sectors) out to ``r + 2δ``."""
    delta = prep.lengths.delta_px / prep.scale
    return [make_candidate(prep, x, y, r, delta, n_sectors)
            for x, y, r in hough_circles(prep, cfg)]


def hough_circles(prep: Prepared, cfg: HoughConfig) -> list[tuple[float, float, float]]:
    """Step 4 without the profiles: Hough circles (x, y, r) in working pixels, strongest
    first, at most ``max_candidates``."""
    px = prep.lengths
    method = cv2.HOUGH_GRADIENT if cfg.method == "gradient" else cv2.HOUGH_GRADIENT_ALT
    h, w = prep.signal.shape
    hw, hh = max(round(w / px.hough_factor), 16), max(round(h / px.hough_factor), 16)
    image = prep.signal if (hw, hh) == (w, h) else np.asarray(
        cv2.resize(prep.signal, (hw, hh), interpolation=cv2.INTER_AREA), np.uint8)
    fx, fy = w / hw, h / hh
    f = float(np.sqrt(fx * fy))  # working pixels per Hough pixel
    s = prep.scale * f
    # param1 and param2 are given for the working grid (see HoughConfig).
    param1 = cfg.param1 * f
    param2 = cfg.param2 if method != cv2.HOUGH_GRADIENT else cfg.param2 / f
    circles = cv2.HoughCircles(
        image, method, dp=cfg.dp, minDist=max(px.min_dist_px / s, 1.0),
        param1=param1, param2=(param2 if method != cv2.HOUGH_GRADIENT else
                               vote_threshold(image, param1, param2,
                                              cfg.max_edge_fraction)),
        minRadius=int(np.floor(px.min_radius_px / s)),
        maxRadius=int(np.ceil(px.max_radius_px / s)))
    if circles is None:
        return []
    return [((float(x) + 0.5) * fx - 0.5, (float(y) + 0.5) * fy - 0.5, float(r) * f)
            for x, y, r in circles[0, : cfg.max_candidates, :3]]


def vote_threshold(image: NDArray[np.uint8], param1: float, param2: float,
                   max_edge_fraction: float) -> float:
    """The accumulator threshold for the Hough step: ``param2``, scaled up by the ratio of
    the Canny edge share of ``image`` (at ``param1``) to ``max_edge_fraction`` when above it.
    Chance votes grow with the edge density, and so does the work of the gradient method
    (every centre over the threshold is checked against every edge pixel): on texture-rich
    frames this keeps both bounded."""
    if max_edge_fraction >= 1.0:
        return param2
    edges = cv2.Canny(image, max(param1 / 2.0, 1.0), param1)
    share = cv2.countNonZero(edges) / edges.size
    return param2 * max(1.0, share / max_edge_fraction)


def make_candidate(prep: Prepared, x: float, y: float, r: float, delta: float,
                   n_sectors: int = 1) -> Candidate:
    """A candidate circle (working pixels) with its profile out to ``r + 2δ``."""
    profile = radial_profile(prep.level, prep.valid, (x, y), r + 2.0 * delta, n_sectors)
    return Candidate(x, y, r, profile)


def contrast_db(prep: Prepared, c: Candidate, delta: float) -> float:
    """Echo level of the circle minus that of its surround ring ``[r + δ, r + 2δ)``, dB
    (signed by polarity: positive means lesion-like; NaN without valid pixels)."""
    inner = c.profile.disc_mean(c.r)
    outer = c.profile.annulus_mean(c.r + delta, c.r + 2.0 * delta)
    return float(prep.db(inner) - prep.db(outer))


def adaptive_threshold(signal: NDArray[np.uint8], valid: NDArray[np.bool_], c: Candidate,
                       delta: float, fraction: float = 0.5) -> float:
    """Adaptive I0 on ``signal`` (working resolution, signal polarity):
    ``ring + fraction·(inside − ring)`` from its means inside the circle and in the surround
    ring ``[r + δ, r + 2δ)`` (255, i.e. no pixel, if either is empty)."""
    h, w = signal.shape
    reach = c.r + 2.0 * delta
    x0, x1 = max(int(c.x - reach), 0), min(int(np.ceil(c.x + reach)) + 1, w)
    y0, y1 = max(int(c.y - reach), 0), min(int(np.ceil(c.y + reach)) + 1, h)
    if x1 <= x0 or y1 <= y0:
        return 255.0
    d2 = ((np.arange(x0, x1) - c.x)[None, :] ** 2 + (np.arange(y0, y1) - c.y)[:, None] ** 2)
    sig = signal[y0:y1, x0:x1]
    ok = valid[y0:y1, x0:x1]
    inner = sig[ok & (d2 < c.r**2)]
    ring = sig[ok & (d2 >= (c.r + delta) ** 2) & (d2 < reach**2)]
    if inner.size == 0 or ring.size == 0:
        return 255.0
    ring_mean = float(ring.mean())
    return ring_mean + fraction * (float(inner.mean()) - ring_mean)


def score_from_contrast(contrast_db: float) -> float:
    """Detection score in [0, 1] from the lesion contrast in dB."""
    if not np.isfinite(contrast_db) or contrast_db <= 0:
        return 0.0
    return float(contrast_db / (contrast_db + SCORE_HALF_DB))


def target_pixels(prep: Prepared, signal: NDArray[np.uint8], center_xy: tuple[float, float],
                  radius_px: float, threshold: float, stride: int) -> NDArray[np.int32]:
    """Step 6: frame pixels (K, 2) int32 (x, y) inside the circle (frame pixels) whose
    working-resolution ``signal`` exceeds ``threshold``, on a grid of ``stride`` pixels."""
    h, w = prep.frame_shape
    cx, cy = center_xy
    x0 = max(int(np.ceil((cx - radius_px) / stride)) * stride, 0)
    y0 = max(int(np.ceil((cy - radius_px) / stride)) * stride, 0)
    x1 = min(int(np.floor(cx + radius_px)), w - 1)
    y1 = min(int(np.floor(cy + radius_px)), h - 1)
    if x1 < x0 or y1 < y0:
        return np.zeros((0, 2), dtype=np.int32)
    xs = np.arange(x0, x1 + 1, stride, dtype=np.int32)
    ys = np.arange(y0, y1 + 1, stride, dtype=np.int32)
    inside = ((xs - cx) ** 2)[None, :] + ((ys - cy) ** 2)[:, None] <= radius_px**2
    sh, sw = signal.shape
    wx = np.minimum(xs // prep.scale, sw - 1)
    wy = np.minimum(ys // prep.scale, sh - 1)
    # The test on the working pixels the grid touches, then spread to the grid points (one
    # gather per axis).
    bx0, bx1, by0, by1 = int(wx[0]), int(wx[-1]) + 1, int(wy[0]), int(wy[-1]) + 1
    block = (signal[by0:by1, bx0:bx1] > threshold) & prep.valid[by0:by1, bx0:bx1]
    inside &= block.take(wy - by0, axis=0).take(wx - bx0, axis=1)
    iy, ix = np.nonzero(inside)
    out = np.empty((len(ix), 2), np.int32)
    out[:, 0] = xs[ix]
    out[:, 1] = ys[iy]
    return out


class CircleDetector(LesionDetector):
    """Hough circles as detections; subclasses decide which candidates to keep."""

    config: HoughConfig

    def _keep(self, prep: Prepared, candidates: list[Candidate],
              delta: float) -> list[Candidate]:
        """Candidates to report (default: all)."""
        return candidates

    def _candidates(self, prep: Prepared) -> list[Candidate]:
        """The Hough candidates :meth:`_keep` chooses from (default: with their profiles out
        to ``r + 2δ``)."""
        return hough_candidates(prep, self.config)

    def detect(self, frame: UltrasoundFrame) -> list[Detection]:
        """Detections in ``frame``'s pixel coordinates, highest score first.

        Raises:
            DetectionFailed: the frame is not a 2-D uint8 image of at least 16 x 16 pixels.
        """
        cfg = self.config
        image = _check_frame(frame)
        prep = prepare(image, cfg, frame.spacing_mm)
        delta = prep.lengths.delta_px / prep.scale
        kept = self._keep(prep, self._candidates(prep), delta)
        out: list[Detection] = []
        if not kept:
            return out
        signal = fine_image(prep, prep.lengths.fine_sigma_px)
        if prep.sign < 0:
            signal = np.subtract(255, signal, dtype=np.uint8)
        for c in kept:
            if cfg.i0 is None:
                threshold = adaptive_threshold(signal, prep.valid, c, delta, cfg.i0_fraction)
            else:
                threshold = cfg.i0 if cfg.polarity == "hyperechoic" else 255.0 - cfg.i0
            cx, cy = prep.to_frame(c.x, c.y)
            radius = c.r * prep.scale
            pixels = target_pixels(prep, signal, (cx, cy), radius, threshold,
                                   cfg.pixel_stride)
            out.append(Detection(center_px=np.array([cx, cy]), radius_px=radius,
                                 score=score_from_contrast(contrast_db(prep, c, delta)),
                                 pixels=pixels, frame_index=frame.index))
        out.sort(key=lambda d: -d.score)
        return out
