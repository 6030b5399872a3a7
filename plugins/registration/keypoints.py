"""``color-markers``: the three landmark markers (left chest, right chest, navel) found by
colour in the RGB image of an RGB-D capture.

Per marker: an HSV threshold around the marker's nominal colour (hue within
``hue_tolerance_deg``, saturation and value above their minimums), a morphological opening,
and the largest connected blob of at least ``min_area_px`` pixels. The landmark is the blob's
centroid pixel ``(u, v)`` at the blob's median valid depth ``z`` (robust to dropout and
edges), deprojected through the intrinsics K, ``p_C = z · K⁻¹ (u, v, 1)``, and mapped to the
base frame with the capture's ``camera_pose`` (``T_B^C``, stamped by the engine). Without a
camera pose the landmarks stay in the camera frame C.

A marker cut by the image border is refused (``KeypointsNotFound``): the centroid of a cut
blob is not the marker's centre.

The default colours are the simulated phantom's (``PhantomConfig.marker_colors``: red left
chest, green right chest, blue navel); a lab profile sets the colours of its stickers.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from autobiopsy.context import BuildContext
from autobiopsy.errors import KeypointsNotFound
from autobiopsy.model import Keypoints, RGBDCapture
from autobiopsy.plugins.registration.config import ColorMarkerConfig, MarkerColor
from autobiopsy.stages import KeypointDetector

__all__ = ["ColorMarkerConfig", "ColorMarkerDetector", "MarkerColor", "marker_mask"]


def marker_mask(hsv: np.ndarray, color: MarkerColor) -> NDArray[np.bool_]:
    """Pixels of an OpenCV HSV image (H 0–179, S and V 0–255) matching ``color``."""
    h = hsv[:, :, 0].astype(np.float32) * 2.0  # degrees
    diff = np.abs(h - np.float32(color.hue_deg))
    diff = np.minimum(diff, 360.0 - diff)
    out: NDArray[np.bool_] = ((diff <= color.hue_tolerance_deg)
                              & (hsv[:, :, 1] >= np.uint8(round(255 * color.min_saturation)))
                              & (hsv[:, :, 2] >= np.uint8(round(255 * color.min_value))))
    return out


class ColorMarkerDetector(KeypointDetector):
    """The ``color-markers`` keypoint detector; see the module docstring."""

    config: ColorMarkerConfig

    def __init__(self, config: ColorMarkerConfig, context: BuildContext) -> None:
        super().__init__(config, context)

    def _blob(self, mask: NDArray[np.bool_], name: str) -> tuple[NDArray[np.bool_], float]:
        """The largest blob of ``mask`` and the share of the mask's pixels it holds."""
        cfg = self.config
        m: np.ndarray = mask.astype(np.uint8)
        if cfg.open_px > 0:
            k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * cfg.open_px + 1,) * 2)
            m = cv2.morphologyEx(m, cv2.MORPH_OPEN, k)
        count, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        if count <= 1:
            raise KeypointsNotFound(f"marker {name!r} not found: no pixel of its colour")
        areas = stats[1:, cv2.CC_STAT_AREA]
        best = int(np.argmax(areas))
        if areas[best] < cfg.min_area_px:
            raise KeypointsNotFound(f"marker {name!r} not found: largest blob of its colour has "
                                    f"{int(areas[best])} pixels (need {cfg.min_area_px})")
        blob: NDArray[np.bool_] = labels == best + 1
        return blob, float(areas[best] / areas.sum())

    def detect(self, capture: RGBDCapture) -> Keypoints:
        """Landmarks in B (or in C when the capture has no camera pose)."""
        cfg = self.config
        hsv = cv2.cvtColor(np.ascontiguousarray(capture.rgb), cv2.COLOR_RGB2HSV)
        K_inv = np.linalg.inv(capture.intrinsics)
        positions: dict[str, np.ndarray] = {}
        pixels: dict[str, np.ndarray] = {}
        confidence: dict[str, float] = {}
        for name, color in cfg.markers.items():
            blob, share = self._blob(marker_mask(hsv, color), name)
            vs, us = np.nonzero(blob)
            h, w = blob.shape
            if vs.min() == 0 or us.min() == 0 or vs.max() == h - 1 or us.max() == w - 1:
                # A cut marker's centroid lies off its centre (6.5 mm seen for a half-cut
                # navel disc), which no later check notices: refuse it.
                raise KeypointsNotFound(
                    f"marker {name!r} is cut by the image border near pixel ({us.mean():.0f}, "
                    f"{vs.mean():.0f}): the camera view (workflow.camera_view) must hold every "
                    "marker whole")
            z_all = capture.depth[vs, us]
            z_ok = z_all[z_all > 0]
            if len(z_ok) < cfg.min_depth_pixels:
                raise KeypointsNotFound(f"marker {name!r} found at pixel "
                                        f"({us.mean():.0f}, {vs.mean():.0f}) but only "
                                        f"{len(z_ok)} of its pixels have depth")
            u, v = float(us.mean()), float(vs.mean())
            z = float(np.median(z_ok))
            p_c = z * (K_inv @ np.array([u, v, 1.0]))
            positions[name] = p_c
            pixels[name] = np.array([u, v])
            confidence[name] = share * len(z_ok) / len(z_all)
        frame = "C"
        if capture.camera_pose is not None:
            pose = capture.camera_pose
            positions = {k: pose.apply(p) for k, p in positions.items()}
            frame = pose.parent
        return Keypoints(positions=positions, pixels=pixels, confidence=confidence, frame=frame)
