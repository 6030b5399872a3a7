"""The profile format: which plugin fills each slot, with what parameters, plus the workflow
and safety settings. Each plugin's ``params`` are validated by that plugin's own Config."""

from __future__ import annotations

import functools
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, create_model, field_validator, model_validator

from autobiopsy.components import KINDS, KindInfo, slot_path, suggest
from autobiopsy.context import SafetyLimits
from autobiopsy.transforms import look_at


class Slot(BaseModel):
    """One slot: ``{plugin: NAME, params: {...}}``."""

    model_config = ConfigDict(extra="forbid")

    plugin: str = Field(min_length=1, description="component name within the slot's kind")
    params: dict[str, Any] = Field(default_factory=dict,
                                   description="validated by the plugin's own Config")


class SlotGroup(BaseModel):
    """A profile section of slots (``devices`` or ``stages``); its fields are the kinds of
    that section in :data:`autobiopsy.components.KINDS` (see :func:`profile_model`)."""

    model_config = ConfigDict(extra="forbid")


Coordinate = Annotated[float, Field(ge=-10.0, le=10.0, allow_inf_nan=False)]
"""A position in the base frame, metres: the lab is a few metres across."""


class CameraView(BaseModel):
    """Where the arm holds the RGB-D camera for the capture (base frame, metres).

    The camera's optical axis points from ``position_m`` to ``look_at_m``; its image x axis is
    kept as close as possible to ``right_m``.
    """

    model_config = ConfigDict(extra="forbid")

    position_m: tuple[Coordinate, Coordinate, Coordinate] = (0.55, 0.10, 0.615)
    look_at_m: tuple[Coordinate, Coordinate, Coordinate] = (0.55, 0.10, 0.0)
    right_m: tuple[Coordinate, Coordinate, Coordinate] = (1.0, 0.0, 0.0)

    @model_validator(mode="after")
    def _defines_a_pose(self) -> CameraView:
        try:
            look_at(self.position_m, self.look_at_m, self.right_m)
        except ValueError as exc:
            raise ValueError(f"no camera pose: {exc} (position_m, look_at_m, right_m)") from None
        return self


WORKFLOW_STEPS: tuple[str, ...] = (
    "home_needle", "preflight", "camera_pose", "capture", "keypoints", "registration", "roi",
    "scan_plan", "scan_preflight", "scan", "clustering", "export", "needles", "assessment")
"""The names of the engine's steps in order (:data:`autobiopsy.engine.steps.STEPS`, what
``workflow.stop_after`` accepts), spelt out here so that validating a profile does not import
the engine and its libraries (tests/test_import_speed.py checks that the two agree)."""


class Workflow(BaseModel):
    """Settings of the procedure itself.

    Attributes:
        organ: atlas organ to scan and target.
        atlas: ``world`` (the simulated patient's atlas), a CT segmentation in NIfTI (a
            folder of TotalSegmentator masks or one multi-label ``.nii.gz``, with a 3D Slicer
            ``.mrk.json`` of the landmarks beside it; see ``docs/atlas.md``) or a path to an
            atlas JSON file; paths are relative to the profile's folder.
        camera_view: camera pose for the RGB-D capture.
        stop_after: end the run after this step (e.g. ``scan``); None runs everything.
        max_lesions: insert into at most this many lesions (largest first).
        needle_frames: ultrasound frames kept per insertion for evaluation.
        save_frames: which scan frames to write as PNG: all, detections (frames with a
            detection) or none.
        volume_voxel_mm: voxel size of the compounded US volume (0 disables it).
        min_support_frames: a lesion is targeted only if at least this many scan frames
            detected it (a cluster seen in one frame is more likely speckle than a lesion).
        confirm_before_insert: before each insertion, image at the reached probe pose and
            insert only if the detector sees the lesion where the plan expects it.
        confirm_tolerance_mm: how far (3-D, mm) the detection seen then may be from the
            plan's target; beyond it the lesion is skipped as unconfirmed (the frame saved).
    """

    model_config = ConfigDict(extra="forbid")

    organ: str = "liver"
    atlas: str = Field(default="world", description="'world', a folder of NIfTI masks or a "
                       "multi-label .nii/.nii.gz with a 3D Slicer .mrk.json of the landmarks "
                       "beside it (docs/atlas.md), or an atlas JSON file; relative to the "
                       "profile's folder")
    camera_view: CameraView = Field(default_factory=CameraView)
    stop_after: str | None = None
    max_lesions: int = Field(default=10, ge=0, le=1000)
    needle_frames: int = Field(default=1, ge=0, le=1000)
    save_frames: Literal["all", "detections", "none"] = "detections"
    volume_voxel_mm: float = Field(default=1.0, ge=0, le=50.0, allow_inf_nan=False,
                                   description="0 disables the volume; at most 50 mm "
                                   "(coarser voxels hold nothing a reader could use)")

    min_support_frames: int = Field(default=2, ge=1, le=1000)
    confirm_before_insert: bool = True
    confirm_tolerance_mm: float = Field(default=6.0, gt=0, le=50.0, allow_inf_nan=False)

    @field_validator("stop_after")
    @classmethod
    def _known_step(cls, value: str | None) -> str | None:
        if value is None:
            return value
        names = list(WORKFLOW_STEPS)
        if value not in names:
            raise ValueError(f"unknown step {value!r}{suggest(value, names)}; steps: "
                             f"{', '.join(names)}")
        return value


