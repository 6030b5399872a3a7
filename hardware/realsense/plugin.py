"""Registers ``camera: realsense`` (entry point ``autobiopsy.plugins``).

Config and factory are named by reference (``"module:attr"``); the module imports
pyrealsense2 only on connect.
"""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec

_MODULE = "autobiopsy.hardware.realsense.camera"


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """The RealSense camera."""
    return [
        ComponentSpec(kind="camera", name="realsense", config=f"{_MODULE}:RealSenseConfig",
                      factory=f"{_MODULE}:make_camera",
                      summary="Intel RealSense D435i (pyrealsense2): live, or a .db3 "
                              "recording played back through the same pipeline"),
    ]
