"""Registers ``world: emulated-lab``, ``arm: pybullet-kst``, ``camera: pybullet-d435i``,
``needle_driver: pybullet-xm`` and ``ultrasound: pybullet-plus``
(entry point ``autobiopsy.plugins``).

Configs and factories are named by reference (``"module:attr"``): listing or validating
imports only :mod:`~autobiopsy.hardware.emulated_lab.config`, never PyBullet or pinocchio.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec
from autobiopsy.context import BuildContext

if TYPE_CHECKING:
    from autobiopsy.hardware.emulated_lab.config import EmulatedLabConfig
    from autobiopsy.hardware.emulated_lab.world import EmulatedLabWorld

_PKG = "autobiopsy.hardware.emulated_lab"


def make_world(config: EmulatedLabConfig, context: BuildContext) -> EmulatedLabWorld:
    """Factory of ``world: emulated-lab``: the simulated rig seeded with the run's seed, with
    the KST and Dynamixel emulators started on it."""
    from autobiopsy.hardware.emulated_lab.world import EmulatedLabWorld

    return EmulatedLabWorld(config, seed=context.seed)


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """This package's components."""
    return [
        ComponentSpec(kind="world", name="emulated-lab",
                      config=f"{_PKG}.config:EmulatedLabConfig", factory=make_world,
                      summary="the PyBullet rig behind KST (loopback), Dynamixel (pty) and "
                              "PLUS/OpenIGTLink (loopback) emulators and a RealSense .db3 "
                              "rendered at the arm's pose, for the four real adapters"),
        ComponentSpec(kind="arm", name="pybullet-kst", config=f"{_PKG}.config:KstTwinConfig",
                      factory=f"{_PKG}.twin:make_arm",
                      summary="simulated iiwa 7 in the KST's modes and periods (direct "
                              "servo step law, native impedance), no wire"),
        ComponentSpec(kind="camera", name="pybullet-d435i",
                      config=f"{_PKG}.config:D435iTwinConfig",
                      factory=f"{_PKG}.camera_twin:make_camera",
                      summary="simulated RGB-D camera with a D435i's z16 depth and the SDK's "
                              "float32 deprojection (twin of camera: realsense)"),
        ComponentSpec(kind="needle_driver", name="pybullet-xm",
                      config=f"{_PKG}.config:XmTwinConfig",
                      factory=f"{_PKG}.twin_guide:make_needle_driver",
                      summary="simulated guide on two emulated XC330-T288 servos, moved and "
                              "polled as dynamixel-ings does on bus time (twin of "
                              "needle_driver: dynamixel-ings), no wire"),
        ComponentSpec(kind="ultrasound", name="pybullet-plus",
                      config="autobiopsy.hardware.sim.config:SimUltrasoundConfig",
                      factory=f"{_PKG}.probe_twin:make_ultrasound",
                      summary="simulated probe with the emulated PLUS server's per-instant "
                              "noise and no contact flag (twin of ultrasound: plus-igtl)"),
    ]
