"""Registers the ``replay`` ultrasound, camera, arm and needle driver (entry point
``autobiopsy.plugins``); configs and factories are named lazily."""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec

_CFG = "autobiopsy.hardware.replay.config"
_DEV = "autobiopsy.hardware.replay.devices"


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """The replay world and the four replay devices of a ``--record`` run folder
    (docs/recording.md)."""
    return [
        ComponentSpec(kind="world", name="replay", config=f"{_CFG}:ReplayConfig",
                      factory="autobiopsy.hardware.replay.world:make_world",
                      summary="the atlas of a --record run (no ground truth)"),
        ComponentSpec(kind="planner", name="replay", config=f"{_CFG}:ReplayConfig",
                      factory="autobiopsy.hardware.replay.planner:make_planner",
                      summary="the scan path a --record run planned (scan_path.json)"),
        ComponentSpec(kind="ultrasound", name="replay", config=f"{_CFG}:ReplayConfig",
                      factory=f"{_DEV}:make_ultrasound",
                      summary="the US frames of a --record run (ultrasound.seq.nrrd), in order"),
        ComponentSpec(kind="camera", name="replay", config=f"{_CFG}:ReplayConfig",
                      factory=f"{_DEV}:make_camera",
                      summary="the RGB-D captures of a --record run (.db3, RealSense playback)"),
        ComponentSpec(kind="arm", name="replay", config=f"{_CFG}:ReplayArmConfig",
                      factory=f"{_DEV}:make_arm",
                      summary="the arm states of a --record run; moves follow the recording"),
        ComponentSpec(kind="needle_driver", name="replay", config=f"{_CFG}:ReplayConfig",
                      factory=f"{_DEV}:make_needle_driver",
                      summary="homes and turns in memory; refuses to insert (replay)"),
    ]
