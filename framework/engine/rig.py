"""Building the components a profile names — the shared world, the devices and the stages —
in the order of the kind table, and holding them by kind."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

from autobiopsy.calibration import CalibrationFile
from autobiopsy.components import KINDS, Registry
from autobiopsy.context import BuildContext
from autobiopsy.devices import Device, World
from autobiopsy.errors import ConfigError, PluginError
from autobiopsy.profiles import Profile

log = logging.getLogger("autobiopsy.engine")


@dataclass
class Rig:
    """Everything a run uses, by kind (a key of :data:`~autobiopsy.components.KINDS`).

    Attributes:
        slots: kind -> list of ``(component name, instance)``; one entry per component, several
            only where the kind allows a list (``KindInfo.many``).
        components: kind (``evaluator.1`` for a second one) -> ``"plugin (distribution
            version)"``, for the report.
        calibration: the profile's calibration file
            (:class:`~autobiopsy.calibration.CalibrationFile`), or None: the arm's tool then
            has the nominal (CAD) ``T_E_C`` and ``T_E_U``; with one, the measured ones
            (:func:`autobiopsy.calibration.apply.apply`), and the guide and time-offset results
            are read from here by whoever uses them.
    """

    slots: dict[str, list[tuple[str, Any]]] = field(default_factory=dict)
    components: dict[str, str] = field(default_factory=dict)
    calibration: CalibrationFile | None = None

    def has(self, kind: str) -> bool:
        """Whether the profile fills ``kind``."""
        return bool(self.slots.get(kind))

    def get(self, kind: str) -> Any:
        """The (first) component of ``kind``, or None."""
        entries = self.slots.get(kind)
        return entries[0][1] if entries else None

    def one(self, kind: str) -> Any:
        """The component of ``kind``; ``PluginError`` if the slot is empty (a step that
        declares ``kind`` in ``needs`` never sees that)."""
        entries = self.slots.get(kind)
        if not entries:
            raise PluginError(f"no {kind} in this rig")
        return entries[0][1]

    def named(self, kind: str) -> list[tuple[str, Any]]:
        """Every ``(name, component)`` of ``kind``, in profile order."""
        return list(self.slots.get(kind, []))

    @property
    def world(self) -> World | None:
        """The shared simulated world, or None."""
        world = self.get("world")
        return world if isinstance(world, World) else None

    def devices(self) -> list[Device]:
        """The devices, in connection order (the kind table's)."""
        return [inst for kind, info in KINDS.items() if info.section == "devices"
                for _, inst in self.slots.get(kind, [])]

    def close(self) -> list[str]:
        """Close devices (last connected first) then the other components that hold
        resources (the world); returns the problems met (never raises)."""
        problems = []
        for dev in reversed(self.devices()):
            try:
                dev.close()
            except Exception as exc:  # closing must go on for the others
                problems.append(f"closing {dev.name}: {type(exc).__name__}: {exc}")
        world = self.world
        if world is not None:
            try:
                world.close()
            except Exception as exc:
                problems.append(f"closing world: {type(exc).__name__}: {exc}")
        return problems


#: A device parameter with this value is taken from the world (:meth:`World.device_params`).
FROM_WORLD = "world"


def world_params(world: Any, kind: str, plugin: str, params: dict[str, Any]) -> dict[str, Any]:
    """``params`` of the slot ``kind`` with the values written as ``world`` taken from the
    world's :meth:`~autobiopsy.devices.World.device_params` (all published parameters are
    then used); unchanged when none is written so.

    Raises:
        ConfigError: a ``world`` value the world does not publish (or no world that
            publishes), or a profile value that contradicts a published one.
    """
    asked = sorted(k for k, v in params.items() if isinstance(v, str) and v == FROM_WORLD)
    if not asked:
        return params
    published = world.device_params(kind, plugin) if isinstance(world, World) else {}
    problems = [f"params.{k}: `{FROM_WORLD}`, but the world "
                f"({type(world).__name__ if world is not None else 'none'}) publishes no "
                f"{k!r} for {kind} {plugin!r}" for k in asked if k not in published]
    problems += [f"params.{k}: {params[k]!r} contradicts the world's {published[k]!r} (leave "
                 f"it out or write `{FROM_WORLD}`)" for k in sorted(published)
                 if k in params and k not in asked and params[k] != published[k]]
    if problems:
        raise ConfigError(problems)
    return {**params, **published}


def build_rig(profile: Profile, registry: Registry) -> Rig:
    """Create every component of ``profile`` in kind-table order (the world first, so the
    devices can share it through ``BuildContext.world``).

    Raises:
        ConfigError: naming the slot when a factory rejects its parameters.
    """
    rig = Rig()
    base = BuildContext(seed=profile.seed, safety=profile.safety)
    filled = profile.slots()
    for kind in KINDS:
        many = KINDS[kind].many
        for i, slot in enumerate(filled.get(kind, [])):
            ctx = base.for_slot(kind)
            path = profile.slot_path(kind, i if many else None)
            key = kind if i == 0 else f"{kind}.{i}"
            try:
                params = world_params(base.world, kind, slot.plugin, slot.params)
                instance: Any = registry.create(kind, slot.plugin, ctx, **params)
            except ConfigError as exc:
                where = f"{profile.source}: " if profile.source else ""
                raise ConfigError([f"{where}{path}: {p}" for p in exc.problems]) from None
            rig.slots.setdefault(kind, []).append((slot.plugin, instance))
            comp = registry.get(kind, slot.plugin)
            rig.components[key] = f"{slot.plugin} ({comp.distribution} {comp.version})"
            if kind == "world":
                base.world = instance
    if profile.calibration is not None:
        from autobiopsy.calibration import apply, file

        apply.apply(rig, file.read(file.resolve(profile.calibration, profile.source)))
    return rig
