"""Synthetic B-mode-like images for the detection tests (seeded numpy + OpenCV)."""

from __future__ import annotations

import cv2
import numpy as np

from autobiopsy.model import UltrasoundFrame

SIZE = 512
DB_RANGE = 50.0


def speckle_db(seed: int, size: int = SIZE) -> np.ndarray:
    """Log-compressed speckle in dB relative to its median: Rayleigh amplitude of a complex
    Gaussian field blurred by an anisotropic PSF (lateral 1 mm, axial 0.35 mm at 0.2 mm/px)."""
    rng = np.random.default_rng(seed)
    re = cv2.GaussianBlur(rng.standard_normal((size, size)), (0, 0), sigmaX=5.0, sigmaY=1.75)
    im = cv2.GaussianBlur(rng.standard_normal((size, size)), (0, 0), sigmaX=5.0, sigmaY=1.75)
    amp = np.hypot(re, im)
    return 20.0 * np.log10(amp / np.median(amp))


def to_image(db: np.ndarray, floor_db: float = -30.0) -> np.ndarray:
    """dB map to 8-bit grey over :data:`DB_RANGE` dB starting at ``floor_db``."""
    return np.clip((db - floor_db) / DB_RANGE * 255.0, 1, 255).astype(np.uint8)


def disc_mask(cx: float, cy: float, r: float, size: int = SIZE) -> np.ndarray:
    yy, xx = np.mgrid[0:size, 0:size]
    return (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r


def ring_mask(cx: float, cy: float, r_in: float, r_out: float, size: int = SIZE) -> np.ndarray:
    yy, xx = np.mgrid[0:size, 0:size]
    d2 = (xx - cx) ** 2 + (yy - cy) ** 2
    return (d2 >= r_in * r_in) & (d2 <= r_out * r_out)


def frame(image: np.ndarray, index: int = 0) -> UltrasoundFrame:
    return UltrasoundFrame(image=image, index=index)
