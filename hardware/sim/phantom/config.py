"""The simulated patient's parameters: :class:`PhantomConfig` (mannequin, agar block, targets,
tissue properties, grids) and :class:`AtlasConfig` (how the generic CT atlas differs from the
mannequin), and the seeded random streams every part of the simulated rig draws from.

Lengths in metres, angles in radians, attenuation in dB/cm/MHz; positions ``(x_M, y_M)`` are in
the mannequin frame M (see :mod:`autobiopsy.hardware.sim.phantom`).
"""

from __future__ import annotations

import hashlib

import numpy as np
from pydantic import Field, model_validator

from autobiopsy.model import Config

__all__ = ["LANDMARKS", "AtlasConfig", "PhantomConfig", "seeded_rng"]

LANDMARKS = ("left_chest", "right_chest", "navel")


def seeded_rng(seed: int, stream: str) -> np.random.Generator:
    """Independent, reproducible generator for ``(seed, stream)``."""
    digest = hashlib.sha256(stream.encode()).digest()
    words = [int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4)]
    return np.random.default_rng(np.random.SeedSequence([seed & 0xFFFFFFFF, *words]))


class _Config(Config):
    """Unknown keys and non-finite floats refused (:class:`autobiopsy.model.Config`)."""


class AtlasConfig(_Config):
    """How the generic CT atlas differs from the mannequin.

    The atlas body is the mannequin's smooth body (no seeded bumps) with its height and width
    scaled by ``height_factor`` / ``width_factor``, then mapped into the atlas frame A by
    ``p_A = scale · R · p_M + translation_m`` (``R`` from URDF-style roll-pitch-yaw), where M is
    the mannequin frame. Registration must recover the inverse similarity.

    Attributes:
        translation_m: atlas origin offset, metres.
        rotation_rpy_rad: rotation (roll, pitch, yaw), radians.
        scale: isotropic scale of the atlas relative to the mannequin.
        height_factor: atlas body thickness relative to the mannequin (shape difference).
        width_factor: atlas body width relative to the mannequin (shape difference).
        resolution_m: grid spacing of the atlas skin mesh.
        spleen: include a spleen surface besides the liver.
        own_shape: the atlas is a CT of this very phantom: its body is the mannequin's own
            (the seeded bumps kept, ``height_factor`` and ``width_factor`` ignored), so only
            the similarity (scale, rotation, offset) separates it from the patient. It
            measures what registration gets right when the shape difference is taken away
            (docs/results.md, "Liver centroid error"); False (default): the generic atlas.
    """

    translation_m: tuple[float, float, float] = (0.03, -0.025, 0.04)
    rotation_rpy_rad: tuple[float, float, float] = (0.03, -0.02, 0.06)
    scale: float = Field(default=1.05, gt=0.5, lt=2.0)
    height_factor: float = Field(default=0.96, gt=0.5, lt=1.5)
    width_factor: float = Field(default=1.03, gt=0.5, lt=1.5)
    resolution_m: float = Field(default=0.006, gt=0.001, le=0.02)
    spleen: bool = True
    own_shape: bool = False


