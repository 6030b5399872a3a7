"""Using a calibration: the calibrated tool model, and the arm that reports it.

Everything that needs ``T_E^U`` or ``T_E^C`` (the engine's steps, the controllers' inverse
kinematics, the planners) reads ``arm.tool``. :func:`use_tool` makes an arm's ``tool`` return
the calibrated model instead of its nominal (CAD) one, for any :class:`~autobiopsy.devices.Arm`
(simulated, emulated or real): the arm's class is swapped for a subclass (made once per arm
class) whose ``tool`` property returns the model the arm was given, so ``isinstance`` checks and
every other method are those of the arm itself. :func:`nominal_tool` still gives the CAD model
(a calibration starts from it).
"""

from __future__ import annotations

from typing import Any

from autobiopsy.calibration.model import CalibrationFile
from autobiopsy.devices import Arm
from autobiopsy.tool import ToolModel

_ATTR = "_autobiopsy_calibrated_tool"
_CLASSES: dict[type, type] = {}


def calibrated_tool(tool: ToolModel, calibration: CalibrationFile | None) -> ToolModel:
    """``tool`` with the measured ``T_E_C`` (hand-eye) and ``T_E_U`` (probe) of
    ``calibration`` in place of its nominal ones; unchanged for kinds the file lacks."""
    if calibration is None:
        return tool
    update: dict[str, Any] = {}
    hand_eye, probe = calibration.get("hand-eye"), calibration.get("probe")
    if hand_eye is not None and hand_eye.T_E_C is not None:
        update["T_E_C"] = hand_eye.T_E_C
    if probe is not None and probe.T_E_U is not None:
        update["T_E_U"] = probe.T_E_U
    return tool.model_copy(update=update) if update else tool


def _calibrated_class(cls: type) -> type:
    if getattr(cls, "_autobiopsy_nominal_class", None) is not None:
        return cls
    if cls not in _CLASSES:
        def tool(self: Any) -> ToolModel:
            return getattr(self, _ATTR)

        _CLASSES[cls] = type(cls.__name__, (cls,), {
            "tool": property(tool, doc="The calibrated tool model (see "
                             "autobiopsy.calibration.apply)."),
            "_autobiopsy_nominal_class": cls,
            "__module__": cls.__module__,
            "__qualname__": cls.__qualname__,
        })
    return _CLASSES[cls]


def nominal_tool(arm: Arm) -> ToolModel:
    """The arm's nominal (CAD) tool model, whether or not a calibration is in use."""
    nominal_cls = getattr(type(arm), "_autobiopsy_nominal_class", None)
    if nominal_cls is None:
        return arm.tool
    prop = nominal_cls.tool
    return prop.fget(arm)


def use_tool(arm: Arm, tool: ToolModel | None) -> None:
    """Make ``arm.tool`` return ``tool`` from now on (None: the nominal model again)."""
    if tool is None:
        nominal_cls = getattr(type(arm), "_autobiopsy_nominal_class", None)
        if nominal_cls is not None:
            arm.__class__ = nominal_cls
        arm.__dict__.pop(_ATTR, None)
        return
    setattr(arm, _ATTR, tool)
    arm.__class__ = _calibrated_class(type(arm))


def apply(rig: Any, calibration: CalibrationFile | None) -> None:
    """Use ``calibration`` in ``rig``: kept as ``rig.calibration`` (the guide and time-offset
    results are read from there by the planners and the engine) and the arm's tool model
    replaced by the calibrated one. ``None`` puts the nominal model back."""
    rig.calibration = calibration
    arm = rig.get("arm")
    if isinstance(arm, Arm):
        use_tool(arm, None if calibration is None
                 else calibrated_tool(nominal_tool(arm), calibration))


def guide_offset_rad(calibration: CalibrationFile | None) -> float:
    """The needle guide's systematic offset (true − commanded angle, rad) of ``calibration``'s
    ``guide`` result, 0 without one: the engine commands ``planned − offset``."""
    result = calibration.get("guide") if calibration is not None else None
    if result is None or result.guide is None:
        return 0.0
    return float(result.guide.offset_rad)


def time_offset_s(calibration: CalibrationFile | None) -> float:
    """``calibration``'s ``time-offset`` result δ (a frame's true acquisition time − its
    timestamp, s), 0 without one."""
    result = calibration.get("time-offset") if calibration is not None else None
    if result is None or result.time_offset_s is None:
        return 0.0
    return float(result.time_offset_s)


__all__ = ["apply", "calibrated_tool", "guide_offset_rad", "nominal_tool", "time_offset_s",
           "use_tool"]
