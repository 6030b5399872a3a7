"""``camera: pybullet-d435i``: the simulated camera delivering depth as a D435i does — the
like-for-like twin of ``camera: realsense`` on ``world: emulated-lab``.

A D435i streams depth as z16 counts of its depth unit (``depth_units``: 1 mm by default,
0.1 mm settable; Intel RealSense SDK ``rs2_option RS2_OPTION_DEPTH_UNITS``), and the SDK's
``rs.pointcloud`` deprojects them in single precision (``x = (u − ppx)/fx · z`` for a
distortion-free stream). This camera renders and draws its depth errors exactly as
``camera: pybullet`` (:class:`~autobiopsy.hardware.sim.camera.SimDepthCamera`), then rounds
the depth to whole counts of ``depth_unit_m`` (0 beyond the z16 range) and deprojects the
valid pixels in float32, as ``camera: realsense`` returns a capture. Units: metres; the cloud
is in the camera's optical frame C.
"""

from __future__ import annotations

import numpy as np

from autobiopsy.context import BuildContext
from autobiopsy.hardware.emulated_lab.config import D435iTwinConfig
from autobiopsy.hardware.realsense.recording import Z16_MAX
from autobiopsy.hardware.sim.camera import SimDepthCamera
from autobiopsy.hardware.sim.world import world_from_context
from autobiopsy.model import PointCloud, RGBDCapture

__all__ = ["D435iTwinCamera", "make_camera"]


class D435iTwinCamera(SimDepthCamera):
    """The simulated camera with z16 depth and float32 deprojection (module docstring)."""

    config: D435iTwinConfig

    def capture(self) -> RGBDCapture:
        """One capture of :class:`SimDepthCamera`, its depth in whole counts of
        ``depth_unit_m`` and its cloud deprojected in float32 (C, metres)."""
        raw = super().capture()
        unit = self.config.depth_unit_m
        counts = np.rint(np.asarray(raw.depth, dtype=np.float64) / unit)
        counts[(counts < 0) | (counts > Z16_MAX)] = 0
        depth = counts.astype(np.uint16).astype(np.float32) * np.float32(unit)
        K = self.intrinsics
        h, w = depth.shape
        x = (np.arange(w, dtype=np.float32) - np.float32(K[0, 2])) / np.float32(K[0, 0])
        y = (np.arange(h, dtype=np.float32) - np.float32(K[1, 2])) / np.float32(K[1, 1])
        idx = np.flatnonzero(depth.ravel() > 0)
        z = depth.ravel()[idx]
        rows, cols = np.divmod(idx, w)
        points = np.stack([x[cols] * z, y[rows] * z, z], axis=1).astype(np.float64)
        cloud = PointCloud(points=points, colors=raw.rgb.reshape(-1, 3)[idx], frame="C")
        return RGBDCapture(rgb=raw.rgb, depth=depth, intrinsics=raw.intrinsics, cloud=cloud,
                           timestamp=raw.timestamp)


def make_camera(config: D435iTwinConfig, context: BuildContext) -> D435iTwinCamera:
    """Factory of ``camera: pybullet-d435i`` (needs ``context.world``)."""
    if context.world is None:
        world_from_context(context, "camera.pybullet-d435i")  # raises the ConfigError
    return D435iTwinCamera(config, context)
