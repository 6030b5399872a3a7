"""The emulated lab's RealSense recording: what the simulated camera sees from the camera view.

The ``camera_pose`` step moves the probe to ``T_B^C · (T_E^C)⁻¹ · T_E^U`` (nominal tool), so the
flange goes to ``T_B^E = T_B^C · (T_E^C)⁻¹`` for the view's camera pose ``T_B^C`` and the real
camera, mounted with the seeded calibration error, sits at ``T_B^E · T_E^C,true``.
:func:`record_camera_view` renders that ahead, when the world is built, in a second simulated
world of the same parameters and seed (so the run's world is not touched: putting its arm
somewhere and back would draw from its force-noise stream): it puts that PyBullet arm at the
inverse kinematics of ``T_B^E`` (so the arm's own links are where they will be), takes one
capture with the simulated camera (its depth errors drawn from the world's ``camera`` stream,
as ``camera: pybullet``'s first capture draws them), and writes it as a one-frameset ``.db3``
that ``camera: realsense`` plays in a loop.

Limitation (a fixed capture): the recording is of the pose the arm is *asked* to reach, not of
the pose it reaches; the difference is the free-space move's residual error (the
``camera_pose`` step reports it, well under a millimetre), and a capture taken from anywhere
else (a profile that moves the camera elsewhere after the world is built) still shows the
camera view.

Units: metres, radians; frames: the robot base B, camera optical frame C.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from autobiopsy.context import BuildContext
from autobiopsy.hardware.realsense.recording import record_captures
from autobiopsy.hardware.sim.camera import SimCameraConfig, SimDepthCamera
from autobiopsy.hardware.sim.config import WorldConfig
from autobiopsy.hardware.sim.world import SimWorld
from autobiopsy.kinematics import RobotModel
from autobiopsy.model import RGBDCapture
from autobiopsy.profiles.schema import CameraView
from autobiopsy.transforms import look_at

__all__ = ["capture_at_view", "record_camera_view", "view_flange_pose"]


def view_flange_pose(world: SimWorld, view: CameraView) -> np.ndarray:
    """``T_B^E`` (4 × 4, m) that puts the nominal camera at ``view``'s pose."""
    T_B_C = look_at(view.position_m, view.look_at_m, view.right_m)
    return np.asarray(T_B_C @ np.linalg.inv(world.tool.T_E_C.matrix), dtype=float)


def capture_at_view(world: SimWorld, view: CameraView,
                    settings: SimCameraConfig | None = None) -> RGBDCapture:
    """One simulated capture with the arm at the view's flange pose (cloud in C); the arm is
    back at home, at rest, afterwards.

    Raises:
        TargetUnreachable: the view's flange pose has no inverse kinematics.
    """
    home = np.asarray(world.config.home_q, dtype=float)
    q = RobotModel(world.description).ik(view_flange_pose(world, view), q0=home)
    camera = SimDepthCamera(settings or SimCameraConfig(), BuildContext(slot="camera",
                                                                        world=world))
    world.reset_arm(q)
    try:
        camera.connect()
        return camera.capture()
    finally:
        camera.close()
        world.reset_arm(home)


def record_camera_view(config: WorldConfig, seed: int, view: CameraView, path: str | Path,
                       settings: SimCameraConfig | None = None,
                       depth_scale_m: float = 1e-4) -> Path:
    """Write :func:`capture_at_view` in a new simulated world of ``config`` and ``seed`` as a
    one-frameset ``.db3`` at ``path`` (depth in ``depth_scale_m`` counts, m); returns
    ``path``."""
    with SimWorld(config, seed=seed) as world:
        capture = capture_at_view(world, view, settings)
    return record_captures(path, [capture], depth_scale_m=depth_scale_m)
