"""The simulated patient assembled: :class:`Phantom` puts the body, its skin grid, the landmark
markers, the tissue map, the targets and the atlas of a
:class:`~autobiopsy.hardware.sim.phantom.config.PhantomConfig` together for one seed.
Everything it returns is in the robot base frame B (metres) unless it says otherwise.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autobiopsy import transforms as tf
from autobiopsy.devices import TrueLesion
from autobiopsy.errors import ConfigError
from autobiopsy.hardware.sim.phantom.atlas import atlas_similarity, build_atlas, liver_mesh_m
from autobiopsy.hardware.sim.phantom.body import Placement, grid_mesh, make_body
from autobiopsy.hardware.sim.phantom.config import LANDMARKS, PhantomConfig, seeded_rng
from autobiopsy.hardware.sim.phantom.lesions import place_lesions
from autobiopsy.hardware.sim.phantom.skin import SkinLookup, skin_lookup
from autobiopsy.hardware.sim.phantom.tissue import TissueMap, TissueSample
from autobiopsy.model import Atlas, SurfaceMesh

__all__ = ["Phantom"]

FloatArray = NDArray[np.float64]


class Phantom:
    """The mannequin + agar + targets built from a :class:`PhantomConfig` and a seed.

    Args:
        config: geometry and tissue parameters.
        seed: seeds the bumps (stream ``phantom/bumps``; ``config.bump_seed`` instead when
            set), target placement (``phantom/lesions``, unless the config gives the targets)
            and marker placement (``phantom/markers``).
        keypoint_placement_sd_m: SD of each marker's offset from its anatomical landmark along
            the skin (``errors.keypoint_placement_sd_m``).

    Attributes:
        placement: where the mannequin frame M lies in B; ``T_B_M`` the same as a matrix.
        skin_lookup: the skin grid's interpolator (the 1 kHz contact model queries it).
        landmarks, markers, marker_normals, marker_colors: per landmark name, the anatomical
            skin point, the marker disc's centre and normal, and its colour (RGB).
        lesions: the foam targets (centres in the undeformed tissue, B).
    """

    def __init__(self, config: PhantomConfig | None = None, seed: int = 0,
                 keypoint_placement_sd_m: float = 0.0) -> None:
        self.config = cfg = config if config is not None else PhantomConfig()
        self.seed = seed
        self.placement = Placement.of(cfg)
        self.T_B_M = self.placement.T_B_M
        missing = [k for k in LANDMARKS if k not in cfg.landmarks_m or k not in cfg.marker_colors]
        if missing:
            raise ConfigError([f"phantom: landmarks_m and marker_colors need {missing}"])
        self._body = make_body(cfg, seed if cfg.bump_seed is None else cfg.bump_seed,
                               bumps=True)
        self._generic = make_body(cfg, seed, bumps=False)
        self.skin_lookup: SkinLookup = skin_lookup(self._body, cfg.surface_grid_m,
                                                   self.placement)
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
        self.lesions: list[TrueLesion] = place_lesions(cfg, seed, self._surface_point_m)
        self._tissue = TissueMap(cfg, self.placement, self.skin_lookup, self.lesions)

    # --- frames --------------------------------------------------------------------------
    def to_mannequin(self, points_b: ArrayLike) -> FloatArray:
        """Points (N, 3) from B into the mannequin frame M (z above the table)."""
        P = np.asarray(points_b, dtype=float).reshape(-1, 3)
        return tf.apply(tf.inverse(self.T_B_M), P)

    def _ab(self, xy: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Mannequin (a, b) of base positions (N, 2) (see :meth:`Placement.to_ab`)."""
        return self.placement.to_ab(xy)

    # --- skin ----------------------------------------------------------------------------
    def _heights_m(self, ab: FloatArray) -> FloatArray:
        """Skin heights above the table (N,) at mannequin positions ``ab`` (N, 2)."""
        return self.skin_lookup.height_above_table_m(ab[:, 0], ab[:, 1])

    def _surface_point_m(self, a: float, b: float) -> FloatArray:
        """Skin point (B) above mannequin coordinates (a, b), as :meth:`skin_height` sees it."""
        h = self._heights_m(np.array([[a, b]]))
        return tf.apply(self.T_B_M, np.array([a, b, h[0]]))

    def _sticker(self, a: float, b: float) -> tuple[FloatArray, FloatArray]:
        """Centre (B) and normal of a flat marker disc stuck on the skin at (a, b): the disc
        rests on the skin at its rim, so over a dimple (the navel) it bridges it."""
        r = self.config.marker_radius_m
        ang = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
        rim = np.column_stack([a + r * np.cos(ang), b + r * np.sin(ang)])
        h = self._heights_m(np.vstack([[a, b], rim]))
        n_local = np.array([-(h[1:] * np.cos(ang)).sum(), -(h[1:] * np.sin(ang)).sum(),
                            6.0 * r])  # plane fit through the rim: slope = 2·Σh·cos/(12·r)
        n_local /= np.linalg.norm(n_local)
        z = max(h[0], float(h[1:].mean()))
        centre = tf.apply(self.T_B_M, np.array([a, b, z]))
        return centre, self.T_B_M[:3, :3] @ n_local

    def skin_height_and_normal(self, xy: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Undeformed skin height z (B) at base positions ``xy`` (N, 2) and the outward unit
        normals (N, 3); the table top (normal +z) outside the body."""
        XY = np.asarray(xy, dtype=float).reshape(-1, 2)
        n = self.skin_lookup.at(XY)
        z = n[:, 2].copy()
        n[:, 2] = 1.0
        n /= np.sqrt(np.einsum("ij,ij->i", n, n))[:, None]
        return z, n

    def skin_height(self, xy: ArrayLike) -> FloatArray:
        """Undeformed skin z (B) at base positions ``xy`` (N, 2), metres (table outside)."""
        return self.skin_lookup.height(np.asarray(xy, dtype=float).reshape(-1, 2))

    def skin_normal(self, xy: ArrayLike) -> FloatArray:
        """Outward unit skin normal (N, 3) in B at base positions ``xy`` (N, 2)."""
        return self.skin_height_and_normal(xy)[1]

    @cached_property
    def _mesh(self) -> tuple[FloatArray, NDArray[np.int32]]:
        v, t = grid_mesh(self._body, self.config.mesh_resolution_m, skin_only=False)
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
        """Tissue label, echogenicity and attenuation at undeformed points (N, 3) in B (see
        :meth:`TissueMap.sample`)."""
        return self._tissue.sample(points_b)

    # --- organs and atlas ----------------------------------------------------------------
    @property
    def liver_pose_true(self) -> FloatArray:
        """``T_B_L``: the true liver frame (centre, mannequin axes) in B — evaluation only."""
        _, _, center = liver_mesh_m(self.config, self._generic)
        return self.T_B_M @ tf.translation(center)

    def liver_mesh_b(self) -> SurfaceMesh:
        """The true liver surface in B — evaluation only."""
        v, t, _ = liver_mesh_m(self.config, self._generic)
        return SurfaceMesh(vertices=tf.apply(self.T_B_M, v), triangles=t, frame="B")

    @property
    def S_A_M(self) -> FloatArray:
        """Similarity (4, 4) mapping mannequin coordinates M into the atlas frame A
        (``p_A = s·R·p_M + t``)."""
        return atlas_similarity(self.config.atlas)

    @property
    def T_B_A_true(self) -> FloatArray:
        """The true atlas-to-base similarity (4, 4, includes the scale 1/s): ``p_B =
        T_B_A_true · p_A`` for the generic body — evaluation of registration only."""
        return self.T_B_M @ np.linalg.inv(self.S_A_M)

    @cached_property
    def _atlas(self) -> Atlas:
        return build_atlas(self.config, self._generic, own_body=self._body)

    def atlas(self) -> Atlas:
        """The CT atlas (frame A): skin, liver (+ spleen), landmark positions; generic, or of
        the phantom's own shape with ``atlas.own_shape``."""
        return self._atlas
