"""Registers this package's components with autobiopsy (entry point ``autobiopsy.plugins``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec
from autobiopsy.context import BuildContext

if TYPE_CHECKING:
    from autobiopsy.hardware.sim.world import SimWorld, WorldConfig


def make_world(config: WorldConfig, context: BuildContext) -> SimWorld:
    """Factory of ``world: pybullet``: one simulated rig seeded with the run's seed."""
    from autobiopsy.hardware.sim.world import SimWorld

    return SimWorld(config, seed=context.seed)


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """This package's components (imported here, so that discovery stays light)."""
    from autobiopsy.hardware.sim.arm import SimArmConfig, make_arm
    from autobiopsy.hardware.sim.camera import SimCameraConfig, make_camera
    from autobiopsy.hardware.sim.needle import SimNeedleConfig, make_needle_driver
    from autobiopsy.hardware.sim.ultrasound import SimUltrasoundConfig, make_ultrasound
    from autobiopsy.hardware.sim.world import WorldConfig

    return [
        ComponentSpec(kind="world", name="pybullet", config=WorldConfig, factory=make_world,
                      summary="PyBullet rig: iiwa 7 + tool, mannequin phantom, tissue contact"),
        ComponentSpec(kind="arm", name="pybullet", config=SimArmConfig, factory=make_arm,
                      summary="simulated iiwa 7: joint position/torque control at 1 kHz"),
        ComponentSpec(kind="needle_driver", name="pybullet", config=SimNeedleConfig,
                      factory=make_needle_driver,
                      summary="simulated 2-DOF needle guide (tilt, angle error, deflection)"),
        ComponentSpec(kind="camera", name="pybullet", config=SimCameraConfig,
                      factory=make_camera,
                      summary="simulated RGB-D camera (D435i-like, PyBullet TinyRenderer)"),
        ComponentSpec(kind="ultrasound", name="pybullet", config=SimUltrasoundConfig,
                      factory=make_ultrasound,
                      summary="simulated convex-probe B-mode (C5-2-like) of the phantom"),
    ]
