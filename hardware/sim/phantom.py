"""The simulated patient: a mannequin torso with an uneven abdomen, coloured landmark markers, an
agar block at the liver site holding foam targets, and the generic CT atlas that comes with it.

Scene (all in the robot base frame B, metres): the mannequin lies supine on the table (table
top at ``table_height_m``, default z = 0) in front of the robot. Its own frame M has its origin
on the table top under the torso centre (``center_xy_m``, default (0.55, 0) in B), x_M towards
the patient's **left**, y_M towards the **head**, z_M up; with the default ``yaw_rad = 0`` the
long axis runs along base y (head at +y) and the patient's left side is away from the robot
(+x). The skin top of the abdomen is about 0.19 m above the table, the chest about 0.2 m.

Skin surface ``z = table + H(y)·T(y)·g(x / W(y)) + bumps + navel``: a superellipse cross-section
``g(u) = (1 - |u|⁴)^¼`` (flat on top, steep at the sides), a height profile H with a chest and a
belly rise, a width W, end tapers T, a navel dimple and seeded Gaussian bumps of a few mm over
the abdomen (the "uneven surface" of the paper's phantom). The liver sits under the patient's
right upper abdomen (x_M < 0, y_M > 0); the agar block fills a box there from the skin down to
``agar_depth_m``; the foam targets sit 30–80 mm below the skin inside it.

Ground truth (lesions, true liver, true atlas transform) is for evaluation only: perception
must work from rendered images.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field
from scipy import ndimage

from autobiopsy import transforms as tf
from autobiopsy.devices import TrueLesion
from autobiopsy.errors import ConfigError
from autobiopsy.model import Atlas, SurfaceMesh

__all__ = [
    "AGAR",
    "AIR",
    "LESION_LABEL_BASE",
    "SOFT_TISSUE",
    "AtlasConfig",
    "Phantom",
    "PhantomConfig",
    "TissueSample",
    "seeded_rng",
]

FloatArray = NDArray[np.float64]

AIR = 0
SOFT_TISSUE = 1
AGAR = 2
LESION_LABEL_BASE = 10  # tissue label of lesion k is LESION_LABEL_BASE + k

LANDMARKS = ("left_chest", "right_chest", "navel")
_SUPERELLIPSE_P = 4.0


def seeded_rng(seed: int, stream: str) -> np.random.Generator:
    """Independent, reproducible generator for ``(seed, stream)``."""
    digest = hashlib.sha256(stream.encode()).digest()
    words = [int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4)]
    return np.random.default_rng(np.random.SeedSequence([seed & 0xFFFFFFFF, *words]))


class _Config(BaseModel):
    model_config = ConfigDict(extra="forbid")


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
    """

    translation_m: tuple[float, float, float] = (0.03, -0.025, 0.04)
    rotation_rpy_rad: tuple[float, float, float] = (0.03, -0.02, 0.06)
    scale: float = Field(default=1.05, gt=0.5, lt=2.0)
    height_factor: float = Field(default=0.96, gt=0.5, lt=1.5)
    width_factor: float = Field(default=1.03, gt=0.5, lt=1.5)
    resolution_m: float = Field(default=0.006, gt=0.001, le=0.02)
    spleen: bool = True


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


@dataclass(frozen=True)
class TissueSample:
    """Tissue at query points.

    Attributes:
        label: (N,) int16: 0 air, 1 soft tissue (mannequin), 2 agar, 10 + k lesion k.
        echogenicity: (N,) float32 linear scatterer amplitude factor (soft tissue ≈ 1).
        attenuation_db_cm_mhz: (N,) float32 attenuation coefficient.
    """

    label: NDArray[np.int16]
    echogenicity: NDArray[np.float32]
    attenuation_db_cm_mhz: NDArray[np.float32]


