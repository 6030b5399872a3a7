"""Running one calibration on a profile's rig (what ``autobiopsy calibrate`` does)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from autobiopsy.calibration import file as calfile
from autobiopsy.calibration.model import KIND_NAMES, CalibrationFile, CalibrationResult
from autobiopsy.components import Registry, default_registry
from autobiopsy.context import BuildContext
from autobiopsy.errors import CalibrationError, ConfigError, PluginError
from autobiopsy.profiles import Profile
from autobiopsy.stages import Calibrator

log = logging.getLogger("autobiopsy.calibration")

__all__ = ["CalibrationRun", "calibrate", "default_out", "pick_calibrator"]


@dataclass(frozen=True)
class CalibrationRun:
    """One calibration done: its result, the file it went to and that file's contents."""

    result: CalibrationResult
    out: Path
    file: CalibrationFile


def pick_calibrator(profile: Profile, kind: str, registry: Registry,
                    method: str | None = None) -> Calibrator:
    """The calibrator of ``kind``: the component ``method`` if given, else the profile's
    ``stages.calibration`` entry that measures ``kind`` (with its params), else the
    installed component named ``kind``.

    Raises:
        ConfigError: an unknown kind, or a method that measures something else.
    """
    if kind not in KIND_NAMES:
        raise ConfigError([f"calibrate: unknown kind {kind!r}; kinds: {', '.join(KIND_NAMES)}"])
    ctx = BuildContext(seed=profile.seed, safety=profile.safety).for_slot("calibration")
    slots = profile.slots().get("calibration", [])
    chosen = None
    for i, slot in enumerate(slots):
        if method is not None and slot.plugin != method:
            continue
        inst = registry.create("calibration", slot.plugin, ctx, **slot.params)
        if inst.measures == kind:
            chosen = inst
            break
        if method is not None:
            raise ConfigError([f"{profile.source}: {profile.slot_path('calibration', i)}: "
                               f"{slot.plugin!r} measures {inst.measures!r}, not {kind!r}"])
    if chosen is None:
        name = method or kind
        try:
            chosen = registry.create("calibration", name, ctx)
        except PluginError as exc:
            raise ConfigError([f"calibrate {kind}: {exc}"]) from None
        if chosen.measures != kind:
            raise ConfigError([f"calibrate {kind}: {name!r} measures {chosen.measures!r}"])
    assert isinstance(chosen, Calibrator)
    return chosen


def default_out(profile: Profile) -> Path:
    """Where a calibration of ``profile`` is written without ``--out``: the file its
    ``calibration:`` key names, else ``calibration-<profile name>.yaml`` here."""
    if profile.calibration is not None:
        return calfile.resolve(profile.calibration, profile.source)
    return Path(f"calibration-{profile.name or 'profile'}.yaml")


def calibrate(profile: Profile, kind: str, out: str | Path | None = None,
              registry: Registry | None = None, method: str | None = None) -> CalibrationRun:
    """Build ``profile``'s rig, connect its devices, run the calibration of ``kind`` and merge
    its result into the calibration file ``out`` (default :func:`default_out`).

    Raises:
        CalibrationError: too few usable views (nothing is written then); ConfigError;
        device errors.
    """
    from autobiopsy.engine.rig import build_rig

    reg = registry if registry is not None else default_registry()
    calibrator = pick_calibrator(profile, kind, reg, method)
    rig = build_rig(profile, reg)
    try:
        for dev in rig.devices():
            dev.connect()
        result = calibrator.calibrate(rig, log)
    finally:
        arm = rig.get("arm")
        if arm is not None:
            arm.stop()
        for problem in rig.close():
            log.warning("%s", problem)
    if result.kind != kind:
        raise CalibrationError(f"{kind}: the calibrator returned a {result.kind!r} result")
    path = Path(out) if out is not None else default_out(profile)
    merged = calfile.update(path, result, profile=profile.source)
    return CalibrationRun(result=result, out=path, file=merged)
