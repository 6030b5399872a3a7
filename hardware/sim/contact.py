"""Probe–skin contact: an explicit unilateral penalty over the probe face and the tissue
compression field it causes.

The convex probe face is sampled at ``lateral_samples`` × ``elevation_samples`` points. The
coupling gel and the soft skin are taken to conform to the face's curvature, so the face acts
as its chord: the samples lie in the plane z_U = 0 across the footprint (U x) and the face's
elevation width (U y). At each sample i the indentation is the depth of the sample below the
undeformed skin along the local normal, ``δᵢ = (h(xᵢ, yᵢ) − zᵢ)·n_z``, and the sample pushes
back with

    fᵢ = max(0, kᵢ·δᵢ − dᵢ·(vᵢ·nᵢ))  along nᵢ (only where δᵢ > 0),

``kᵢ = k / samples`` (so a flat, square-on contact gives F = k·δ; agar-like k ≈ 1.2 N/mm),
``dᵢ = d / samples``, ``vᵢ`` the sample's velocity. Optional Coulomb friction (regularised
below ``friction_velocity_m_s``) opposes the tangential velocity. The force is the tissue's
force ON the probe, base frame, applied at the force-weighted centre of the touching samples.

Tissue compression: the skin under the face moves with it and the motion decays with depth,

    u(p) = −δ̄ · n · exp(−depth/λ) · w_lat(s) · w_elev(e) · errors.tissue_compression,

with δ̄ the mean indentation over the face (= elastic force / k), n the skin normal at the face
centre, depth = (c − p)·n below the face centre c, and weights equal to 1 over the face and
Gaussian beyond it. A point p of the deformed tissue holds the reference tissue at
``p − u(p)``. With ``tissue_compression = 0`` (the perfect error model) nothing moves.

An inserted needle adds its own field (:meth:`TissueContact.set_needle_loads`): the point
loads it puts on the tissue (cutting at the tip, friction along the shaft, from
:mod:`~autobiopsy.hardware.sim.needle_forces`) displace it by the regularised Kelvinlet of an
elastic medium, so the tissue round the tip — a target — moves a little along the needle.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from autobiopsy.hardware.sim.error_model import ErrorModel
from autobiopsy.hardware.sim.needle_forces import kelvinlet_displacement
from autobiopsy.hardware.sim.phantom import Phantom
from autobiopsy.model import Config
from autobiopsy.tool import ProbeGeometry

__all__ = ["ContactConfig", "ContactState", "TissueContact"]

FloatArray = NDArray[np.float64]


class ContactConfig(Config):
    """Contact and compression parameters (SI units).

    Attributes:
        stiffness_n_per_m: total contact stiffness k (agar ≈ 1200 N/m: a 15 mm punch on
            E ≈ 30 kPa, ν ≈ 0.49).
        damping_n_s_per_m: total contact damping d.
        friction_coefficient: Coulomb friction μ of the gel-lubricated skin (0 disables).
        friction_velocity_m_s: friction is regularised below this sliding speed.
        lateral_samples: face samples along U x (image columns).
        elevation_samples: face samples along U y.
        face_elevation_m: width of the probe face normal to the image plane.
        coupling_gap_m: a face point this close above the skin still couples (gel layer) for
            :meth:`TissueContact.footprint_contact`.
        compression_decay_m: λ, the depth over which the compression decays (1/e).
        lateral_falloff_m: Gaussian width of the compression beyond the face edges.
    """

    stiffness_n_per_m: float = Field(
        default=1200.0, gt=0, le=20_000,
        description="total contact stiffness k, N/m. At most 20 000 N/m (20 N/mm): several "
                    "times the stiffest soft tissue under a probe-sized face (agar ≈ 1.2 N/mm, "
                    "muscle and fat with E ≤ 200 kPa ≈ 4 N/mm); a stiffer 'skin' is not tissue, "
                    "and the 50 N force limit would be reached within 2.5 mm of indentation.")
    damping_n_s_per_m: float = Field(default=30.0, ge=0)
    friction_coefficient: float = Field(default=0.1, ge=0, le=2)
    friction_velocity_m_s: float = Field(default=0.005, gt=0)
    lateral_samples: int = Field(default=9, ge=2, le=64)
    elevation_samples: int = Field(default=3, ge=1, le=9)
    face_elevation_m: float = Field(default=0.015, gt=0, le=0.05)
    coupling_gap_m: float = Field(default=0.0005, ge=0, le=0.005)
    compression_decay_m: float = Field(default=0.030, gt=0)
    lateral_falloff_m: float = Field(default=0.015, gt=0)


@dataclass(frozen=True)
class ContactState:
    """Contact at one instant (base frame B, SI units).

    Attributes:
        force_b: (3,) true force of the tissue ON the probe (normal + friction), N.
        measured_force_b: (3,) ``force_b`` plus the force sensor noise
            (``errors.force_noise_sd_n`` per axis).
        in_contact: some part of the face indents the skin.
        indentation_m: signed indentation at the face centre along the skin normal, m
            (> 0 pressing in, < 0 the gap above the skin).
        mean_indentation_m: mean of the positive sample indentations over the face (= elastic
            force / k), m; drives the compression field.
        point_b: (3,) where the force acts (force-weighted centre of the touching samples; the
            face centre when out of contact).
        normal_b: (3,) outward skin normal under the face centre.
        contact_fraction: share of the face samples that indent the skin.
        probe_pose_b: (4, 4) true ``T_B_U`` this state was computed at.
    """

    force_b: FloatArray
    measured_force_b: FloatArray
    in_contact: bool
    indentation_m: float
    mean_indentation_m: float
    point_b: FloatArray
    normal_b: FloatArray
    contact_fraction: float
    probe_pose_b: FloatArray = field(repr=False)

    @property
    def normal_force_n(self) -> float:
        """Component of the true force along the skin normal, N (≥ 0)."""
        return float(self.force_b @ self.normal_b)


def _empty_state() -> ContactState:
    return ContactState(force_b=np.zeros(3), measured_force_b=np.zeros(3), in_contact=False,
                        indentation_m=-np.inf, mean_indentation_m=0.0, point_b=np.zeros(3),
                        normal_b=np.array([0.0, 0.0, 1.0]), contact_fraction=0.0,
                        probe_pose_b=np.eye(4))


class TissueContact:
    """Explicit penalty contact between the probe face and the phantom's skin.

    Args:
        phantom: the skin surface.
        probe: the probe geometry (footprint width).
        config: contact parameters.
        errors: the run's error model (``tissue_compression``, ``force_noise_sd_n``).
        rng: random stream of the force sensor noise.
    """

    def __init__(self, phantom: Phantom, probe: ProbeGeometry | None = None,
                 config: ContactConfig | None = None, errors: ErrorModel | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.phantom = phantom
        self.probe = probe if probe is not None else ProbeGeometry()
        self.config = cfg = config if config is not None else ContactConfig()
        self.errors = errors if errors is not None else ErrorModel()
        self._rng = rng if rng is not None else np.random.default_rng(0)
        half = self.probe.footprint_m / 2
        s = np.linspace(-half, half, cfg.lateral_samples)
        e = (np.linspace(-cfg.face_elevation_m / 2, cfg.face_elevation_m / 2,
                         cfg.elevation_samples) if cfg.elevation_samples > 1 else np.zeros(1))
        S, E = np.meshgrid(s, e, indexing="xy")
        self._samples_u = np.column_stack([S.ravel(), E.ravel(), np.zeros(S.size)])
        self._n = len(self._samples_u)
        # homogeneous face samples and, last, the face centre (contact_kernel.face_contact)
        self._samples_h = np.vstack([np.column_stack([self._samples_u, np.ones(self._n)]),
                                     (0.0, 0.0, 0.0, 1.0)])
        # [x, y, z, 1] ↦ [x, y, z, 1, f_a, f_b]: the points and their skin-grid coordinates
        self._lookup = phantom.skin_lookup
        self._to_grid = np.zeros((4, 6))
        self._to_grid[:, :4] = np.eye(4)
        self._to_grid[:, 4:6] = self._lookup.grid_map
        self._noise_buf = np.zeros((0, 3))
        self._noise_i = 0
        self._k_i = cfg.stiffness_n_per_m / self._n
        self._d_i = cfg.damping_n_s_per_m / self._n
        # compiled on first use; imported here, not with the module, so that loading a
        # profile (which reads ContactConfig) does not load numba
        from autobiopsy.hardware.sim.contact_kernel import face_contact

        self._face_contact = face_contact
        self._v = np.zeros(3)  # the step's velocities, reused (the kernel only reads them)
        self._w = np.zeros(3)
        self.state: ContactState = _empty_state()
        self._needle: tuple[FloatArray, FloatArray, float, float, float] | None = None

    # --- per step ------------------------------------------------------------------------
    def _indentation(self, points_b: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Indentation ``δ = (h − z)·n_z`` (N,) and unit skin normals (N, 3) below points
        (N, 3) in B."""
        v = self.phantom.skin_lookup.at(points_b[:, :2])
        z = v[:, 2].copy()
        v[:, 2] = 1.0  # (m_x, m_y, 1): the unnormalised normal
        inv = 1.0 / np.sqrt(np.vecdot(v, v))
        v *= inv[:, None]
        return (z - points_b[:, 2]) * inv, v

    def step(self, T_B_U_true: ArrayLike, velocity_b: ArrayLike, dt: float,
             angular_velocity_b: ArrayLike | None = None) -> ContactState:
        """Contact force for the probe at its true pose ``T_B_U_true`` moving with linear
        velocity ``velocity_b`` (m/s, of the face centre; ``angular_velocity_b`` rad/s adds
        the rotation's share at each sample). ``dt`` (s) is the step it will act over.
        Stores and returns the new :class:`ContactState`.

        Written for the 1 kHz loop: one compiled pass over the samples
        (:func:`~autobiopsy.hardware.sim.contact_kernel.face_contact`). With the skin's
        unnormalised normal ``mᵢ = (−∂z/∂x, −∂z/∂y, 1)``, ``nᵢ = mᵢ·sᵢ`` with
        ``sᵢ = 1/|mᵢ|``, the vertical gap ``eᵢ = h − zᵢ`` gives ``δᵢ = eᵢ·sᵢ`` and
        ``fᵢ = sᵢ·max(0, kᵢ·eᵢ − dᵢ·(mᵢ·vᵢ))`` (the same penalty as in the module
        docstring, as ``sᵢ > 0``). The returned state's arrays are views of one new array
        per step (nothing writes into them)."""
        del dt  # the penalty is memoryless; dt kept for models with state
        T = np.asarray(T_B_U_true, dtype=float)
        v = self._v
        v[:] = velocity_b
        w = self._w
        if angular_velocity_b is None:
            w[:] = 0.0
        else:
            w[:] = angular_velocity_b
        lk, cfg = self._lookup, self.config
        out = self._face_contact(T, self._samples_h, self._to_grid, lk.cells, lk.na, lk.nb,
                           lk.border_is_table, lk.table_z, v, w, self._k_i, self._d_i,
                           cfg.friction_coefficient, cfg.friction_velocity_m_s)
        n_touch = int(out[10])
        if n_touch == 0:
            self.state = ContactState(
                force_b=np.zeros(3), measured_force_b=self._noise(), in_contact=False,
                indentation_m=float(out[6]), mean_indentation_m=0.0, point_b=out[3:6],
                normal_b=out[7:10], contact_fraction=0.0, probe_pose_b=T)
            return self.state
        force = out[0:3]
        self.state = ContactState(
            force_b=force, measured_force_b=force + self._noise(), in_contact=True,
            indentation_m=float(out[6]), mean_indentation_m=float(out[11]),
            point_b=out[3:6], normal_b=out[7:10],
            contact_fraction=n_touch / self._n, probe_pose_b=T)
        return self.state

    def _noise(self) -> FloatArray:
        sd = self.errors.force_noise_sd_n
        if sd <= 0:
            return np.zeros(3)
        if self._noise_i >= len(self._noise_buf):  # draw in blocks: one call per 256 steps
            self._noise_buf = self._rng.normal(0.0, sd, (256, 3))
            self._noise_i = 0
        self._noise_i += 1
        return self._noise_buf[self._noise_i - 1]

    # --- queries on the current state ----------------------------------------------------
    def footprint_contact(self, lateral_u: ArrayLike) -> NDArray[np.bool_]:
        """Which lateral positions of the face (metres along U x, in the image plane) touch
        the skin (within the gel's ``coupling_gap_m``) at the current probe pose. Scan lines
        whose footprint does not couple are dark."""
        s = np.asarray(lateral_u, dtype=float).reshape(-1)
        T = self.state.probe_pose_b
        if not np.isfinite(self.state.indentation_m):
            return np.zeros(len(s), dtype=bool)
        pts = np.outer(s, T[:3, 0]) + T[:3, 3]
        delta, _ = self._indentation(pts)
        return delta > -self.config.coupling_gap_m

    def set_needle_loads(self, points_b: ArrayLike, forces_b: ArrayLike, *,
                         shear_modulus_pa: float, poisson_ratio: float,
                         radius_m: float) -> None:
        """The point forces (K, 3), N, that an inserted needle puts on the tissue at points
        (K, 3), B, m, and the tissue's elastic constants (shear modulus, Pa; Poisson ratio)
        and the loads' regularisation radius (m); :meth:`displacement` adds their field.
        No loads (K = 0) removes it."""
        P = np.asarray(points_b, dtype=float).reshape(-1, 3)
        F = np.asarray(forces_b, dtype=float).reshape(-1, 3)
        if len(P) == 0 or not np.any(F):
            self._needle = None
            return
        self._needle = (P, F, float(shear_modulus_pa), float(poisson_ratio), float(radius_m))

    def needle_displacement(self, points_b: ArrayLike) -> FloatArray:
        """The share of :meth:`displacement` (N, 3), m, due to the needle's loads (zeros
        without them)."""
        P = np.asarray(points_b, dtype=float).reshape(-1, 3)
        if self._needle is None:
            return np.zeros_like(P)
        lp, lf, g, nu, eps = self._needle
        return kelvinlet_displacement(P, lp, lf, g, nu, eps)

    def displacement(self, points_b: ArrayLike) -> FloatArray:
        """Tissue displacement (N, 3), m, at points (N, 3) of the deformed tissue (B) from the
        current probe compression and the needle's loads; the reference tissue at p is at
        ``p − u(p)``."""
        P = np.asarray(points_b, dtype=float).reshape(-1, 3)
        u = self.compression_displacement(P)
        if self._needle is not None:
            u += self.needle_displacement(P)
        return u

    def compression_displacement(self, P: FloatArray) -> FloatArray:
        """The probe's compression field (N, 3), m, at points (N, 3) in B."""
        st = self.state
        scale = self.errors.tissue_compression
        if not st.in_contact or scale <= 0 or st.mean_indentation_m <= 0:
            return np.zeros_like(P)
        cfg = self.config
        T = st.probe_pose_b
        c = T[:3, 3]
        n = st.normal_b
        rel = P - c
        # The same arithmetic as the plain expressions, written in place (fewer temporaries:
        # the renderer calls this on ~10^4 points per frame).
        mag = rel @ n
        np.negative(mag, out=mag)
        np.maximum(mag, 0.0, out=mag)  # depth below the face
        mag /= -cfg.compression_decay_m
        np.exp(mag, out=mag)
        mag *= st.mean_indentation_m * scale
        half = (self.probe.footprint_m / 2, cfg.face_elevation_m / 2)
        for k in (0, 1):  # lateral, elevational fall-off beyond the face
            t = rel @ T[:3, k]
            np.abs(t, out=t)
            t -= half[k]
            np.maximum(t, 0.0, out=t)
            t /= cfg.lateral_falloff_m
            np.square(t, out=t)
            np.negative(t, out=t)
            np.exp(t, out=t)
            if k == 0:
                w = t
            else:
                w *= t
        mag *= w
        return mag[:, None] * (-n)[None, :]

    def deformed(self, points_ref: ArrayLike, iterations: int = 6) -> FloatArray:
        """Where reference (undeformed) tissue points (N, 3) are now: solves
        ``p = r + u(p)`` by fixed-point iteration (a contraction: |∇u| ≈ δ/λ < 1)."""
        R = np.asarray(points_ref, dtype=float).reshape(-1, 3)
        p = R.copy()
        for _ in range(iterations):
            p = R + self.displacement(p)
        return p

    def reset(self) -> None:
        """Forget the contact state (no contact) and any needle loads."""
        self.state = _empty_state()
        self._needle = None