# --- body shape ------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Body:
    """Analytic skin surface in the mannequin frame M: height above the table and its
    gradient at (a, b) = (x_M, y_M)."""

    half_width: float
    extent: tuple[float, float]
    abdomen_height: float
    chest_rise: float
    belly_rise: float
    navel_ab: tuple[float, float]
    navel_depth: float
    bumps: FloatArray  # (K, 4): a, b, amplitude, sigma
    taper: float = 0.04

    def _profile(self, b: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray,
                                                FloatArray, FloatArray]:
        gc = np.exp(-(((b - 0.21) / 0.09) ** 2))
        gb = np.exp(-(((b + 0.03) / 0.11) ** 2))
        H = self.abdomen_height + self.chest_rise * gc + self.belly_rise * gb
        dH = (self.chest_rise * gc * (-2 * (b - 0.21) / 0.09**2)
              + self.belly_rise * gb * (-2 * (b + 0.03) / 0.11**2))
        gw = np.exp(-(((b - 0.20) / 0.10) ** 2))
        W = self.half_width + 0.012 * gw
        dW = 0.012 * gw * (-2 * (b - 0.20) / 0.10**2)
        lo, hi = self.extent
        x1 = np.clip((b - lo) / self.taper, 0.0, 1.0)
        x2 = np.clip((hi - b) / self.taper, 0.0, 1.0)
        s1 = x1 * x1 * (3 - 2 * x1)
        s2 = x2 * x2 * (3 - 2 * x2)
        ds1 = 6 * x1 * (1 - x1) / self.taper
        ds2 = -6 * x2 * (1 - x2) / self.taper
        T = s1 * s2
        dT = ds1 * s2 + s1 * ds2
        return H, dH, W, dW, T, dT

    def height(self, a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Skin height above the table (0 outside the body) and its gradient (d/da, d/db)."""
        H, dH, W, dW, T, dT = self._profile(b)
        u = a / W
        au = np.abs(u)
        inside = (au < 1.0) & (T > 0.0)
        p = _SUPERELLIPSE_P
        up = np.minimum(au, 1.0) ** p
        g = np.where(inside, np.maximum(1.0 - up, 0.0) ** (1.0 / p), 0.0)
        # dg/du, clipped near the side walls where it is unbounded
        uc = np.minimum(au, 0.995)
        dg = -np.sign(u) * uc ** (p - 1) * (1.0 - uc**p) ** (1.0 / p - 1.0)
        dg = np.where(inside, dg, 0.0)
        h = H * T * g
        ha = H * T * dg / W
        hb = (dH * T + H * dT) * g + H * T * dg * (-a * dW / W**2)
        if self.navel_depth > 0:
            na, nb = self.navel_ab
            s2 = 0.006**2
            e = -self.navel_depth * np.exp(-((a - na) ** 2 + (b - nb) ** 2) / (2 * s2))
            h = h + np.where(inside, e, 0.0)
            ha = ha + np.where(inside, -e * (a - na) / s2, 0.0)
            hb = hb + np.where(inside, -e * (b - nb) / s2, 0.0)
        if len(self.bumps):
            ba, bb, amp, sig = (self.bumps[:, i] for i in range(4))
            da = a[:, None] - ba[None, :]
            db = b[:, None] - bb[None, :]
            s2b = (sig**2)[None, :]
            e = amp[None, :] * np.exp(-(da * da + db * db) / (2 * s2b))
            h = h + np.where(inside, e.sum(axis=1), 0.0)
            ha = ha + np.where(inside, (-e * da / s2b).sum(axis=1), 0.0)
            hb = hb + np.where(inside, (-e * db / s2b).sum(axis=1), 0.0)
        return np.maximum(h, 0.0), ha, hb


def _grid_mesh(body: _Body, resolution: float, skin_only: bool
               ) -> tuple[FloatArray, NDArray[np.int32]]:
    """Heightfield mesh of ``body`` in M. ``skin_only`` drops every triangle touching the
    table (the atlas skin); otherwise triangles fully on the table are dropped (rendering)."""
    lo, hi = body.extent
    w = body.half_width * 1.1 + 0.02
    na = int(np.ceil(2 * w / resolution)) + 1
    nb = int(np.ceil((hi - lo + 0.04) / resolution)) + 1
    a = np.linspace(-w, w, na)
    b = np.linspace(lo - 0.02, hi + 0.02, nb)
    A, Bm = np.meshgrid(a, b, indexing="xy")
    h, _, _ = body.height(A.ravel(), Bm.ravel())
    verts = np.column_stack([A.ravel(), Bm.ravel(), h])
    idx = np.arange(na * nb).reshape(nb, na)
    v00 = idx[:-1, :-1].ravel()
    v10 = idx[:-1, 1:].ravel()
    v01 = idx[1:, :-1].ravel()
    v11 = idx[1:, 1:].ravel()
    tris = np.concatenate([np.column_stack([v00, v10, v11]), np.column_stack([v00, v11, v01])])
    on_body = h > 1e-6
    keep = on_body[tris].all(axis=1) if skin_only else on_body[tris].any(axis=1)
    tris = tris[keep]
    used = np.unique(tris)
    remap = -np.ones(len(verts), dtype=np.int64)
    remap[used] = np.arange(len(used))
    return verts[used], remap[tris].astype(np.int32)


def _ellipsoid_mesh(center: FloatArray, semi: FloatArray, taper: float = 0.0,
                    n_lat: int = 14, n_lon: int = 28) -> tuple[FloatArray, NDArray[np.int32]]:
    """Closed UV-ellipsoid; ``taper`` thickens z towards -x (liver-like wedge)."""
    th = np.linspace(0.0, np.pi, n_lat + 1)[1:-1]
    ph = np.linspace(0.0, 2 * np.pi, n_lon, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    x = np.sin(T) * np.cos(P)
    y = np.sin(T) * np.sin(P)
    z = np.cos(T)
    ring = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    pts = np.vstack([[0.0, 0.0, 1.0], ring, [0.0, 0.0, -1.0]])
    pts[:, 2] *= 1.0 - taper * pts[:, 0]
    pts = pts * semi + center
    tris: list[list[int]] = []
    top, bottom = 0, len(pts) - 1

    def vid(i: int, j: int) -> int:
        return 1 + i * n_lon + (j % n_lon)

    for j in range(n_lon):
        tris.append([top, vid(0, j + 1), vid(0, j)])
        tris.append([bottom, vid(n_lat - 2, j), vid(n_lat - 2, j + 1)])
    for i in range(n_lat - 2):
        for j in range(n_lon):
            tris.append([vid(i, j), vid(i, j + 1), vid(i + 1, j + 1)])
            tris.append([vid(i, j), vid(i + 1, j + 1), vid(i + 1, j)])
    return pts, np.asarray(tris, dtype=np.int32)


# --- the phantom -----------------------------------------------------------------------------
_SMALL_QUERY = 2000  # up to this many points skin queries use SkinLookup, beyond it ndimage


class SkinLookup:
    """Bilinear lookup of the skin over the phantom's height/gradient grid, with few numpy
    calls per query (the contact model's ~30 points cost microseconds).

    The grid nodes hold ``[h, ∂h/∂a, ∂h/∂b]`` in the mannequin frame; here they are turned
    into base-frame channels ``[m_x, m_y, z]`` — ``(m_x, m_y, 1) = (−∂z/∂x, −∂z/∂y, 1)`` the
    unnormalised outward normal, ``z`` the skin height in B — a linear map of the node
    values, so interpolating them is the same as interpolating the grid and rotating.

    A point's fractional grid coordinates ``(f_a, f_b)`` (node units) are affine in its base
    position: ``[f_a, f_b] = [x, y, z, 1] · grid_map``. Each cell stores its bilinear
    polynomial in them, ``c₀ + c₁·f_a + c₂·f_b + c₃·f_a·f_b``, so a query is one gather
    and one product with the features ``[1, f_a, f_b, f_a·f_b]`` (:meth:`at_features`).
    Queries outside the grid use the border cell, which is the bare table (checked here; if
    a configuration put body on the border the lookup masks those points to the table).

    Args:
        a0, b0: mannequin coordinates of node (0, 0), m; d: node spacing, m;
        na, nb: node counts along a and b; table: (nb·na, 3) node values, row-major in b.
        R2: (2, 2) rotation of the mannequin frame in B; c2: (2,) its origin in B, m.
        table_height_m: z of the table top in B.

    Attributes:
        grid_map: (4, 2) homogeneous base point → fractional grid coordinates.
    """

    def __init__(self, a0: float, b0: float, d: float, na: int, nb: int, table: FloatArray,
                 R2: FloatArray, c2: FloatArray, table_height_m: float) -> None:
        c, s = float(R2[0, 0]), float(R2[1, 0])
        h, ha, hb = table[:, 0], table[:, 1], table[:, 2]
        V = np.column_stack([s * hb - c * ha, -s * ha - c * hb, h + table_height_m])
        V = V.reshape(nb, na, 3)
        # local coefficients (in t = f − cell index, 0..1)
        loc = np.zeros((nb, na, 4, 3))
        v00, v10, v01, v11 = V[:-1, :-1], V[:-1, 1:], V[1:, :-1], V[1:, 1:]
        loc[:-1, :-1, 0] = v00
        loc[:-1, :-1, 1] = v10 - v00
        loc[:-1, :-1, 2] = v01 - v00
        loc[:-1, :-1, 3] = v11 - v10 - v01 + v00
        # the last node column/row (reached by clamping to the border): constant across
        loc[:-1, -1, 0] = V[:-1, -1]
        loc[:-1, -1, 2] = V[1:, -1] - V[:-1, -1]
        loc[-1, :-1, 0] = V[-1, :-1]
        loc[-1, :-1, 1] = V[-1, 1:] - V[-1, :-1]
        loc[-1, -1, 0] = V[-1, -1]
        # in f: t_a = f_a − i, t_b = f_b − j
        i = np.arange(na, dtype=float)[None, :, None]
        j = np.arange(nb, dtype=float)[:, None, None]
        c0, c1, c2_, c3 = (loc[:, :, k] for k in range(4))
        cells = np.empty_like(loc)
        cells[:, :, 0] = c0 - c1 * i - c2_ * j + c3 * i * j
        cells[:, :, 1] = c1 - c3 * j
        cells[:, :, 2] = c2_ - c3 * i
        cells[:, :, 3] = c3
        self._cells = cells.reshape(nb * na, 4, 3)
        A = np.array([[c, s], [-s, c]]) / d  # base xy → (f_a, f_b), plus f0
        f0 = -(A @ np.asarray(c2, dtype=float)) - np.array([a0, b0]) / d
        self.grid_map = np.zeros((4, 2))
        self.grid_map[:2] = A.T
        self.grid_map[3] = f0
        self._zero = np.zeros(2)
        self._hi = np.array([na - 1.0, nb - 1.0])
        self._stride = np.array([1, na], dtype=np.intp)
        self._table_z = float(table_height_m)
        border = np.concatenate([table[:na], table[-na:], table[::na], table[na - 1::na]])
        self._border_is_table = not bool(np.any(border))

    def at_features(self, F: FloatArray) -> FloatArray:
        """``[m_x, m_y, z]`` (N, 3) from the features ``F`` (N, 4) ``[1, f_a, f_b, f_a·f_b]``
        of the query points (any strides)."""
        fc = np.maximum(F[:, 1:3], self._zero)  # the cell: clamped into the grid
        np.minimum(fc, self._hi, out=fc)
        v = np.vecmat(F, self._cells.take(fc.astype(np.intp) @ self._stride, axis=0))
        if not self._border_is_table:
            out = (F[:, 1:3] != fc).any(axis=1)
            if out.any():
                v[out] = (0.0, 0.0, self._table_z)
        return v

    def at(self, xy: FloatArray) -> FloatArray:
        """``[m_x, m_y, z]`` (N, 3) at base positions ``xy`` (N, 2): ``(m_x, m_y, 1)`` is the
        unnormalised outward normal, ``z`` the skin height in B."""
        F = np.empty((len(xy), 4))
        F[:, 0] = 1.0
        F[:, 1:3] = xy @ self.grid_map[:2]
        F[:, 1:3] += self.grid_map[3]
        F[:, 3] = F[:, 1] * F[:, 2]
        return self.at_features(F)


class Phantom:
    """The mannequin + agar + targets built from a :class:`PhantomConfig` and a seed.

    Args:
        config: geometry and tissue parameters.
        seed: seeds the bumps (stream ``phantom/bumps``), target placement
            (``phantom/lesions``) and marker placement (``phantom/markers``).
        keypoint_placement_sd_m: SD of each marker's offset from its anatomical landmark along
            the skin (``errors.keypoint_placement_sd_m``).
    """

    def __init__(self, config: PhantomConfig | None = None, seed: int = 0,
                 keypoint_placement_sd_m: float = 0.0) -> None:
        self.config = cfg = config if config is not None else PhantomConfig()
        self.seed = seed
        c, s = np.cos(cfg.yaw_rad), np.sin(cfg.yaw_rad)
        self._R2 = np.array([[c, -s], [s, c]])
        self._c2 = np.asarray(cfg.center_xy_m, dtype=float)
        self.T_B_M = tf.make(tf.rotz(cfg.yaw_rad), [*cfg.center_xy_m, cfg.table_height_m])
        missing = [k for k in LANDMARKS if k not in cfg.landmarks_m or k not in cfg.marker_colors]
        if missing:
            raise ConfigError([f"phantom: landmarks_m and marker_colors need {missing}"])
        self._body = self._make_body(bumps=True)
        self._generic = self._make_body(bumps=False)
        self.landmarks: dict[str, FloatArray] = {}
        self.markers: dict[str, FloatArray] = {}
        self.marker_normals: dict[str, FloatArray] = {}
        rng = seeded_rng(seed, "phantom/markers")
        for name in LANDMARKS:
            a, b = cfg.landmarks_m[name]
            self.landmarks[name] = self._surface_point_m(a, b)
            ja, jb = rng.normal(0.0, 1.0, 2) * keypoint_placement_sd_m
            self.markers[name], self.marker_normals[name] = self._sticker(a + ja, b + jb)
        self.marker_colors: dict[str, tuple[int, int, int]] = {
            k: tuple(v) for k, v in cfg.marker_colors.items()}  # type: ignore[misc]
        self.lesions: list[TrueLesion] = self._place_lesions()
        self._lesion_c = np.array([les.center for les in self.lesions]).reshape(-1, 3)
        self._lesion_r = np.array([les.radius_m for les in self.lesions])

    # --- construction ------------------------------------------------------------------
    def _make_body(self, bumps: bool, height_factor: float = 1.0,
                   width_factor: float = 1.0) -> _Body:
        cfg = self.config
        arr = np.zeros((0, 4))
        if bumps and cfg.bump_count > 0 and cfg.bump_amplitude_m > 0:
            rng = seeded_rng(self.seed, "phantom/bumps")
            k = cfg.bump_count
            arr = np.column_stack([
                rng.uniform(-0.8 * cfg.half_width_m, 0.8 * cfg.half_width_m, k),
                rng.uniform(-0.17, 0.20, k),
                rng.uniform(-1.0, 1.0, k) * cfg.bump_amplitude_m,
                rng.uniform(0.6, 1.4, k) * cfg.bump_width_m,
            ])
        return _Body(
            half_width=cfg.half_width_m * width_factor, extent=cfg.extent_m,
            abdomen_height=cfg.abdomen_height_m * height_factor,
            chest_rise=cfg.chest_rise_m * height_factor,
            belly_rise=cfg.belly_rise_m * height_factor,
            navel_ab=cfg.landmarks_m["navel"], navel_depth=cfg.navel_depth_m, bumps=arr)

    def _surface_point_m(self, a: float, b: float, body: _Body | None = None) -> FloatArray:
        """Skin point (B) above mannequin coordinates (a, b) of ``body`` (default: the real
        skin, as :meth:`skin_height` sees it)."""
        if body is None:
            h = self._interp(np.array([[a, b]]))[:, 0]
        else:
            h, _, _ = body.height(np.array([a]), np.array([b]))
        return tf.apply(self.T_B_M, np.array([a, b, h[0]]))

    def _sticker(self, a: float, b: float) -> tuple[FloatArray, FloatArray]:
        """Centre (B) and normal of a flat marker disc stuck on the skin at (a, b): the disc
        rests on the skin at its rim, so over a dimple (the navel) it bridges it."""
        r = self.config.marker_radius_m
        ang = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
        rim = np.column_stack([a + r * np.cos(ang), b + r * np.sin(ang)])
        pts = np.vstack([[a, b], rim])
        h = self._interp(pts)[:, 0]
        n_local = np.array([-(h[1:] * np.cos(ang)).sum(), -(h[1:] * np.sin(ang)).sum(),
                            6.0 * r])  # plane fit through the rim: slope = 2·Σh·cos/(12·r)
        n_local /= np.linalg.norm(n_local)
        z = max(h[0], float(h[1:].mean()))
        centre = tf.apply(self.T_B_M, np.array([a, b, z]))
        return centre, self.T_B_M[:3, :3] @ n_local

    def _place_lesions(self) -> list[TrueLesion]:
        cfg = self.config
        ac, bc = cfg.agar_center_m
        sa, sb = cfg.agar_size_m
        rng = seeded_rng(self.seed, "phantom/lesions")
        specs: list[tuple[float, float, float, float]] = []  # a, b, depth, radius
        if cfg.lesion_offsets_m is not None:
            n = len(cfg.lesion_offsets_m)
            if cfg.lesion_diameters_m is not None and len(cfg.lesion_diameters_m) != n:
                raise ConfigError(["phantom.lesion_diameters_m: one diameter per lesion offset"])
            for k, (da, db, depth) in enumerate(cfg.lesion_offsets_m):
                d = (cfg.lesion_diameters_m[k] if cfg.lesion_diameters_m is not None
                     else rng.uniform(*cfg.lesion_diameter_range_m))
                specs.append((ac + da, bc + db, depth, d / 2))
        else:
            margin = 0.004
            for k in range(cfg.lesion_count):
                for _ in range(2000):
                    d = (cfg.lesion_diameters_m[k] if cfg.lesion_diameters_m is not None
                         and k < len(cfg.lesion_diameters_m)
                         else rng.uniform(*cfg.lesion_diameter_range_m))
                    r = d / 2
                    a = rng.uniform(ac - sa / 2 + r + margin, ac + sa / 2 - r - margin)
                    b = rng.uniform(bc - sb / 2 + r + margin, bc + sb / 2 - r - margin)
                    lo, hi = cfg.lesion_depth_range_m
                    hi = min(hi, cfg.agar_depth_m - r - margin)
                    depth = rng.uniform(lo, max(lo, hi))
                    ok = all(np.hypot(np.hypot(a - a2, b - b2), depth - d2) >= r + r2
                             + cfg.min_lesion_gap_m for a2, b2, d2, r2 in specs)
                    if ok:
                        specs.append((a, b, depth, r))
                        break
                else:
                    raise ConfigError([f"phantom: cannot place {cfg.lesion_count} lesions of "
                                       f"{cfg.lesion_diameter_range_m} m in the agar block"])
        out: list[TrueLesion] = []
        for k, (a, b, depth, r) in enumerate(specs):
            if not (abs(a - ac) + r <= sa / 2 + 1e-9 and abs(b - bc) + r <= sb / 2 + 1e-9
                    and r < depth and depth + r <= cfg.agar_depth_m + 1e-9):
                raise ConfigError([f"phantom: lesion {k} (offset {a - ac:.3f}, {b - bc:.3f}, "
                                   f"depth {depth:.3f}, radius {r:.3f}) is not inside the agar"])
            top = self._surface_point_m(a, b)
            out.append(TrueLesion(label=k, center=top - np.array([0.0, 0.0, depth]), radius_m=r))
        return out

    # --- frames ------------------------------------------------------------------------
    def to_mannequin(self, points_b: ArrayLike) -> FloatArray:
        """Points (N, 3) from B into the mannequin frame M (z above the table)."""
        P = np.asarray(points_b, dtype=float).reshape(-1, 3)
        return tf.apply(tf.inverse(self.T_B_M), P)

    def _ab(self, xy: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Mannequin (a, b) of base positions (N, 2): ``R^T (xy - c)``, written out (a tiny
        matrix product goes through BLAS, which is slow for long, thin arrays)."""
        c, s = self._R2[0, 0], self._R2[1, 0]
        dx = xy[:, 0] - self._c2[0]
        dy = xy[:, 1] - self._c2[1]
        return c * dx + s * dy, c * dy - s * dx

    # --- skin ----------------------------------------------------------------------------
    @cached_property
    def _grid(self) -> tuple[float, float, float, int, int, FloatArray]:
        """(a0, b0, spacing, na, nb, table (nb*na, 3) of [h, dh/da, dh/db])."""
        d = self.config.surface_grid_m
        lo, hi = self._body.extent
        w = self._body.half_width + 0.02
        a0, b0 = -w, lo - 0.01
        na = int(np.ceil(2 * w / d)) + 2
        nb = int(np.ceil((hi - lo + 0.02) / d)) + 2
        A, Bm = np.meshgrid(a0 + d * np.arange(na), b0 + d * np.arange(nb), indexing="xy")
        a, b = A.ravel(), Bm.ravel()
        table = np.empty((len(a), 3))
        step = 20000
        for i in range(0, len(a), step):
            h, ha, hb = self._body.height(a[i:i + step], b[i:i + step])
            table[i:i + step] = np.column_stack([h, ha, hb])
        return a0, b0, d, na, nb, table

    def _height_fast(self, a: FloatArray, b: FloatArray
                     ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Bilinear interpolation of the height/gradient grid (0 outside it)."""
        v = self._interp(np.column_stack([a, b]))
        return v[:, 0], v[:, 1], v[:, 2]

    def _interp(self, ab: FloatArray) -> FloatArray:
        """(N, 3) [h, dh/da, dh/db] at mannequin (a, b) points (N, 2), bilinear in the grid
        (0 outside it). Few numpy calls, so the contact model's handful of points costs
        microseconds; large queries go through ``scipy.ndimage.map_coordinates``."""
        a0, b0, d, na, nb, table = self._grid
        f = (ab - (a0, b0)) * (1.0 / d)
        if len(f) > 2000:
            coords = np.stack([f[:, 1], f[:, 0]])
            return np.stack([
                ndimage.map_coordinates(self._grid_images[i], coords, order=1,
                                        mode="constant", cval=0.0) for i in range(3)], axis=1)
        i = f.astype(np.int64)
        t = f - i
        outside = (f < 0.0) | (f >= (na - 1, nb - 1))
        if outside.any():
            i = np.minimum(np.maximum(i, 0), (na - 2, nb - 2))
        k = i[:, 1] * na + i[:, 0]
        corners = table[k[:, None] + (0, 1, na, na + 1)]  # (N, 4, 3)
        ta = t[:, 0]
        tb = t[:, 1]
        ua = 1.0 - ta
        ub = 1.0 - tb
        w = np.stack([ua * ub, ta * ub, ua * tb, ta * tb], axis=1)
        v = np.einsum("nk,nkc->nc", w, corners)
        if outside.any():
            v[outside.any(axis=1)] = 0.0
        return v

    @cached_property
    def _grid_images(self) -> list[FloatArray]:
        _, _, _, na, nb, table = self._grid
        return [np.ascontiguousarray(table[:, i].reshape(nb, na)) for i in range(3)]

    @cached_property
    def skin_lookup(self) -> SkinLookup:
        """The skin grid as per-cell bilinear polynomials in B (see :class:`SkinLookup`); the
        1 kHz contact model queries it directly."""
        a0, b0, d, na, nb, table = self._grid
        return SkinLookup(a0, b0, d, na, nb, table, self._R2, self._c2,
                          self.config.table_height_m)

    def skin_height_and_normal(self, xy: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Undeformed skin height z (B) at base positions ``xy`` (N, 2) and the outward unit
        normals (N, 3); the table top (normal +z) outside the body."""
        XY = np.asarray(xy, dtype=float).reshape(-1, 2)
        if len(XY) <= _SMALL_QUERY:
            v = self.skin_lookup.at(XY)
            z = v[:, 2].copy()
            n = v
            n[:, 2] = 1.0
        else:
            a, b = self._ab(XY)
            g = self._interp(np.column_stack([a, b]))
            c, s = self._R2[0, 0], self._R2[1, 0]
            n = np.empty((len(XY), 3))
            n[:, 0] = s * g[:, 2] - c * g[:, 1]  # minus the gradient in base x, y (R · ∇_ab)
            n[:, 1] = -s * g[:, 1] - c * g[:, 2]
            n[:, 2] = 1.0
            z = g[:, 0] + self.config.table_height_m
        n /= np.sqrt(np.einsum("ij,ij->i", n, n))[:, None]
        return z, n

    def skin_height(self, xy: ArrayLike) -> FloatArray:
        """Undeformed skin z (B) at base positions ``xy`` (N, 2), metres (table outside)."""
        return self.skin_height_and_normal(xy)[0]

    def skin_normal(self, xy: ArrayLike) -> FloatArray:
        """Outward unit skin normal (N, 3) in B at base positions ``xy`` (N, 2)."""
        return self.skin_height_and_normal(xy)[1]

    @cached_property
    def _mesh(self) -> tuple[FloatArray, NDArray[np.int32]]:
        v, t = _grid_mesh(self._body, self.config.mesh_resolution_m, skin_only=False)
        return tf.apply(self.T_B_M, v), t

    def surface_mesh(self) -> tuple[FloatArray, NDArray[np.int32]]:
        """The mannequin's skin as a triangle mesh in B: vertices (N, 3), triangles (M, 3)
        int32 (the torso's top and sides down to the table; the table itself is not in it)."""
        v, t = self._mesh
        return v.copy(), t.copy()

    def agar_outline(self) -> FloatArray:
        """The agar block's top corners on the skin (4, 3), B (for rendering/inspection)."""
        ac, bc = self.config.agar_center_m
        sa, sb = self.config.agar_size_m
        return np.array([self._surface_point_m(ac + da * sa / 2, bc + db * sb / 2)
                         for da, db in ((-1, -1), (1, -1), (1, 1), (-1, 1))])

    # --- tissue --------------------------------------------------------------------------
    def tissue(self, points_b: ArrayLike) -> TissueSample:
        """Tissue label, echogenicity and attenuation at undeformed points (N, 3) in B.

        One pass: the skin height only (no gradient), the class (air, tissue, agar) as a
        0/1/2 code and the three fields looked up from it, then the targets tested only at
        agar points, one target at a time (the first target containing a point wins)."""
        cfg = self.config
        P = np.asarray(points_b, dtype=float).reshape(-1, 3)
        a, b = self._ab(P[:, :2])
        z = P[:, 2] - cfg.table_height_m
        h = self._height_only(a, b)
        inside = (h > 1e-6) & (z <= h) & (z >= 0.0)
        ac, bc = cfg.agar_center_m
        sa, sb = cfg.agar_size_m
        agar = inside & (np.abs(a - ac) <= sa / 2) & (np.abs(b - bc) <= sb / 2) & (
            z >= h - cfg.agar_depth_m)
        code = inside.view(np.uint8) + agar.view(np.uint8)  # 0 air, 1 tissue, 2 agar
        lut_l, lut_e, lut_a = self._class_tables
        label = np.take(lut_l, code)
        echo = np.take(lut_e, code)
        att = np.take(lut_a, code)
        if len(self._lesion_c) and agar.any():
            idx = np.flatnonzero(agar)
            Q = P[idx]
            qx, qy, qz = Q[:, 0], Q[:, 1], Q[:, 2]
            r2 = self._lesion_r**2
            e_les = np.float32(cfg.lesion_echogenicity)
            a_les = np.float32(cfg.lesion_attenuation)
            for k in range(len(self._lesion_c) - 1, -1, -1):  # lowest k written last
                cx, cy, cz = self._lesion_c[k]
                d2 = (qx - cx) ** 2 + (qy - cy) ** 2 + (qz - cz) ** 2
                sel = idx[d2 <= r2[k]]
                if len(sel):
                    label[sel] = LESION_LABEL_BASE + k
                    echo[sel] = e_les
                    att[sel] = a_les
        return TissueSample(label=label, echogenicity=echo, attenuation_db_cm_mhz=att)

    @cached_property
    def _class_tables(self) -> tuple[NDArray[np.int16], NDArray[np.float32],
                                     NDArray[np.float32]]:
        """(label, echogenicity, attenuation) of the classes air, soft tissue, agar."""
        cfg = self.config
        return (np.array([AIR, SOFT_TISSUE, AGAR], np.int16),
                np.array([0.0, cfg.tissue_echogenicity, cfg.agar_echogenicity], np.float32),
                np.array([cfg.air_attenuation, cfg.tissue_attenuation, cfg.agar_attenuation],
                         np.float32))

    def _height_only(self, a: FloatArray, b: FloatArray) -> FloatArray:
        """Skin height above the table (N,) at mannequin (a, b): the first channel of
        :meth:`_interp` (bilinear in the grid, 0 outside it) without the gradient channels,
        by direct gathers for any N (faster than ``map_coordinates`` for the renderer's
        ~5000 points; equal to it within rounding, ~1e-17 m)."""
        a0, b0, d, na, nb, _ = self._grid
        inv = 1.0 / d
        fa = (a - a0) * inv
        fb = (b - b0) * inv
        ia = fa.astype(np.int64)
        ib = fb.astype(np.int64)
        ta = fa - ia
        tb = fb - ib
        outside = (fa < 0.0) | (fb < 0.0) | (fa >= na - 1) | (fb >= nb - 1)
        any_out = bool(outside.any())
        if any_out:
            ia = np.minimum(np.maximum(ia, 0), na - 2)
            ib = np.minimum(np.maximum(ib, 0), nb - 2)
        hk = self._grid_images[0].ravel()
        k = ib * na + ia
        ua = 1.0 - ta
        ub = 1.0 - tb
        v: FloatArray = (ua * ub) * np.take(hk, k)
        v += (ta * ub) * np.take(hk, k + 1)
        v += (ua * tb) * np.take(hk, k + na)
        v += (ta * tb) * np.take(hk, k + (na + 1))
        if any_out:
            v[outside] = 0.0
        return v

    # --- organs and atlas ----------------------------------------------------------------
    def _liver_m(self) -> tuple[FloatArray, NDArray[np.int32], FloatArray]:
        cfg = self.config
        a, b, depth = cfg.liver_center_m
        h, _, _ = self._generic.height(np.array([a]), np.array([b]))
        center = np.array([a, b, h[0] - depth])
        v, t = _ellipsoid_mesh(center, np.asarray(cfg.liver_semi_axes_m))
        # liver-like wedge: thicker on the patient's right (-x_M), thinner to the left
        rel = (v - center) / np.asarray(cfg.liver_semi_axes_m)
        v[:, 2] = center[2] + (v[:, 2] - center[2]) * (1.0 - 0.3 * rel[:, 0])
        return v, t, center

    @property
    def liver_pose_true(self) -> FloatArray:
        """``T_B_L``: the true liver frame (centre, mannequin axes) in B — evaluation only."""
        _, _, center = self._liver_m()
        return self.T_B_M @ tf.translation(center)

    def liver_mesh_b(self) -> SurfaceMesh:
        """The true liver surface in B — evaluation only."""
        v, t, _ = self._liver_m()
        return SurfaceMesh(vertices=tf.apply(self.T_B_M, v), triangles=t, frame="B")

    @property
    def S_A_M(self) -> FloatArray:
        """Similarity (4, 4) mapping mannequin coordinates M into the atlas frame A
        (``p_A = s·R·p_M + t``)."""
        ac = self.config.atlas
        S = tf.make(tf.rpy_to_matrix(*ac.rotation_rpy_rad), ac.translation_m)
        S[:3, :3] *= ac.scale
        return S

    @property
    def T_B_A_true(self) -> FloatArray:
        """The true atlas-to-base similarity (4, 4, includes the scale 1/s): ``p_B =
        T_B_A_true · p_A`` for the generic body — evaluation of registration only."""
        return self.T_B_M @ np.linalg.inv(self.S_A_M)

    @cached_property
    def _atlas(self) -> Atlas:
        ac = self.config.atlas
        generic = self._make_body(bumps=False, height_factor=ac.height_factor,
                                  width_factor=ac.width_factor)
        S = self.S_A_M
        sv, st = _grid_mesh(generic, ac.resolution_m, skin_only=True)
        lv, lt, _ = self._liver_m()
        organs = {"liver": SurfaceMesh(vertices=tf.apply(S, lv), triangles=lt, frame="A")}
        if ac.spleen:
            a, b = 0.10, 0.11
            h, _, _ = generic.height(np.array([a]), np.array([b]))
            pv, pt = _ellipsoid_mesh(np.array([a, b, 0.45 * h[0]]),
                                     np.array([0.03, 0.055, 0.03]))
            organs["spleen"] = SurfaceMesh(vertices=tf.apply(S, pv), triangles=pt, frame="A")
        keypoints: dict[str, FloatArray] = {}
        for name in LANDMARKS:
            a, b = self.config.landmarks_m[name]
            h, _, _ = generic.height(np.array([a]), np.array([b]))
            keypoints[name] = tf.apply(S, np.array([a, b, h[0]]))
        return Atlas(skin=SurfaceMesh(vertices=tf.apply(S, sv), triangles=st, frame="A"),
                     organs=organs, keypoints=keypoints, name="sim-generic-atlas")

    def atlas(self) -> Atlas:
        """The generic CT atlas (frame A): skin, liver (+ spleen), landmark positions."""
        return self._atlas
