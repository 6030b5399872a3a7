"""Registers this package's components with autobiopsy (entry point ``autobiopsy.plugins``)."""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec
from autobiopsy.hardware.sim.camera import SimCameraConfig, make_camera
from autobiopsy.hardware.sim.ultrasound import SimUltrasoundConfig, make_ultrasound


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """This package's components."""
    return [
        ComponentSpec("camera", "pybullet", SimCameraConfig, make_camera,
                      "simulated RGB-D camera (D435i-like, PyBullet TinyRenderer)"),
        ComponentSpec("ultrasound", "pybullet", SimUltrasoundConfig, make_ultrasound,
                      "simulated convex-probe B-mode (C5-2-like) of the phantom"),
    ]
