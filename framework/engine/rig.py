"""Building the components a profile names: the shared world, the devices and the stages."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

from autobiopsy.components import DEVICE_KINDS, STAGE_KINDS, Registry
from autobiopsy.context import BuildContext
from autobiopsy.devices import Arm, DepthCamera, Device, NeedleDriver, UltrasoundSource, World
from autobiopsy.errors import ConfigError
from autobiopsy.profiles import Profile
from autobiopsy.stages import (
    Clusterer,
    Controller,
    Evaluator,
    KeypointDetector,
    LesionDetector,
    NeedlePlanner,
    Registration,
    ScanPlanner,
)

log = logging.getLogger("autobiopsy.engine")


@dataclass
class Rig:
    """Everything a run uses, by slot. Missing slots are None."""

    world: World | None = None
    arm: Arm | None = None
    camera: DepthCamera | None = None
    ultrasound: UltrasoundSource | None = None
    needle_driver: NeedleDriver | None = None
    keypoints: KeypointDetector | None = None
    registration: Registration | None = None
    planner: ScanPlanner | None = None
    controller: Controller | None = None
    detector: LesionDetector | None = None
    clusterer: Clusterer | None = None
    needle_planner: NeedlePlanner | None = None
    evaluator: Evaluator | None = None
    components: dict[str, str] = field(default_factory=dict)

    def devices(self) -> list[Device]:
        """The devices, in connection order."""
        return [d for d in (self.arm, self.needle_driver, self.camera, self.ultrasound)
                if d is not None]

    def close(self) -> list[str]:
        """Close devices then the world; returns problems met (never raises)."""
        problems = []
        for dev in reversed(self.devices()):
            try:
                dev.close()
            except Exception as exc:  # closing must go on for the others
                problems.append(f"closing {dev.name}: {type(exc).__name__}: {exc}")
        if self.world is not None:
            try:
                self.world.close()
            except Exception as exc:
                problems.append(f"closing world: {type(exc).__name__}: {exc}")
        return problems


def build_rig(profile: Profile, registry: Registry) -> Rig:
    """Create every component of ``profile`` (world first, so devices can share it).

    Raises :class:`ConfigError` naming the slot when a factory rejects its parameters.
    """
    rig = Rig()
    base = BuildContext(seed=profile.seed, safety=profile.safety)
    slots = profile.slots()
    order = ["world", *DEVICE_KINDS, *STAGE_KINDS]
    for kind in order:
        slot = slots.get(kind)
        if slot is None:
            continue
        ctx = base.for_slot(kind)
        ctx.world = rig.world
        try:
            instance: Any = registry.create(kind, slot.plugin, ctx, **slot.params)
        except ConfigError as exc:
            where = f"{profile.source}: " if profile.source else ""
            raise ConfigError([f"{where}{profile.slot_path(kind)}: {p}"
                               for p in exc.problems]) from None
        setattr(rig, kind, instance)
        comp = registry.get(kind, slot.plugin)
        rig.components[kind] = f"{slot.plugin} ({comp.distribution} {comp.version})".strip()
        if kind == "world":
            base.world = instance
    return rig
