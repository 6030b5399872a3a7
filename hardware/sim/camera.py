"""The simulated RGB-D camera: a RealSense D435i-like device rendered with PyBullet.

The scene is rendered with PyBullet's TinyRenderer (works in DIRECT mode, no GPU) from the
camera's TRUE pose ``world.camera_pose_true()`` (which includes the seeded ``T_E^C``
calibration error), at D435i-like intrinsics. The z-buffer is linearised to depth along the
optical axis, then the error model's depth terms are applied (``world.errors.depth``, drawn from
``world.rng("camera")``):

- noise ``σ_z = k · z²`` (D435i: about 1–2 mm at 0.5–0.7 m),
- no depth where the surface is seen more obliquely than ``grazing_angle_rad``,
- a random ``dropout_fraction`` of pixels with no depth,
- no depth outside the sensor's working range.

The cloud is the deprojection of the valid depth pixels in the optical frame C (z forward,
x right, y down), with their colours; the engine maps it to B through ``T_B^E · T_E^C``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from autobiopsy.context import BuildContext
from autobiopsy.devices import Capability, DepthCamera
from autobiopsy.errors import DeviceError
from autobiopsy.hardware.sim.config import SimCameraConfig
from autobiopsy.hardware.sim.world import world_from_context
from autobiopsy.model import PointCloud, RGBDCapture

__all__ = ["SimCameraConfig", "SimDepthCamera", "gl_projection", "gl_view", "intrinsics_matrix"]


def intrinsics_matrix(cfg: SimCameraConfig) -> np.ndarray:
    """The 3 × 3 pinhole matrix K of ``cfg`` (pixels)."""
    return np.array([[cfg.fx, 0.0, cfg.cx], [0.0, cfg.fy, cfg.cy], [0.0, 0.0, 1.0]])


def gl_view(T_B_C: np.ndarray) -> list[float]:
    """PyBullet (OpenGL, column-major) view matrix of a camera whose optical frame C (z
    forward, x right, y down) is at ``T_B_C``."""
    T_B_gl = np.asarray(T_B_C, dtype=float) @ np.diag([1.0, -1.0, -1.0, 1.0])
    view = np.linalg.inv(T_B_gl)
    return [float(v) for v in view.T.ravel()]


def gl_projection(cfg: SimCameraConfig) -> list[float]:
    """OpenGL projection (column-major) that puts a point (X, Y, Z) of C at pixel
    ``(cx + fx·X/Z, cy + fy·Y/Z)`` with pixel centres at integer coordinates, row 0 on top."""
    W, H, n, f = cfg.width, cfg.height, cfg.near_m, cfg.far_m
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * cfg.fx / W
    # TinyRenderer samples pixel i at window coordinate i and flips rows (row 0 on top).
    P[0, 2] = 1.0 - 2.0 * cfg.cx / W
    P[1, 1] = 2.0 * cfg.fy / H
    P[1, 2] = 2.0 * (cfg.cy + 1.0) / H - 1.0
    P[2, 2] = -(f + n) / (f - n)
    P[2, 3] = -2.0 * f * n / (f - n)
    P[3, 2] = -1.0
    return [float(v) for v in P.T.ravel()]


class SimDepthCamera(DepthCamera):
    """RGB-D captures of the simulated world (``context.world``, a ``SimWorld``)."""

    capabilities = frozenset({Capability.SIMULATED})

    def __init__(self, config: SimCameraConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self.config: SimCameraConfig = config
        self._rng: np.random.Generator | None = None
        self._rays: np.ndarray | None = None

    @property
    def world(self) -> Any:
        """The shared simulated world."""
        return self.context.world

    def _connect(self) -> None:
        if self.world is None:
            raise DeviceError("the simulated camera needs a simulated world", device=self.name)
        cfg = self.config
        self._rng = self.world.rng("camera")
        u = (np.arange(cfg.width) - cfg.cx) / cfg.fx
        v = (np.arange(cfg.height) - cfg.cy) / cfg.fy
        U, V = np.meshgrid(u, v)
        #: per-pixel ray (X/Z, Y/Z, 1) in C.
        self._rays = np.stack([U, V, np.ones_like(U)], axis=-1)

    def _close(self) -> None:
        self._rng = None

    @property
    def intrinsics(self) -> np.ndarray:
        """K (3 × 3, pixels)."""
        return intrinsics_matrix(self.config)

    def render_clean(self) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free (rgb (H, W, 3) uint8, depth (H, W) float32 metres along the optical
        axis, 0 where nothing was hit) from the true camera pose."""
        self._require_connected()
        cfg = self.config
        from autobiopsy.hardware.sim.bullet import pybullet as pb  # lazy: light discovery

        T_B_C = np.asarray(self.world.camera_pose_true(), dtype=float)
        _, _, rgba, zbuf, _ = pb.getCameraImage(
            cfg.width, cfg.height, viewMatrix=gl_view(T_B_C),
            projectionMatrix=gl_projection(cfg), renderer=pb.ER_TINY_RENDERER,
            lightDirection=list(self._light_in_base()), lightAmbientCoeff=cfg.ambient,
            lightDiffuseCoeff=cfg.diffuse, lightSpecularCoeff=cfg.specular, shadow=0,
            flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=self.world.client)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(cfg.height, cfg.width, 4)[:, :, :3]
        zb = np.asarray(zbuf, dtype=np.float64).reshape(cfg.height, cfg.width)
        n, f = cfg.near_m, cfg.far_m
        depth = f * n / (f - (f - n) * zb)
        depth[zb >= 1.0 - 1e-7] = 0.0
        return np.ascontiguousarray(rgb), depth.astype(np.float32)

    def _light_in_base(self) -> np.ndarray:
        d = np.asarray(self.config.light_direction, dtype=float)
        return d / max(np.linalg.norm(d), 1e-9)

    def capture(self) -> RGBDCapture:
        """One capture with the error model's depth noise and dropout; cloud in C."""
        self._require_connected()
        assert self._rays is not None
        rgb, depth = self.render_clean()
        depth = self._apply_depth_errors(depth)
        idx = np.flatnonzero(depth.ravel() > 0)
        z = depth.ravel()[idx].astype(np.float64)
        rays = self._rays.reshape(-1, 3)
        points = np.empty((len(idx), 3))
        points[:, 0] = rays[idx, 0] * z
        points[:, 1] = rays[idx, 1] * z
        points[:, 2] = z
        cloud = PointCloud(points=points, colors=rgb.reshape(-1, 3)[idx], frame="C")
        return RGBDCapture(rgb=rgb, depth=depth, intrinsics=self.intrinsics, cloud=cloud,
                           timestamp=float(self.world.time_s))

    def _apply_depth_errors(self, depth: np.ndarray) -> np.ndarray:
        """Working range, grazing-angle and random dropout, then σ = k·z² noise (float32)."""
        assert self._rng is not None
        cfg = self.config
        err = self.world.errors.depth
        valid = (depth >= cfg.min_depth_m) & (depth <= cfg.max_depth_m)
        if err.grazing_angle_rad < np.pi / 2 - 1e-6:
            valid &= self.incidence_cos(depth) >= np.float32(np.cos(err.grazing_angle_rad))
        if err.dropout_fraction > 0:
            valid &= self._rng.random(depth.shape, dtype=np.float32) >= err.dropout_fraction
        out = depth.astype(np.float32, copy=True)
        if err.k_per_m > 0:
            noise = self._rng.standard_normal(depth.shape, dtype=np.float32)
            noise *= np.float32(err.k_per_m) * out * out
            out += noise
        out[~valid] = 0.0
        return out

    def incidence_cos(self, depth: np.ndarray) -> np.ndarray:
        """Cosine of the angle between each pixel's viewing ray and the surface normal,
        estimated from the deprojected points of its four neighbours (H, W) float32; 0 where
        no normal can be estimated (image border, next to missing depth)."""
        assert self._rays is not None
        d = depth.astype(np.float32)
        rays = self._rays.astype(np.float32)
        X, Y = rays[:, :, 0] * d, rays[:, :, 1] * d
        # Central differences on the interior: tangents along the row (a) and column (b).
        ax, ay, az = (X[1:-1, 2:] - X[1:-1, :-2], Y[1:-1, 2:] - Y[1:-1, :-2],
                      d[1:-1, 2:] - d[1:-1, :-2])
        bx, by, bz = (X[2:, 1:-1] - X[:-2, 1:-1], Y[2:, 1:-1] - Y[:-2, 1:-1],
                      d[2:, 1:-1] - d[:-2, 1:-1])
        nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
        rx, ry = rays[1:-1, 1:-1, 0], rays[1:-1, 1:-1, 1]
        dot = np.abs(nx * rx + ny * ry + nz)
        norm = np.sqrt((nx * nx + ny * ny + nz * nz) * (rx * rx + ry * ry + 1.0))
        has = depth > 0
        ok = (has[1:-1, 1:-1] & has[1:-1, 2:] & has[1:-1, :-2] & has[2:, 1:-1]
              & has[:-2, 1:-1] & (norm > 1e-20))
        out = np.zeros(depth.shape, dtype=np.float32)
        out[1:-1, 1:-1] = np.where(ok, dot / np.maximum(norm, np.float32(1e-20)), 0.0)
        return out


def make_camera(config: SimCameraConfig, context: BuildContext) -> SimDepthCamera:
    """Factory for the ``camera``/``pybullet`` component; needs ``context.world``."""
    if context.world is None:
        world_from_context(context, "camera.pybullet")  # raises the ConfigError
    return SimDepthCamera(config, context)