class PhantomConfig(_Config):
    """The mannequin, the agar block and its targets. Lengths in metres, angles in radians.

    Attributes:
        center_xy_m: mannequin frame origin (torso centre on the table) in base x, y.
        yaw_rad: rotation of the mannequin about base z (0: head towards +y).
        table_height_m: table top height in B.
        half_width_m: torso half-width at the abdomen.
        extent_m: torso from pelvis to shoulders along y_M (min, max).
        abdomen_height_m: skin height above the table on the abdomen's midline.
        chest_rise_m: extra height of the chest (at y_M ≈ 0.2).
        belly_rise_m: extra height of the belly (around the navel).
        bump_count, bump_amplitude_m, bump_width_m: seeded Gaussian bumps over the abdomen
            (amplitude uniform in ±``bump_amplitude_m``, width ×0.6…1.4 of ``bump_width_m``).
        bump_seed: seed of the bumps' positions and sizes; None (default): the run's seed
            (a phantom seed sets it, so the patient does not change with the run's seed).
        navel_depth_m: depth of the navel dimple.
        landmarks_m: anatomical landmark positions (x_M, y_M) on the skin.
        marker_radius_m: radius of the coloured marker discs stuck on the landmarks (a disc
            rests on the skin at its rim, so it bridges the navel's dimple).
        marker_colors: RGB of each marker.
        skin_color: RGB of the mannequin skin.
        agar_center_m: agar block centre (x_M, y_M); agar_size_m: its (x, y) size;
            agar_depth_m: its depth below the skin.
        lesion_count: number of foam targets (ignored when ``lesion_offsets_m`` is given).
        lesion_diameter_range_m: diameters drawn uniformly from this range.
        lesion_depth_range_m: centre depths below the skin drawn from this range.
        lesion_offsets_m: explicit targets as (dx, dy, depth) from the agar centre (x_M, y_M)
            and below the skin; overrides the seeded placement.
        lesion_diameters_m: explicit diameters (one per target) instead of drawn ones.
        min_lesion_gap_m: smallest surface-to-surface gap between seeded targets.
        tissue_echogenicity, agar_echogenicity, lesion_echogenicity: linear amplitude factor
            of the scatterers (soft tissue 1; foam targets > 1 hyperechoic by default, use
            e.g. 0.2 for hypoechoic targets).
        tissue_attenuation, agar_attenuation, lesion_attenuation, air_attenuation:
            attenuation in dB/cm/MHz (foam > tissue gives acoustic shadowing).
        liver_center_m: liver centre (x_M, y_M, depth below the skin).
        liver_semi_axes_m: liver half-sizes along x_M, y_M, z_M.
        mesh_resolution_m: grid spacing of the rendering mesh.
        surface_grid_m: spacing of the precomputed height/gradient grid that skin queries
            interpolate bilinearly (fast enough for the 1 kHz contact model).
        atlas: how the CT atlas differs from this mannequin.
    """

    center_xy_m: tuple[float, float] = (0.55, 0.0)
    yaw_rad: float = 0.0
    table_height_m: float = 0.0
    half_width_m: float = Field(default=0.165, gt=0.05, lt=0.4)
    extent_m: tuple[float, float] = (-0.30, 0.32)
    abdomen_height_m: float = Field(default=0.185, gt=0.05, lt=0.4)
    chest_rise_m: float = 0.018
    belly_rise_m: float = 0.008
    bump_count: int = Field(default=20, ge=0, le=200)
    bump_amplitude_m: float = Field(default=0.005, ge=0, le=0.03)
    bump_width_m: float = Field(default=0.025, gt=0.002, le=0.2)
    bump_seed: int | None = Field(default=None, ge=0)
    navel_depth_m: float = Field(default=0.003, ge=0, le=0.02)
    landmarks_m: dict[str, tuple[float, float]] = Field(default_factory=lambda: {
        "left_chest": (0.09, 0.20), "right_chest": (-0.09, 0.20), "navel": (0.0, -0.04)})
    marker_radius_m: float = Field(default=0.012, gt=0, le=0.05)
    marker_colors: dict[str, tuple[int, int, int]] = Field(default_factory=lambda: {
        "left_chest": (220, 30, 30), "right_chest": (30, 190, 50), "navel": (30, 70, 230)})
    skin_color: tuple[int, int, int] = (226, 192, 160)
    agar_center_m: tuple[float, float] = (-0.05, 0.09)
    agar_size_m: tuple[float, float] = (0.10, 0.10)
    agar_depth_m: float = Field(default=0.10, gt=0.02, lt=0.2)
    lesion_count: int = Field(default=3, ge=0, le=8)
    lesion_diameter_range_m: tuple[float, float] = (0.015, 0.020)
    lesion_depth_range_m: tuple[float, float] = (0.030, 0.080)
    lesion_offsets_m: list[tuple[float, float, float]] | None = None
    lesion_diameters_m: list[float] | None = None
    min_lesion_gap_m: float = Field(default=0.010, ge=0)
    tissue_echogenicity: float = Field(default=1.0, ge=0)
    agar_echogenicity: float = Field(default=0.7, ge=0)
    lesion_echogenicity: float = Field(default=2.5, ge=0)
    tissue_attenuation: float = Field(default=0.5, ge=0)
    agar_attenuation: float = Field(default=0.2, ge=0)
    lesion_attenuation: float = Field(default=1.5, ge=0)
    air_attenuation: float = Field(default=30.0, ge=0)
    liver_center_m: tuple[float, float, float] = (-0.05, 0.09, 0.065)
    liver_semi_axes_m: tuple[float, float, float] = (0.075, 0.065, 0.045)
    mesh_resolution_m: float = Field(default=0.004, gt=0.001, le=0.02)
    surface_grid_m: float = Field(default=0.002, gt=0.0005, le=0.01)
    atlas: AtlasConfig = Field(default_factory=AtlasConfig)

    @model_validator(mode="after")
    def _consistent(self) -> PhantomConfig:
        missing = [k for k in LANDMARKS if k not in self.landmarks_m or k not in self.marker_colors]
        if missing:
            raise ValueError(f"landmarks_m and marker_colors need {missing}")
        for name in ("extent_m", "lesion_diameter_range_m", "lesion_depth_range_m"):
            lo, hi = getattr(self, name)
            if hi < lo:
                raise ValueError(f"{name}: ({lo}, {hi}) must be (min, max)")
        if min(self.lesion_diameter_range_m) <= 0 or min(self.agar_size_m) <= 0:
            raise ValueError("lesion diameters and the agar size must be positive")
        offsets, diameters = self.lesion_offsets_m, self.lesion_diameters_m
        if diameters is not None and min(diameters, default=1.0) <= 0:
            raise ValueError("lesion_diameters_m must be positive")
        if offsets is not None and diameters is not None:
            if len(diameters) != len(offsets):
                raise ValueError(f"lesion_diameters_m: one diameter per lesion offset "
                                 f"({len(offsets)}), got {len(diameters)}")
            sa, sb = self.agar_size_m
            for k, ((da, db, depth), d) in enumerate(zip(offsets, diameters, strict=True)):
                r = d / 2
                if not (abs(da) + r <= sa / 2 + 1e-9 and abs(db) + r <= sb / 2 + 1e-9
                        and r < depth and depth + r <= self.agar_depth_m + 1e-9):
                    raise ValueError(f"lesion {k} (offset {da}, {db}, depth {depth}, radius "
                                     f"{r}) is not inside the agar block")
        return self