class Profile(BaseModel):
    """A whole profile after ``extends:`` has been merged.

    The slots are not fields of this class: they come from the kind table, and
    :func:`profile_model` returns the subclass that validates them (every loaded profile is an
    instance of it). Use :meth:`slots` to read them.

    Attributes:
        name: profile name (defaults to the file's stem); description: one line.
        seed: seeds every random stream of the run (64 bits).
        devices, stages: the slot sections; top-level slots (``world``) are fields too.
        workflow, safety: procedure settings.
        calibration: the rig's calibration file (``docs/calibration.md``), relative to the
            profile's folder; None: the nominal (CAD) tool.
        source: the profile file (set by the loader).
    """

    model_config = ConfigDict(extra="forbid")

    name: str = ""
    description: str = ""
    seed: int = Field(default=0, ge=0, le=2**64 - 1)
    devices: SlotGroup = Field(default_factory=SlotGroup)
    stages: SlotGroup = Field(default_factory=SlotGroup)
    workflow: Workflow = Field(default_factory=Workflow)
    safety: SafetyLimits = Field(default_factory=SafetyLimits)
    calibration: str | None = Field(
        default=None, min_length=1,
        description="a calibration file written by `autobiopsy calibrate` (relative to the "
        "profile's folder): its measured T_E_C and T_E_U replace the tool's CAD values")
    source: str = ""

    def slots(self) -> dict[str, list[Slot]]:
        """Every filled slot by kind, in :data:`KINDS` order; a kind that allows a list
        (``KindInfo.many``) may hold several components, the others hold one."""
        out: dict[str, list[Slot]] = {}
        for kind, info in KINDS.items():
            holder = getattr(self, info.section) if info.section else self
            value = getattr(holder, kind, None)
            if value is not None:
                out[kind] = list(value) if isinstance(value, list) else [value]
        return out

    def slot_path(self, kind: str, index: int | None = None) -> str:
        """Dotted profile path of a slot kind (``stages.detector``, ``stages.evaluator.1``)."""
        path = ".".join(slot_path(kind))
        return path if index is None else f"{path}.{index}"


def _slot_field(info: KindInfo) -> tuple[Any, Any]:
    kind_type: Any = (Slot | list[Slot]) if info.many else Slot
    return (kind_type | None, Field(default=None, description=info.summary))


@functools.cache
def _model_for(kinds: tuple[KindInfo, ...]) -> type[Profile]:
    groups: dict[str, Any] = {}
    for section, doc in (("devices", "Device slots. A simulated device takes the profile's "
                          "shared ``world``."),
                         ("stages", "Stage slots, in workflow order. A missing slot ends the "
                          "workflow before the first step that needs it (``partial``).")):
        fields: dict[str, Any] = {k.name: _slot_field(k) for k in kinds if k.section == section}
        group = create_model(section.capitalize(), __base__=SlotGroup, __doc__=doc, **fields)
        groups[section] = (group, Field(default_factory=group))
    top: dict[str, Any] = {k.name: _slot_field(k) for k in kinds if not k.section}
    return create_model("Profile", __base__=Profile, __doc__=Profile.__doc__, **groups, **top)


def profile_model() -> type[Profile]:
    """The profile model of the kinds in :data:`KINDS` now: its ``devices`` and ``stages``
    sections and top-level slots are generated from the kind table (one field per kind, a
    list where the kind allows several). Cached per state of the table, so a kind added at
    run time (a test, a plugin framework built on this one) gets its slot."""
    return _model_for(tuple(KINDS.values()))
