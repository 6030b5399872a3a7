"""B-mode image formation for a convex probe: a fast convolution model in the scan-line domain.

No pybullet here: :class:`BModeSimulator` renders a frame from a tissue function and a probe
pose, so it works with or without a simulated world (the DETECTION benchmarks use it with a
bare :class:`~autobiopsy.hardware.sim.phantom.Phantom`).

Image formation (see ``docs/simulation.md``, "Ultrasound image formation"):

1. Scan lines of a convex array: the apex (centre of curvature) lies ``radius_m`` behind the
   face centre, on the probe axis; line ``i`` leaves the face at angle ``θ_i`` and sample ``j``
   lies ``r_j`` beyond the face along it. Frame U: origin at the face centre, z into tissue,
   x lateral, y elevation.
2. Tissue (echogenicity, attenuation, air) is sampled on a coarser copy of that grid at a few
   elevational offsets across the slice thickness and averaged (partial volume), at the
   *reference* tissue coordinates ``p − displacement(p)`` so compression moves the echoes.
   Adaptively: at the corners of blocks of nodes first, then at every node of the blocks
   whose corners disagree or that meet the surface of a target passed to ``render``.
3. Speckle: a fixed complex Gaussian scatterer field, looked up through a hash of the integer
   voxel coordinates of the reference point (so the same tissue always gives the same speckle,
   without storing a grid), times the echogenicity amplitude.
4. A separable Gaussian point-spread function (axial σ, lateral σ at the focus, constant in
   angle so the beam widens with depth), then the envelope.
5. Round-trip attenuation accumulated along each line (shadowing behind attenuating targets,
   enhancement behind weakly attenuating ones), time-gain compensation for a nominal tissue,
   total blocking behind air, and coupling: lines whose face position is out of contact are
   dark.
6. Additive electronic noise, 50 dB log compression, then scan conversion to the Cartesian
   image with precomputed ``cv2.remap`` tables.

Output geometry is that of :class:`autobiopsy.model.UltrasoundFrame`: pixel ``(x, y)`` lies at
lateral ``(x − 256)·Sx`` and depth ``y·Sy`` in U. Pixels no scan line covers are 0.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Sequence
from typing import Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from autobiopsy.devices import NeedleTruth
from autobiopsy.errors import ConfigError
from autobiopsy.hardware.sim.config import BModeSettings
from autobiopsy.hardware.sim.error_model import UltrasoundNoise
from autobiopsy.tool import ProbeGeometry

__all__ = [
    "BModeSettings",
    "BModeSimulator",
    "DisplacementFn",
    "FootprintFn",
    "PointLike",
    "SphereLike",
    "TissueFn",
    "TissueLike",
]

F32 = np.ndarray  # float32 arrays (cv2 returns untyped arrays)


class TissueLike(Protocol):
    """What a tissue function returns for N points (``Phantom.tissue``'s ``TissueSample``).

    Attributes:
        label: (N,) integer labels: 0 air, 1 soft tissue, 2 agar, 10 + k lesion k.
        echogenicity: (N,) linear backscatter amplitude factor (soft tissue ≈ 1).
        attenuation_db_cm_mhz: (N,) attenuation coefficient, dB/(cm·MHz).
    """

    @property
    def label(self) -> np.ndarray: ...

    @property
    def echogenicity(self) -> np.ndarray: ...

    @property
    def attenuation_db_cm_mhz(self) -> np.ndarray: ...


class SphereLike(Protocol):
    """A compact structure's bounding sphere (``TrueLesion`` fits): the adaptive sampling
    queries every node near it.

    Attributes:
        center: (3,) centre in the base frame B, metres (reference, undeformed tissue).
        radius_m: radius, metres.
    """

    @property
    def center(self) -> np.ndarray: ...

    @property
    def radius_m(self) -> float: ...


class PointLike(Protocol):
    """A point reflector (a calibration bead or crossed wire): a strong specular echo whose
    image is the system's PSF at its position, with no speckle inside.

    Attributes:
        center: (3,) position in the base frame B, metres (reference, undeformed tissue).
        amplitude: echo amplitude relative to unit-echogenicity tissue's RMS amplitude (so
            20·log10(amplitude) dB above the tissue's mean level, in the image plane).
    """

    @property
    def center(self) -> np.ndarray: ...

    @property
    def amplitude(self) -> float: ...


TissueFn = Callable[[np.ndarray], TissueLike]
"""``tissue_fn(points_b (N, 3) metres) -> TissueLike`` at reference (undeformed) positions."""
DisplacementFn = Callable[[np.ndarray], np.ndarray]
"""``displacement_fn(points_b (N, 3)) -> (N, 3)`` metres; point p shows tissue at p − u(p)."""
FootprintFn = Callable[[np.ndarray], np.ndarray]
"""``footprint_fn(lateral_u (K,) metres) -> (K,) bool``: face positions touching the skin."""


# --- hashing of integer voxel coordinates ---------------------------------------------------
_P1, _P2, _P3 = np.uint32(73856093), np.uint32(19349663), np.uint32(83492791)
_OFFSET = 65536.0  # voxel offset so truncation is floor for |p| < 13 m at 0.2 mm voxels
_TABLE_BITS = 12
_BLOCK_SLACK_M = 0.25e-3  # extra radius of a block's bounding ball (see _build_grid)


def _mix(h: NDArray[np.uint32]) -> NDArray[np.uint32]:
    """In-place 32-bit avalanche (lowbias32 finaliser)."""
    h ^= h >> np.uint32(16)
    h *= np.uint32(0x7FEB352D)
    h ^= h >> np.uint32(15)
    h *= np.uint32(0x846CA68B)
    h ^= h >> np.uint32(16)
    return h


def _hash3(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> NDArray[np.uint32]:
    """32-bit hash of integer voxel coordinates given as three same-shape integer arrays
    (wrapped to 32 bits; contiguous arrays are fastest)."""
    def u32(a: np.ndarray) -> NDArray[np.uint32]:
        return a.view(np.uint32) if a.dtype == np.int32 else a.astype(np.uint32)

    h = u32(ix) * _P1
    h ^= u32(iy) * _P2
    h ^= u32(iz) * _P3
    h ^= np.uint32(seed & 0xFFFFFFFF)
    return _mix(h)


def _spheres(targets: Sequence[SphereLike]) -> np.ndarray | None:
    """(K, 4) centres (m) and radii (m) of ``targets``; None when there are none."""
    if not targets:
        return None
    return np.array([[*np.asarray(t.center, dtype=np.float64).reshape(3), float(t.radius_m)]
                     for t in targets])


def _gauss_kernel(sd: float) -> F32:
    """Normalised 1-D Gaussian kernel with standard deviation ``sd`` samples (≥ 3 taps)."""
    half = max(1, int(np.ceil(3.0 * sd)))
    x = np.arange(-half, half + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / max(sd, 1e-6)) ** 2)
    return (k / k.sum()).astype(np.float32)


class BModeSimulator:
    """Renders 512 × 512 B-mode frames of a convex probe.

    Args:
        probe: probe geometry (radius, sector angle, depth, slice thickness, footprint).
        noise: the error model's ultrasound terms (speckle on/off, noise floor, echo clutter).
        seed: fixes the scatterer field, the clutter field and the noise sequence.
        shape: output (height, width) in pixels.
        spacing_mm: output pixel size (Sx lateral, Sy axial) in millimetres.
        settings: imaging parameters; defaults are C5-2-like at 3.5 MHz.

    Building precomputes the scan-line grid and the remap tables (a few ms); ``render`` then
    costs a few ms per frame.
    """

    def __init__(
        self,
        probe: ProbeGeometry | None = None,
        noise: UltrasoundNoise | None = None,
        seed: int = 0,
        shape: tuple[int, int] = (512, 512),
        spacing_mm: tuple[float, float] = (0.2, 0.2),
        settings: BModeSettings | None = None,
    ) -> None:
        self.probe = probe if probe is not None else ProbeGeometry()
        self.noise = noise if noise is not None else UltrasoundNoise()
        self.settings = settings if settings is not None else BModeSettings()
        self.seed = int(seed)
        self.shape = (int(shape[0]), int(shape[1]))
        self.spacing_mm = (float(spacing_mm[0]), float(spacing_mm[1]))
        s = self.settings
        dl, ds = s.tissue_decimation
        if dl < 1 or ds < 1 or s.n_lines % dl or s.n_samples % ds:
            raise ConfigError([f"tissue_decimation {s.tissue_decimation} must divide "
                               f"(n_lines, n_samples) = ({s.n_lines}, {s.n_samples})"])
        self._rng = np.random.default_rng(np.random.SeedSequence([self.seed & 0xFFFFFFFF, 7]))
        #: share of coarse nodes whose tissue was queried in the last render (adaptive).
        self.last_query_fraction = 1.0
        self._build_grid()
        self._build_speckle()
        self._build_remap()
        self._build_noise()

    # --- precomputation -----------------------------------------------------------------
    def _build_grid(self) -> None:
        s, p = self.settings, self.probe
        L, S = s.n_lines, s.n_samples
        half = p.field_of_view_rad / 2.0
        self.line_angles = np.linspace(-half, half, L)
        self.d_theta = float(self.line_angles[1] - self.line_angles[0])
        self.sample_depths = np.linspace(0.0, p.depth_m, S)
        self.d_r = float(self.sample_depths[1] - self.sample_depths[0])
        R = p.radius_m
        #: lateral position (m, along U x) where each line leaves the face.
        self.line_lateral_m = R * np.sin(self.line_angles)
        self._fine_u = self._grid_points(np.arange(L, dtype=float), np.arange(S, dtype=float))
        dl, ds = s.tissue_decimation
        self._coarse_shape = (L // dl, S // ds)
        # Coarse grid at the fine-grid fractional indices cv2.resize maps its centres to.
        li = (np.arange(L // dl) + 0.5) * dl - 0.5
        si = (np.arange(S // ds) + 0.5) * ds - 0.5
        coarse = self._grid_points(li, si)
        n = s.elevation_samples
        t = p.elevation_thickness_m
        self.elevation_offsets_m = (np.arange(n) + 0.5) / n * t - t / 2.0 if n > 1 else np.zeros(1)
        # In-plane supersampling: at every elevation level, two samples a quarter of a coarse
        # cell either side of the node (diagonals alternating between levels, a rotated-grid
        # pattern). Averaging them anti-aliases tissue boundaries in the image plane, and the
        # pair being symmetric at each level keeps an out-of-plane target unbiased in-plane.
        subs: list[np.ndarray] = []
        for k in range(n):
            for sign in ((1.0, -1.0) if s.in_plane_supersampling else (0.0,)):
                diag = 1.0 if k % 2 == 0 else -1.0
                pts = self._grid_points(li + sign * 0.25 * dl, si + sign * diag * 0.25 * ds)
                pts[:, 1] = self.elevation_offsets_m[k]
                subs.append(pts)
        self._n_sub = len(subs)
        stack = np.stack(subs)
        bl, bs = s.uniform_block
        self._adaptive = bl * bs > 1
        if self._adaptive:
            Lc, Sc = L // dl, S // ds
            nI, nJ = -(-Lc // bl), -(-Sc // bs)
            ci = (np.arange(nI + 1) * bl - 0.5 + 0.5) * dl - 0.5  # block edges, fine index
            cj = (np.arange(nJ + 1) * bs - 0.5 + 0.5) * ds - 0.5
            corners = self._grid_points(ci, cj)
            cstack = np.repeat(corners[None], n, axis=0)
            cstack[:, :, 1] = self.elevation_offsets_m[:, None]
            self._corner_shape = (nI + 1, nJ + 1)
            self._corner_u = np.ascontiguousarray(cstack.reshape(-1, 1, 3))
            self._corner_centre_u = np.ascontiguousarray(corners.reshape(-1, 1, 3))
            # block index (row-major over the (nI, nJ) blocks) of every coarse node
            bi = np.arange(Lc) // bl
            bj = np.arange(Sc) // bs
            self._node_block = (bi[:, None] * nJ + bj[None, :]).ravel()
            # Each block's bounding box in U, in the block's own axes (lateral t, along the
            # mid line r, elevation y): the block is the annular sector between its edge
            # lines and edge depths across the elevation levels, and every sub-sample of its
            # nodes lies inside it. Half-sizes have 0.25 mm of slack (float rounding, and the
            # displacement's curvature between corners).
            th = self.line_angles[0] + ci * self.d_theta
            rho = R + cj * self.d_r
            th_m = 0.5 * (th[:-1] + th[1:])[:, None] * np.ones((1, nJ))
            h = 0.5 * (th[1:] - th[:-1])[:, None]
            r0, r1 = rho[None, :-1], rho[None, 1:]
            s_lo, s_hi = r0 * np.cos(h), r1 * np.ones_like(h)
            s_mid = 0.5 * (s_lo + s_hi)
            centre = np.stack([np.sin(th_m) * s_mid, np.zeros_like(th_m),
                               np.cos(th_m) * s_mid - R], axis=-1).reshape(-1, 3)
            # t = (cos θ, 0, −sin θ), r = (sin θ, 0, cos θ), y = (0, 1, 0) at the mid line θ
            half_box = np.stack([np.broadcast_to(r1 * np.sin(h), th_m.shape),
                                 0.5 * (s_hi - s_lo),
                                 np.full(th_m.shape, np.abs(self.elevation_offsets_m).max())],
                                axis=-1).reshape(-1, 3)
            self._box_centre_u = centre.reshape(nI, nJ, 3)
            self._box_cos = np.cos(th_m)
            self._box_sin = np.sin(th_m)
            self._box_half_m = (half_box + _BLOCK_SLACK_M).T.reshape(3, nI, nJ)
            #: block edges: angles of the edge lines (rad) and radii of the edge depths (m).
            self._block_edges = (th.tolist(), rho.tolist())
        # (n_sub·Nc, 1, 3) float64, sub-sample-major, and (Nc, 1, 3) in the image plane (the
        # layout cv2.transform wants: a transposed numpy matmul is ~50x slower).
        self._coarse_u = np.ascontiguousarray(stack.reshape(-1, 1, 3))
        self._coarse_centre_u = np.ascontiguousarray(coarse.reshape(-1, 1, 3))
        # Distance along each (coarse) line from the convex face to the plane z_U = 0.
        th_c = self.line_angles[0] + li * self.d_theta
        self._recess_c = R * (1.0 - np.cos(th_c)) / np.cos(th_c)
        self._coarse_depth = np.repeat(
            (si * self.d_r)[None, :], L // dl, axis=0).astype(np.float32)
        # TGC (dB, round trip) per fine sample, applied on the coarse grid.
        self._tgc_db_coarse = (2.0 * s.tgc_db_cm_mhz * s.frequency_mhz
                               * self._coarse_depth * 100.0).astype(np.float32)

    def _grid_points(self, line_idx: np.ndarray, sample_idx: np.ndarray) -> np.ndarray:
        """U-frame points (len(line_idx)·len(sample_idx), 3) of fractional grid indices."""
        R = self.probe.radius_m
        th = self.line_angles[0] + line_idx * self.d_theta
        rr = R + sample_idx * self.d_r
        x = np.sin(th)[:, None] * rr[None, :]
        z = np.cos(th)[:, None] * rr[None, :] - R
        pts = np.zeros((len(line_idx), len(sample_idx), 3))
        pts[..., 0] = x
        pts[..., 2] = z
        return pts.reshape(-1, 3)

    def _build_speckle(self) -> None:
        s = self.settings
        L, S = s.n_lines, s.n_samples
        rng = np.random.default_rng(np.random.SeedSequence([self.seed & 0xFFFFFFFF, 11]))
        table = (rng.standard_normal((1 << _TABLE_BITS, 2)) / np.sqrt(2.0)).astype(np.float32)
        # PSF in samples: axial along a line, lateral in line units (constant angle).
        self._k_ax = _gauss_kernel(s.axial_psf_sd_m / self.d_r)
        sd_theta = s.lateral_psf_sd_m / (self.probe.radius_m + s.focus_depth_m)
        self._k_lat = _gauss_kernel(sd_theta / self.d_theta)
        # Normalise so unit-echogenicity speckle has unit mean power after the PSF.
        gain = float(np.sum(self._k_ax.astype(np.float64) ** 2)
                     * np.sum(self._k_lat.astype(np.float64) ** 2))
        table /= np.float32(np.sqrt(gain))
        self._table_re = np.ascontiguousarray(table[:, 0])
        self._table_im = np.ascontiguousarray(table[:, 1])
        self._fine_u32 = self._fine_u.astype(np.float32).reshape(L * S, 1, 3)
        self._fine_x = self._fine_u[:, 0].copy()
        self._fine_z = self._fine_u[:, 2].copy()

    def _build_remap(self) -> None:
        H, W = self.shape
        sx, sy = self.spacing_mm[0] * 1e-3, self.spacing_mm[1] * 1e-3
        R = self.probe.radius_m
        xs = (np.arange(W) - W / 2.0) * sx
        zs = np.arange(H) * sy
        X, Z = np.meshgrid(xs, zs)
        rho = np.hypot(X, Z + R)
        theta = np.arctan2(X, Z + R)
        col = (rho - R) / self.d_r  # sample index
        row = (theta - self.line_angles[0]) / self.d_theta  # line index
        L, S = self.settings.n_lines, self.settings.n_samples
        inside = (col >= 0) & (col <= S - 1) & (row >= 0) & (row <= L - 1)
        self.sector_mask = inside
        col = np.where(inside, col, -10.0).astype(np.float32)
        row = np.where(inside, row, -10.0).astype(np.float32)
        # Float maps: as fast as fixed-point ones here, and exact.
        self._map1, self._map2 = col, row

    def _build_noise(self) -> None:
        L, S = self.settings.n_lines, self.settings.n_samples
        db = self.noise.electronic_noise_db
        self._noise_bank: F32 | None = None
        if db is None:
            return
        # Noise amplitude relative to white: complex Gaussian with power 10^(db/10) of white.
        white = self._white_power()
        sd = np.sqrt(white * 10.0 ** (db / 10.0) / 2.0)
        bank = self._rng.standard_normal(3 * L * S).astype(np.float32)
        self._noise_bank = (bank * np.float32(sd)).astype(np.float32)

    def _white_power(self) -> float:
        return float(10.0 ** (-self.settings.tissue_level_db / 10.0))

    # --- rendering ----------------------------------------------------------------------
    def render(
        self,
        tissue_fn: TissueFn,
        T_B_U: np.ndarray,
        displacement_fn: DisplacementFn | None = None,
        footprint_fn: FootprintFn | None = None,
        needle: NeedleTruth | np.ndarray | None = None,
        targets: Sequence[SphereLike] = (),
        points: Sequence[PointLike] = (),
    ) -> np.ndarray:
        """One B-mode frame (H, W) uint8 from the probe at ``T_B_U`` (4 × 4, metres).

        Args:
            tissue_fn: tissue at reference positions, base frame B.
            T_B_U: true probe pose in the base frame.
            displacement_fn: tissue displacement (B, metres) under the probe; None: rigid.
            footprint_fn: which lateral face positions touch the skin; None: coupling is
                decided by the tissue under the face (air there means no contact).
            needle: the physical needle (base frame): a :class:`NeedleTruth` (a straight
                segment from its base to its tip) or its bent shape as a polyline (N, 3) from
                the skin entry to the tip; drawn where it is near the slice, brightest where
                the beam meets it at right angles.
            targets: bounding spheres (B, reference positions) of the tissue's compact
                structures, e.g. ``Phantom.lesions``: the adaptive sampling queries every
                node of each block that reaches one, so a target smaller than a block is
                imaged as with full sampling. Empty: blocks are judged by their corners.
            points: point reflectors (calibration beads): each adds the PSF at its position,
                weighted by the elevation beam at its offset from the slice (see
                :meth:`_point_echoes`).
        """
        s = self.settings
        L, S = s.n_lines, s.n_samples
        T = np.asarray(T_B_U, dtype=np.float64)
        M = np.ascontiguousarray(T[:3, :4])

        # 1. Coarse grid: displacement (image plane) and tissue across the slice.
        centre_b = cv2.transform(self._coarse_centre_u, M).reshape(-1, 3)
        u_c: np.ndarray | None = None
        if displacement_fn is not None:
            u_c = np.asarray(displacement_fn(centre_b), dtype=np.float64).reshape(-1, 3)
        power_c, att_c, air_c = self._sample_tissue(tissue_fn, M, u_c, displacement_fn,
                                                    _spheres(targets))
        if self.noise.echo_clutter > 0 and s.clutter_probability > 0:
            ref = centre_b if u_c is None else centre_b - u_c
            power_c *= self._clutter(ref).reshape(power_c.shape)

        # 2. Amplitude gain on the coarse grid, then everything smooth to the fine grid.
        gain_c = self._gain(att_c, air_c, footprint_fn is not None)
        size = (S, L)
        echo_f = cv2.resize(cv2.sqrt(power_c), size, interpolation=cv2.INTER_LINEAR)
        gain_f: np.ndarray = cv2.resize(gain_c, size, interpolation=cv2.INTER_LINEAR)
        if footprint_fn is not None:
            coupled = np.asarray(footprint_fn(self.line_lateral_m), dtype=bool).reshape(L)
            gain_f *= coupled.astype(np.float32)[:, None]

        # 3. Scatterers at the reference position of every fine sample, × echo amplitude.
        re: np.ndarray
        im: np.ndarray
        if self.noise.speckle:
            re, im = self._scatterers(M, u_c)
            re *= echo_f
            im *= echo_f
        else:
            re, im = echo_f, np.zeros_like(echo_f)
        if points:
            re = re + self._point_echoes(T, points, displacement_fn)
        if needle is not None:
            w = self._needle_weight(T, needle)
            if w is not None:
                re = re + np.float32(s.needle_echogenicity) * w
                if s.needle_shadow > 0:
                    # Share of the beam the needle blocks behind it (not at it): the needle
                    # weight met so far along the line, relative to a square crossing.
                    met = np.cumsum(w, axis=1, dtype=np.float32) - w
                    met *= np.float32(self.d_r / (2.5066 * s.needle_radius_m))
                    gain_f *= 1.0 - np.float32(s.needle_shadow) * np.minimum(met, 1.0)

        # 4. PSF, gain, electronic noise, envelope power.
        re = cv2.sepFilter2D(re, cv2.CV_32F, self._k_ax, self._k_lat,
                             borderType=cv2.BORDER_REFLECT)
        im = cv2.sepFilter2D(im, cv2.CV_32F, self._k_ax, self._k_lat,
                             borderType=cv2.BORDER_REFLECT)
        re *= gain_f
        im *= gain_f
        if self._noise_bank is not None:
            n = L * S
            o1, o2 = self._rng.integers(0, len(self._noise_bank) - n, size=2)
            re += self._noise_bank[o1:o1 + n].reshape(L, S)
            im += self._noise_bank[o2:o2 + n].reshape(L, S)
        power = cv2.add(cv2.multiply(re, re), cv2.multiply(im, im))

        # 5. Log compression and scan conversion.
        return self._log_and_convert(power)

    def _sample_tissue(
        self, tissue_fn: TissueFn, M: np.ndarray, u_c: np.ndarray | None,
        displacement_fn: DisplacementFn | None = None, spheres: np.ndarray | None = None,
    ) -> tuple[F32, F32, NDArray[np.bool_]]:
        """Mean echo power, mean attenuation (dB/cm/MHz) and air mask on the coarse grid,
        averaged over the sub-samples across the slice (partial volume) and in the plane.
        ``spheres``: (K, 4) target centres (B, m) and radii (m) for the adaptive sampling."""
        Lc, Sc = self._coarse_shape
        n = Lc * Sc
        if self._adaptive:
            uniform, values = self._uniform_blocks(tissue_fn, M, displacement_fn, spheres)
            nb = self._node_block
            # np.take: several times faster than fancy indexing for these gathers.
            power, att, air = self._combine(*(np.take(v, nb)[None] for v in values))
            idx = np.flatnonzero(~np.take(uniform, nb))
        else:
            power = np.empty((1, n), np.float32)
            att = np.empty((1, n), np.float32)
            air = np.empty((1, n), bool)
            idx = np.arange(n)
        self.last_query_fraction = len(idx) / n
        if len(idx):
            n_sub = self._n_sub
            sub = np.take(self._coarse_u.reshape(n_sub, n, 3), idx, axis=1).reshape(-1, 1, 3)
            pts = cv2.transform(sub, M).reshape(n_sub, len(idx), 3)
            if u_c is not None:
                pts -= np.take(u_c, idx, axis=0)[None]
            t = tissue_fn(pts.reshape(-1, 3))
            p_q, a_q, air_q = self._combine(*(np.asarray(v).reshape(n_sub, -1) for v in (
                t.label, t.echogenicity, t.attenuation_db_cm_mhz)))
            np.put(power, idx, p_q)
            np.put(att, idx, a_q)
            np.put(air, idx, air_q)
        return power.reshape(Lc, Sc), att.reshape(Lc, Sc), air.reshape(Lc, Sc)

    def _combine(self, label: np.ndarray, echo: np.ndarray, atten: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(1, N) mean echo power, mean attenuation and air flag of (k, N) sub-samples."""
        k = label.shape[0]
        solid = label != 0
        e = np.asarray(echo, dtype=np.float32)
        if self.settings.target_echogenicity is not None:
            e = np.where(label >= 10, np.float32(self.settings.target_echogenicity), e)
        e = e * solid
        a = np.asarray(atten, dtype=np.float32) * solid
        if k == 1:
            return e * e, a, ~solid
        power = np.einsum("kn,kn->n", e, e, dtype=np.float32)[None] / np.float32(k)
        att = a.mean(axis=0, dtype=np.float32)[None]
        air = (np.count_nonzero(solid, axis=0) * 2 < k)[None]
        return power, att, air

    def _uniform_blocks(
        self, tissue_fn: TissueFn, M: np.ndarray, displacement_fn: DisplacementFn | None,
        spheres: np.ndarray | None = None,
    ) -> tuple[NDArray[np.bool_], tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Query the tissue at the block corners: which blocks have identical tissue at all
        their corners and elevation levels and reach none of the ``spheres`` ((K, 4): centre
        in B and radius, metres), and the (label, echo, attenuation) per block."""
        n_el = self.settings.elevation_samples
        cI, cJ = self._corner_shape
        pts: np.ndarray = cv2.transform(self._corner_u, M).reshape(n_el, cI * cJ, 3)
        u: np.ndarray | None = None
        if displacement_fn is not None:
            centre = cv2.transform(self._corner_centre_u, M).reshape(-1, 3)
            u = np.asarray(displacement_fn(centre), dtype=np.float64).reshape(-1, 3)
            pts = pts - u[None]
        t = tissue_fn(pts.reshape(-1, 3))
        uniform = np.ones((cI - 1, cJ - 1), bool)
        values = []
        for arr in (t.label, t.echogenicity, t.attenuation_db_cm_mhz):
            a = np.asarray(arr).reshape(n_el, cI, cJ)
            ref = a[0, :-1, :-1]
            for c in (a[:, :-1, :-1], a[:, :-1, 1:], a[:, 1:, :-1], a[:, 1:, 1:]):
                uniform &= np.all(c == ref[None], axis=0)
            values.append(ref)
        if spheres is not None:
            uniform &= ~self._blocks_reaching(M, u, spheres)
        return uniform, (values[0], values[1], values[2])

    def _blocks_reaching(self, M: np.ndarray, u_corner: np.ndarray | None,
                         spheres: np.ndarray) -> NDArray[np.bool_]:
        """(nI, nJ) blocks that the surface of one of the ``spheres`` (K, 4: centre in B and
        radius, metres) may cross; a block wholly inside a sphere is uniform there, so its
        corners decide.

        A block is bounded by its box from ``_build_grid`` (U; the pose ``M``, 3 × 4, moves
        the spheres into U). A point p shows tissue at p − u(p), so with the displacement
        ``u_corner`` at the corners ((cI·cJ, 3), B, m) a block's box moves by ū, the mean
        displacement over its corners, and the sphere's radius widens by Δ, the largest
        departure from ū there: the surface crosses the box only if r ± Δ lies between the
        nearest and the farthest box distance. Only the blocks whose angle and depth ranges
        come within r + max|u| of a sphere's centre are tested."""
        nI, nJ = self._corner_shape[0] - 1, self._corner_shape[1] - 1
        hit = np.zeros((nI, nJ), bool)
        Rm = M[:, :3]
        c_u = (spheres[:, :3] - M[:, 3]) @ Rm  # sphere centres in U
        u_plane = u_elev = 0.0  # largest in-plane and elevational displacement (U)
        u_grid = None
        if u_corner is not None:
            u_flat = u_corner @ Rm  # in U
            u_grid = u_flat.reshape(nI + 1, nJ + 1, 3)
            u_plane = float(np.sqrt((u_flat[:, 0] ** 2 + u_flat[:, 2] ** 2).max()))
            u_elev = float(np.abs(u_flat[:, 1]).max())
        th, rho = self._block_edges
        R = self.probe.radius_m
        half_y = float(self._box_half_m[2, 0, 0])
        for (x, y, z), rk in zip(c_u.tolist(), spheres[:, 3].tolist(), strict=True):
            # A block is crossed only where some p has |p − u(p) − c| = r, so p lies within
            # r + |u| of c, in the plane and across it.
            if abs(y) > rk + u_elev + half_y + _BLOCK_SLACK_M:
                continue  # the sphere does not reach the slice
            reach = rk + u_plane + _BLOCK_SLACK_M
            # Window of blocks whose angle and radius ranges (from the apex) come within
            # ``reach`` of the centre in the image plane.
            rc = math.hypot(x, z + R)
            tc = math.atan2(x, z + R)
            dth = math.asin(reach / rc) if rc > reach else math.pi
            i0 = max(bisect.bisect_right(th, tc - dth) - 1, 0)
            i1 = min(bisect.bisect_left(th, tc + dth), nI)
            j0 = max(bisect.bisect_right(rho, rc - reach) - 1, 0)
            j1 = min(bisect.bisect_left(rho, rc + reach), nJ)
            if i0 >= i1 or j0 >= j1:
                continue
            win = (slice(i0, i1), slice(j0, j1))
            centre = self._box_centre_u[win]
            band: np.ndarray | float = _BLOCK_SLACK_M
            if u_grid is not None:
                # Per block: the mean displacement over its corners shifts its box (its
                # points show tissue that much away), the spread about it widens the band.
                u = u_grid[i0:i1 + 1, j0:j1 + 1]
                q00, q01, q10, q11 = u[:-1, :-1], u[:-1, 1:], u[1:, :-1], u[1:, 1:]
                mean = (q00 + q01 + q10 + q11) * 0.25
                centre = centre - mean
                d2 = [np.sum((q - mean) ** 2, axis=-1) for q in (q00, q01, q10, q11)]
                band = band + np.sqrt(np.maximum(np.maximum(d2[0], d2[1]),
                                                 np.maximum(d2[2], d2[3])))
            cos, sin = self._box_cos[win], self._box_sin[win]
            ht, hr, hy = self._box_half_m[:, i0:i1, j0:j1]
            dx, dy, dz = x - centre[..., 0], np.abs(y - centre[..., 1]), z - centre[..., 2]
            dt = np.abs(dx * cos - dz * sin)  # |offset| along the block's axes
            dr = np.abs(dx * sin + dz * cos)
            nearest2 = (np.maximum(dt - ht, 0.0) ** 2 + np.maximum(dr - hr, 0.0) ** 2
                        + np.maximum(dy - hy, 0.0) ** 2)
            farthest2 = (dt + ht) ** 2 + (dr + hr) ** 2 + (dy + hy) ** 2
            lo = np.maximum(rk - band, 0.0)
            hit[win] |= (nearest2 <= (rk + band) ** 2) & (farthest2 >= lo * lo)
        return hit

    def _gain(self, att_c: F32, air_c: NDArray[np.bool_], footprint: bool) -> F32:
        """Amplitude gain (Lc, Sc): TGC minus round-trip attenuation accumulated along each
        line, zero behind air and on lines whose tissue starts deeper than the gel layer."""
        s = self.settings
        step_cm = self.d_r * s.tissue_decimation[1] * 100.0
        # Round-trip loss from the face to each coarse sample (midpoint rule: a sample
        # contributes half its own step), so uniform tissue at the TGC value is flat.
        att_db = np.cumsum(att_c, axis=1, dtype=np.float32)
        att_db -= np.float32(0.5) * att_c
        att_db *= np.float32(2.0 * s.frequency_mhz * step_cm)
        gain_db = self._tgc_db_coarse - att_db
        gain: np.ndarray = cv2.exp(gain_db * np.float32(np.log(10.0) / 20.0))
        solid = (~air_c).view(np.uint8)
        seen = np.maximum.accumulate(solid, axis=1)  # tissue met so far along the line
        open_ = 1 - np.maximum.accumulate(air_c.view(np.uint8) & seen, axis=1)
        first = np.argmax(seen, axis=1)
        first_depth = np.where(seen[:, -1] > 0, self._coarse_depth[0, first], np.inf)
        # Without a contact model the face geometry decides: tissue must start at the face.
        # With one, its footprint says which face positions touch; the contact model's face
        # is flat, so on those lines the convex face's recess (up to the plane of the face
        # centre) counts as filled by conforming tissue and gel, anechoic but coupled.
        gel_limit = (self._recess_c + s.gel_depth_m) if footprint else 0.5 * s.gel_depth_m
        coupled = (first_depth <= gel_limit).astype(np.float32)
        gain *= open_
        gain *= coupled[:, None]
        return gain.astype(np.float32, copy=False)

    def _log_and_convert(self, power: F32) -> np.ndarray:
        s = self.settings
        white = self._white_power()
        floor = np.float32(white * 10.0 ** (-s.dynamic_range_db / 10.0))
        a = 255.0 / s.dynamic_range_db * 10.0 / np.log(10.0)
        b = -a * np.log(float(floor))
        power += floor
        logp = cv2.log(power)
        polar = cv2.convertScaleAbs(logp, alpha=a, beta=b)
        return cv2.remap(polar, self._map1, self._map2, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def _scatterers(self, M: np.ndarray, u_c: np.ndarray | None) -> tuple[F32, F32]:
        """Complex scatterer amplitudes (real, imaginary), each (L, S), at the fine samples'
        reference positions: a table lookup through the hash of their voxel coordinates."""
        s = self.settings
        L, S = s.n_lines, s.n_samples
        inv_h = 1.0 / s.speckle_voxel_m
        Mv = M * inv_h
        Mv[:, 3] += _OFFSET
        # One 1-row transform per axis gives contiguous planes (cheaper than cv2.split).
        planes: list[np.ndarray] = [cv2.transform(self._fine_u32, Mv[k:k + 1]).reshape(L, S)
                                    for k in range(3)]
        if u_c is not None:
            Lc, Sc = self._coarse_shape
            for k in range(3):
                u_k = np.ascontiguousarray(u_c[:, k] * inv_h, dtype=np.float32).reshape(Lc, Sc)
                planes[k] -= cv2.resize(u_k, (S, L), interpolation=cv2.INTER_LINEAR)
        ix, iy, iz = (pl.astype(np.int32) for pl in planes)
        h = _hash3(ix, iy, iz, self.seed)
        idx = (h >> np.uint32(32 - _TABLE_BITS)).astype(np.intp)
        return np.take(self._table_re, idx), np.take(self._table_im, idx)

    def _clutter(self, ref_b: np.ndarray) -> F32:
        """Power factor (N,) of the fixed echo-clutter field: bright spherical blobs (radius
        12–30 % of a cell) at hashed positions inside a hashed share of the cells."""
        s = self.settings
        q = np.ascontiguousarray(ref_b.T, dtype=np.float32)
        q *= np.float32(1.0 / s.clutter_cell_m)
        q += np.float32(_OFFSET)
        qx, qy, qz = q
        ix, iy, iz = qx.astype(np.int32), qy.astype(np.int32), qz.astype(np.int32)
        h = _hash3(ix, iy, iz, self.seed ^ 0x5BD1E995)
        chosen = np.flatnonzero(h < np.uint32(s.clutter_probability * 4294967295.0))
        out = np.ones(len(ref_b), np.float32)
        if len(chosen) == 0:
            return out
        hc = _mix(h[chosen] ^ np.uint32(0x9E3779B9))
        scale = np.float32(0.4 / 255.0)
        cx = (hc & np.uint32(0xFF)).astype(np.float32) * scale + np.float32(0.3)
        cy = ((hc >> np.uint32(8)) & np.uint32(0xFF)).astype(np.float32) * scale + np.float32(0.3)
        cz = ((hc >> np.uint32(16)) & np.uint32(0xFF)).astype(np.float32) * scale + np.float32(0.3)
        radius = np.float32(0.12) + ((hc >> np.uint32(24)) & np.uint32(0xF)).astype(
            np.float32) * np.float32(0.18 / 15.0)
        strength = np.float32(1.0) + (hc >> np.uint32(28)).astype(np.float32) * np.float32(0.2)
        d2 = ((qx[chosen] - ix[chosen] - cx) ** 2 + (qy[chosen] - iy[chosen] - cy) ** 2
              + (qz[chosen] - iz[chosen] - cz) ** 2)
        inside = np.clip(1.0 - d2 / (radius * radius), 0.0, 1.0)
        boost = 1.0 + np.float32(self.noise.echo_clutter) * strength * inside
        out[chosen] = boost * boost
        return out

    def elevation_fwhm_m(self, depth_m: np.ndarray | float) -> np.ndarray:
        """Full width at half maximum (m) of the elevation beam at ``depth_m`` (m): a Gaussian
        beam focused by the lens at ``elevation_focus_m`` — FWHM ``w₀ = 1.02·λ·F/D`` at the
        focus and ``w₀·√(1 + ((z − F)/z_R)²)`` elsewhere, ``z_R = 3.54·λ·(F/D)²`` (half of
        the −6 dB depth of field 7.08·λ·(F/D)², Szabo, *Diagnostic Ultrasound Imaging:
        Inside Out*, 2004, ch. 6), λ = 1540 m/s / f."""
        s = self.settings
        lam = 1540.0 / (s.frequency_mhz * 1e6)
        fd = s.elevation_focus_m / s.elevation_aperture_m
        w0 = 1.02 * lam * fd
        z_r = 3.54 * lam * fd * fd
        z = np.asarray(depth_m, dtype=np.float64)
        out: np.ndarray = w0 * np.sqrt(1.0 + ((z - s.elevation_focus_m) / z_r) ** 2)
        return out

    def _point_echoes(self, T_B_U: np.ndarray, points: Sequence[PointLike],
                      displacement_fn: DisplacementFn | None = None) -> F32:
        """Impulses (L, S) of the point reflectors before the PSF: each point's amplitude,
        times the elevation beam's amplitude profile at its offset y from the slice (a
        Gaussian of FWHM :meth:`elevation_fwhm_m` at its depth, as for the needle), split
        bilinearly between the four scan-line samples around it (this keeps its centroid at
        its position, to a fraction of a sample), scaled so that the PSF's peak is
        ``amplitude`` times the tissue's RMS amplitude. With ``displacement_fn`` the point
        is drawn where the tissue has moved it (``c − u(c) = reference``, two fixed-point
        steps)."""
        s = self.settings
        L, S = s.n_lines, s.n_samples
        out = np.zeros((L, S), np.float32)
        peak = float(self._k_ax.max()) * float(self._k_lat.max())
        R = self.probe.radius_m
        Tinv = np.linalg.inv(T_B_U)
        for pt in points:
            c = np.asarray(pt.center, dtype=np.float64).reshape(3)
            if displacement_fn is not None:
                ref = c.copy()
                for _ in range(2):
                    c = ref + np.asarray(displacement_fn(c[None, :]), float).reshape(3)
            x, y, z = Tinv[:3, :3] @ c + Tinv[:3, 3]
            rho, theta = math.hypot(x, z + R), math.atan2(x, z + R)
            j = (rho - R) / self.d_r
            i = (theta - float(self.line_angles[0])) / self.d_theta
            if not (0.0 <= i <= L - 1 and 0.0 <= j <= S - 1):
                continue
            sd_el = float(self.elevation_fwhm_m(z)) / 2.355
            a = float(pt.amplitude) * math.exp(-0.5 * (y / sd_el) ** 2) / peak
            i0, j0 = min(int(i), L - 2), min(int(j), S - 2)
            fi, fj = i - i0, j - j0
            out[i0, j0] += a * (1 - fi) * (1 - fj)
            out[i0 + 1, j0] += a * fi * (1 - fj)
            out[i0, j0 + 1] += a * (1 - fi) * fj
            out[i0 + 1, j0 + 1] += a * fi * fj
        return out

    def _needle_weight(self, T_B_U: np.ndarray,
                       needle: NeedleTruth | np.ndarray) -> F32 | None:
        """Needle echo weight (L, S) ≥ 0 of the needle polyline (or the straight ``NeedleTruth``
        from base to tip): per segment, a Gaussian in the in-plane distance to it
        (``needle_radius_m``) and in its elevational offset (the elevation beam,
        :meth:`elevation_fwhm_m` at that depth), times the specular factor
        ``q + (1 − q)·exp(−ψ²/2w²)`` with ψ the angle between the beam and the needle's normal
        plane (0: the beam meets the needle at right angles), w ``needle_specular_width_rad``
        and q ``needle_diffuse_fraction``; segments combine by their maximum. Only the
        window of scan lines and samples near each segment is computed."""
        s, p = self.settings, self.probe
        if isinstance(needle, NeedleTruth):
            pts_b = np.stack([np.asarray(needle.base, float), np.asarray(needle.tip, float)])
        else:
            pts_b = np.asarray(needle, dtype=np.float64).reshape(-1, 3)
        if len(pts_b) < 2:
            return None
        T = np.asarray(T_B_U, dtype=np.float64)
        P = (pts_b - T[:3, 3]) @ T[:3, :3]  # polyline in U
        L, S = s.n_lines, s.n_samples
        R = p.radius_m
        sd_n = s.needle_radius_m
        reach = 4.0 * sd_n + 2.0 * self.d_r
        sd_el_pts = self.elevation_fwhm_m(P[:, 2]) / 2.355
        fx = self._fine_x.reshape(L, S)
        fz = self._fine_z.reshape(L, S)
        w = np.zeros((L, S), np.float32)
        drawn = False
        q = s.needle_diffuse_fraction
        inv_w2 = 0.5 / s.needle_specular_width_rad ** 2
        for k in range(len(P) - 1):
            a, b = P[k], P[k + 1]
            d = b - a
            dd = float(d[0] ** 2 + d[2] ** 2)
            if dd < 1e-14:
                continue
            lim = 4.0 * max(sd_el_pts[k], sd_el_pts[k + 1])
            if min(abs(a[1]), abs(b[1])) > lim and a[1] * b[1] > 0:
                continue  # this segment lies wholly outside the slice
            # window of lines (angle from the apex) and samples (radius) near the segment
            xs, zs = np.array([a[0], b[0]]), np.array([a[2], b[2]]) + R
            t_near = float(np.clip(-(a[0] * d[0] + (a[2] + R) * d[2]) / dd, 0.0, 1.0))
            rho_min = max(float(np.hypot(a[0] + t_near * d[0], a[2] + R + t_near * d[2]))
                          - reach, 1e-6)
            rho_max = float(np.max(np.hypot(xs, zs))) + reach
            th = np.arctan2(xs, zs)
            dth = reach / rho_min
            i0 = max(0, int(np.floor((th.min() - dth - self.line_angles[0]) / self.d_theta)))
            i1 = min(L, int(np.ceil((th.max() + dth - self.line_angles[0]) / self.d_theta)) + 1)
            j0 = max(0, int(np.floor((rho_min - R) / self.d_r)))
            j1 = min(S, int(np.ceil((rho_max - R) / self.d_r)) + 1)
            if i0 >= i1 or j0 >= j1:
                continue
            px, pz = fx[i0:i1, j0:j1], fz[i0:i1, j0:j1]
            tt = np.clip(((px - a[0]) * d[0] + (pz - a[2]) * d[2]) / dd, 0.0, 1.0)
            r2 = (px - (a[0] + tt * d[0])) ** 2 + (pz - (a[2] + tt * d[2])) ** 2
            qy = a[1] + tt * d[1]
            sd_el = self.elevation_fwhm_m(a[2] + tt * d[2]) / 2.355
            # specular factor: ψ = asin|beam · needle| (beam from the apex through the point)
            t_hat = d / float(np.linalg.norm(d))
            rho = np.hypot(px, pz + R)
            sin_psi = np.abs(px * t_hat[0] + (pz + R) * t_hat[2]) / rho
            psi = np.arcsin(np.minimum(sin_psi, 1.0))
            spec = q + (1.0 - q) * np.exp(-inv_w2 * psi * psi)
            seg = np.exp(-0.5 * r2 / sd_n ** 2 - 0.5 * qy * qy / sd_el ** 2) * spec
            win = w[i0:i1, j0:j1]
            np.maximum(win, seg.astype(np.float32), out=win)
            drawn = True
        return w if drawn else None

    # --- geometry helpers ---------------------------------------------------------------
    def pixel_of_u(self, points_u: np.ndarray) -> np.ndarray:
        """Image pixel (x, y) of points in U (N, 3) projected onto the image plane."""
        P = np.atleast_2d(np.asarray(points_u, dtype=float))
        W = self.shape[1]
        x = P[:, 0] * 1e3 / self.spacing_mm[0] + W / 2.0
        y = P[:, 2] * 1e3 / self.spacing_mm[1]
        return np.stack([x, y], axis=1)
