"""Parameters of the ``color-markers`` keypoint detector and the ``atir`` registration, in a
module of their own: ``autobiopsy validate`` imports them without Open3D or OpenCV."""

from __future__ import annotations

import colorsys
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from autobiopsy.model import Config


class AtirConfig(Config):
    """Parameters of ``atir`` (metres, radians).

    Attributes:
        scale: where the atlas scale comes from: ``keypoints`` (the landmark similarity, kept
            fixed through ICP), ``icp`` (refined by a final point-to-point ICP with scaling)
            or ``none`` (rigid, s = 1).
        min_scale, max_scale: plausible range of the atlas scale.
        min_keypoint_spread: smallest allowed ratio of the second to the first singular value
            of the centred landmarks (0 = collinear); below it the triangle is degenerate.
        max_keypoint_rmse_m: largest allowed RMS residual of the landmark similarity (a
            larger one means mismatched or misdetected landmarks).
        voxel_size_m: voxel edge for downsampling the patient cloud before ICP.
        crop_margin_m: the patient cloud is cropped to the keypoint-mapped atlas skin's
            bounding box grown by this much.
        atlas_points: points sampled over the atlas skin mesh (seeded).
        solver: ``anchored`` (point-to-plane ICP keeping the landmarks in the cost, see
            :mod:`.anchored_icp`) or ``open3d`` (Open3D's plain point-to-plane ICP, the
            paper's method).
        keypoint_weight: weight of the landmark term relative to the mean squared surface
            residual (``anchored`` only; 0 makes it plain point-to-plane ICP).
        max_correspondence_m: ICP correspondence distances, one stage each, coarse to fine.
        max_iterations: ICP iterations per stage at most.
        relative_tolerance: (``open3d``) a stage ends when fitness and inlier RMSE change by
            less than this fraction between iterations.
        robust_kernel_m: (``open3d``) Tukey robust-kernel width (None: least squares).
        min_points: fewest patient points (after cropping/downsampling) and correspondences.
        min_fitness: smallest acceptable final fitness.
        max_inlier_rmse_m: largest acceptable final inlier RMSE.
        max_keypoint_drift_m: largest allowed RMS distance between the detected landmarks and
            the atlas landmarks mapped by the final transform.
        roi_direction: footprint projection: ``up`` (along ``up_axis``) or ``camera`` (against
            the camera's viewing direction).
        up_axis: the base frame's up direction (away from the table), unit vector.
        roi_margin_m: shrink the footprint by this much before selecting skin points
            (negative grows it).
        patch_voxel_m: voxel edge for downsampling the patch points (0: keep all).
        patch_normal_radius_m: neighbourhood radius for the patch normals.
        min_patch_points: fewest points an acceptable patch has.
    """

    scale: Literal["keypoints", "icp", "none"] = "keypoints"
    min_scale: float = Field(default=0.6, gt=0.0)
    max_scale: float = Field(default=1.6, gt=0.0)
    min_keypoint_spread: float = Field(default=0.05, ge=0.0, le=1.0)
    max_keypoint_rmse_m: float = Field(default=0.03, gt=0.0)
    voxel_size_m: float = Field(default=0.004, ge=0.0)
    crop_margin_m: float = Field(default=0.03, ge=0.0)
    atlas_points: int = Field(default=8000, ge=100)
    solver: Literal["anchored", "open3d"] = "anchored"
    keypoint_weight: float = Field(default=0.1, ge=0.0)
    max_correspondence_m: tuple[float, ...] = (0.03, 0.012, 0.006)
    max_iterations: int = Field(default=30, ge=1)
    relative_tolerance: float = Field(default=1e-6, gt=0.0)
    robust_kernel_m: float | None = Field(default=None, gt=0.0)
    min_points: int = Field(default=100, ge=3)
    min_fitness: float = Field(default=0.3, ge=0.0, le=1.0)
    max_inlier_rmse_m: float = Field(default=0.01, gt=0.0)
    max_keypoint_drift_m: float = Field(default=0.03, gt=0.0)
    roi_direction: Literal["up", "camera"] = "up"
    up_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    roi_margin_m: float = 0.0
    patch_voxel_m: float = Field(default=0.003, ge=0.0)
    patch_normal_radius_m: float = Field(default=0.015, gt=0.0)
    min_patch_points: int = Field(default=20, ge=3)

    @model_validator(mode="after")
    def _consistent(self) -> AtirConfig:
        if self.min_scale >= self.max_scale:
            raise ValueError("min_scale must be below max_scale")
        if not self.max_correspondence_m or min(self.max_correspondence_m) <= 0:
            raise ValueError("max_correspondence_m needs at least one positive distance")
        if np.linalg.norm(self.up_axis) < 1e-9:
            raise ValueError("up_axis must not be zero")
        return self


class MarkerColor(Config):
    """HSV thresholds of one marker.

    Attributes:
        rgb: nominal marker colour (0–255 each); its hue is the centre of the hue window.
        hue_tolerance_deg: accepted hue distance from the nominal hue, degrees (hue wraps).
        min_saturation: smallest accepted saturation, 0–1 (skin is about 0.3).
        min_value: smallest accepted value (brightness), 0–1.
    """

    rgb: tuple[int, int, int]
    hue_tolerance_deg: float = Field(default=18.0, gt=0.0, le=180.0)
    min_saturation: float = Field(default=0.5, ge=0.0, le=1.0)
    min_value: float = Field(default=0.2, ge=0.0, le=1.0)

    @property
    def hue_deg(self) -> float:
        """Hue of ``rgb`` in degrees [0, 360)."""
        r, g, b = (c / 255.0 for c in self.rgb)
        return 360.0 * colorsys.rgb_to_hsv(r, g, b)[0]


def _default_markers() -> dict[str, MarkerColor]:
    return {"left_chest": MarkerColor(rgb=(220, 30, 30)),
            "right_chest": MarkerColor(rgb=(30, 190, 50)),
            "navel": MarkerColor(rgb=(30, 70, 230))}


class ColorMarkerConfig(Config):
    """Parameters of ``color-markers``.

    Attributes:
        markers: landmark name → its colour thresholds (all must be found).
        min_area_px: smallest accepted blob, pixels.
        open_px: radius of the morphological opening that removes speckles (0: none).
        min_depth_pixels: fewest blob pixels with valid depth for the median.
    """

    markers: dict[str, MarkerColor] = Field(default_factory=_default_markers)
    min_area_px: int = Field(default=15, ge=1)
    open_px: int = Field(default=1, ge=0, le=10)
    min_depth_pixels: int = Field(default=3, ge=1)
