"""``blobs`` detector: smooth, threshold at a percentile, keep round contours.

A deliberately different approach from the built-in Hough detector, to show that a
third-party package can supply a stage without touching the framework.
"""

from __future__ import annotations

import cv2
import numpy as np

from autobiopsy.errors import DetectionFailed
from autobiopsy.model import Detection, UltrasoundFrame
from autobiopsy.stages import LesionDetector
from autobiopsy_blobs.config import BlobConfig


class BlobDetector(LesionDetector):
    """Bright round regions as lesion candidates."""

    config: BlobConfig

    def detect(self, frame: UltrasoundFrame) -> list[Detection]:
        """Detections in ``frame``'s pixel coordinates."""
        cfg = self.config
        img = frame.image
        if img.ndim != 2 or img.size == 0:
            raise DetectionFailed("expected a non-empty 2-D image")
        k = cfg.blur_px | 1
        smooth = cv2.GaussianBlur(img, (k, k), 0)
        threshold = float(np.percentile(smooth, cfg.percentile))
        mask = (smooth > threshold).astype(np.uint8)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        out: list[Detection] = []
        for c in contours:
            area = float(cv2.contourArea(c))
            perimeter = float(cv2.arcLength(c, True))
            if area <= 0 or perimeter <= 0:
                continue
            radius = float(np.sqrt(area / np.pi))
            circularity = 4 * np.pi * area / perimeter**2
            if not (cfg.min_radius_px <= radius <= cfg.max_radius_px):
                continue
            if circularity < cfg.min_circularity:
                continue
            (cx, cy), _ = cv2.minEnclosingCircle(c)
            region = np.zeros_like(mask)
            cv2.drawContours(region, [c], -1, 1, thickness=-1)
            ys, xs = np.nonzero(region & mask)
            out.append(Detection(center_px=np.array([cx, cy]), radius_px=radius,
                                 score=float(min(1.0, circularity)),
                                 pixels=np.column_stack([xs, ys]).astype(np.int32),
                                 frame_index=frame.index))
        return out
