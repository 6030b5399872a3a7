"""Registers this package's components with autobiopsy (entry point ``autobiopsy.plugins``).

Configs and factories are named by reference (``"module:attr"``): listing or validating
imports only :mod:`~autobiopsy.hardware.sim.config`, never PyBullet or OpenCV.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec
from autobiopsy.context import BuildContext

if TYPE_CHECKING:
    from autobiopsy.hardware.sim.config import WorldConfig
    from autobiopsy.hardware.sim.world import SimWorld

_PKG = "autobiopsy.hardware.sim"


def make_world(config: WorldConfig, context: BuildContext) -> SimWorld:
    """Factory of ``world: pybullet``: one simulated rig seeded with the run's seed."""
    from autobiopsy.hardware.sim.world import SimWorld

    return SimWorld(config, seed=context.seed)


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """This package's components."""
    return [
        ComponentSpec(kind="world", name="pybullet", config=f"{_PKG}.config:WorldConfig",
                      factory=make_world,
                      summary="PyBullet rig: iiwa 7 + tool, mannequin phantom, tissue contact"),
        ComponentSpec(kind="arm", name="pybullet", config=f"{_PKG}.config:SimArmConfig",
                      factory=f"{_PKG}.arm:make_arm",
                      summary="simulated iiwa 7: joint position/torque control at 1 kHz"),
        ComponentSpec(kind="needle_driver", name="pybullet",
                      config=f"{_PKG}.config:SimNeedleConfig",
                      factory=f"{_PKG}.needle:make_needle_driver",
                      summary="simulated 2-DOF needle guide (tilt, angle error, deflection)"),
        ComponentSpec(kind="camera", name="pybullet", config=f"{_PKG}.config:SimCameraConfig",
                      factory=f"{_PKG}.camera:make_camera",
                      summary="simulated RGB-D camera (D435i-like, PyBullet TinyRenderer)"),
        ComponentSpec(kind="ultrasound", name="pybullet",
                      config=f"{_PKG}.config:SimUltrasoundConfig",
                      factory=f"{_PKG}.ultrasound:make_ultrasound",
                      summary="simulated convex-probe B-mode (C5-2-like) of the phantom"),
    ]
