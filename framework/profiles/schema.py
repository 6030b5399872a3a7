"""The profile format: which plugin fills each slot, with what parameters, plus the workflow
and safety settings. Each plugin's ``params`` are validated by that plugin's own Config."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from autobiopsy.context import SafetyLimits


class Slot(BaseModel):
    """One slot: ``{plugin: NAME, params: {...}}``."""

    model_config = ConfigDict(extra="forbid")

    plugin: str = Field(min_length=1, description="component name within the slot's kind")
    params: dict[str, Any] = Field(default_factory=dict,
                                   description="validated by the plugin's own Config")


class Devices(BaseModel):
    """Device slots. A simulated device takes the profile's shared ``world``."""

    model_config = ConfigDict(extra="forbid")

    arm: Slot | None = None
    camera: Slot | None = None
    ultrasound: Slot | None = None
    needle_driver: Slot | None = None


class Stages(BaseModel):
    """Stage slots, in workflow order. A missing slot ends the workflow before its step
    (the run is then ``partial``)."""

    model_config = ConfigDict(extra="forbid")

    keypoints: Slot | None = None
    registration: Slot | None = None
    planner: Slot | None = None
    controller: Slot | None = None
    detector: Slot | None = None
    clusterer: Slot | None = None
    needle_planner: Slot | None = None
    evaluator: Slot | None = None


class CameraView(BaseModel):
    """Where the arm holds the RGB-D camera for the capture (base frame, metres).

    The camera's optical axis points from ``position_m`` to ``look_at_m``; its image x axis is
    kept as close as possible to ``right_m``.
    """

    model_config = ConfigDict(extra="forbid")

    position_m: tuple[float, float, float] = (0.55, 0.10, 0.615)
    look_at_m: tuple[float, float, float] = (0.55, 0.10, 0.0)
    right_m: tuple[float, float, float] = (1.0, 0.0, 0.0)


class Workflow(BaseModel):
    """Settings of the procedure itself.

    Attributes:
        organ: atlas organ to scan and target.
        atlas: ``world`` (the simulated patient's atlas) or a path to an atlas JSON file.
        camera_view: camera pose for the RGB-D capture.
        stop_after: end the run after this step (e.g. ``scan``); None runs everything.
        max_lesions: insert into at most this many lesions (largest first).
        needle_frames: ultrasound frames kept per insertion for evaluation.
        save_frames: which scan frames to write as PNG: all, detections (frames with a
            detection) or none.
        volume_voxel_mm: voxel size of the compounded US volume (0 disables it).
    """

    model_config = ConfigDict(extra="forbid")

    organ: str = "liver"
    atlas: str = "world"
    camera_view: CameraView = Field(default_factory=CameraView)
    stop_after: str | None = None
    max_lesions: int = Field(default=10, ge=0)
    needle_frames: int = Field(default=1, ge=0)
    save_frames: Literal["all", "detections", "none"] = "detections"
    volume_voxel_mm: float = Field(default=1.0, ge=0)


class Profile(BaseModel):
    """A whole profile after ``extends:`` has been merged.

    Attributes:
        name: profile name (defaults to the file's stem); description: one line.
        seed: seeds every random stream of the run.
        world: the shared simulated world (simulation only).
        devices, stages: the slots; workflow, safety: procedure settings.
        source: the profile file (set by the loader).
    """

    model_config = ConfigDict(extra="forbid")

    name: str = ""
    description: str = ""
    seed: int = Field(default=0, ge=0)
    world: Slot | None = None
    devices: Devices = Field(default_factory=Devices)
    stages: Stages = Field(default_factory=Stages)
    workflow: Workflow = Field(default_factory=Workflow)
    safety: SafetyLimits = Field(default_factory=SafetyLimits)
    source: str = ""

    def slots(self) -> dict[str, Slot]:
        """Every filled slot by kind (world first, then devices, then stages)."""
        out: dict[str, Slot] = {}
        if self.world is not None:
            out["world"] = self.world
        for group in (self.devices, self.stages):
            for kind in type(group).model_fields:
                slot = getattr(group, kind)
                if slot is not None:
                    out[kind] = slot
        return out

    def slot_path(self, kind: str) -> str:
        """Dotted profile path of a slot kind (``stages.detector``)."""
        if kind == "world":
            return "world"
        return f"devices.{kind}" if kind in Devices.model_fields else f"stages.{kind}"
