"""Using a calibration: the calibrated tool model, and the arm that reports it.

Everything that needs ``T_E^U`` or ``T_E^C`` (the engine's steps, the controllers' inverse
kinematics, the planners) reads ``arm.tool``. :func:`use_tool` makes an arm's ``tool`` return
the calibrated model instead of its nominal (CAD) one, for any :class:`~autobiopsy.devices.Arm`
(simulated, emulated or real): the arm's class is swapped for a subclass (made once per arm
class) whose ``tool`` property returns the model the arm was given, so ``isinstance`` checks and
every other method are those of the arm itself. :func:`nominal_tool` still gives the CAD model
(a calibration starts from it).

With a non-zero time offset δ (``time-offset``), :func:`apply` also makes the arm record its
states (:func:`record_states`): every :class:`~autobiopsy.devices.ArmState` its ``state()``,
``servo_joint_positions``, ``servo_joint_torques`` and ``servo_impedance_setpoint`` return goes
into a bounded :class:`~autobiopsy.pose_track.PoseTrack` of flange poses (``T_B^E``), on the
clock the calibration measured δ on (:func:`time_offset_host_clock`), so the engine can stamp a
frame with the probe pose at its timestamp + δ (``acquire`` in
``autobiopsy.engine.steps.scan``). Without an offset nothing is recorded and no call costs
more.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from autobiopsy.calibration.model import CalibrationFile
from autobiopsy.devices import Arm, ArmState, Capability
from autobiopsy.pose_track import PoseTrack, PoseTrackError
from autobiopsy.tool import ToolModel

_ATTR = "_autobiopsy_calibrated_tool"
_TRACK_ATTR = "_autobiopsy_state_track"
RECORDED_METHODS = ("state", "servo_joint_positions", "servo_joint_torques",
                    "servo_impedance_setpoint")
"""The :class:`~autobiopsy.devices.Arm` methods whose returned states :func:`record_states`
records."""
MIN_SPAN_S = 2.0
"""The least time (s) an arm's state track reaches back (:func:`record_states`)."""
log = logging.getLogger(__name__)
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
    results are read from there by the planners and the engine), the arm's tool model
    replaced by the calibrated one, and, with a non-zero time offset, the arm's states
    recorded (:func:`record_states`, on the calibration's clock). ``None`` puts the nominal
    model back and stops the recording."""
    rig.calibration = calibration
    arm = rig.get("arm")
    if isinstance(arm, Arm):
        use_tool(arm, None if calibration is None
                 else calibrated_tool(nominal_tool(arm), calibration))
        delta = time_offset_s(calibration)
        if delta != 0.0:
            record_states(arm, host_clock=time_offset_host_clock(calibration),
                          span_s=max(MIN_SPAN_S, 4.0 * abs(delta)))
        else:
            stop_recording(arm)


@dataclass
class StateTrack:
    """An arm's recorded flange poses (:func:`record_states`).

    Attributes:
        track: ``T_B^E`` (4 × 4) at the states' times, the last ``span_s`` or so.
        host_clock: the times are the states' ``host_time_s`` (the host's receive times),
            else their ``time_s`` (the arm's own clock).
        span_s: how far back the track is meant to reach, s.
        missing_host_time: states on the host clock arrived without ``host_time_s`` (not
            recorded; the engine refuses to stamp frames from such a track).
        restarts: how often the arm's clock went back and the track started again.
    """

    track: PoseTrack
    host_clock: bool
    span_s: float
    missing_host_time: bool = False
    restarts: int = 0
    _origin: dict[str, Callable[..., ArmState]] = field(default_factory=dict, repr=False)

    def time_of(self, state: ArmState) -> float | None:
        """``state``'s time on this track's clock, s (None: no host time on a host track)."""
        return state.host_time_s if self.host_clock else state.time_s

    def add(self, state: ArmState) -> None:
        """Record ``state``'s flange pose at its time (a clock that went back restarts the
        track, with a warning)."""
        t = self.time_of(state)
        if t is None:
            self.missing_host_time = True
            return
        try:
            self.track.append(t, state.flange_pose.matrix)
        except PoseTrackError:
            self.restarts += 1
            log.warning("the arm's clock went back (%.6f s after %.6f s): its state track "
                        "starts again", t, self.track.newest_s)
            self.track.clear()
            self.track.append(t, state.flange_pose.matrix)


def _shortest_period(arm: Arm) -> float:
    """The shortest control period (s) of the arm's modes (the densest its states come)."""
    periods = [float(arm.control_period_s)]
    for mode in (Capability.JOINT_POSITION, Capability.JOINT_TORQUE,
                 Capability.NATIVE_IMPEDANCE):
        try:
            periods.append(float(arm.period_for(mode)))
        except Exception:  # a mode the arm lacks may refuse; the others answer
            continue
    good = [p for p in periods if math.isfinite(p) and p > 0.0]
    return min(good) if good else 1e-3


def record_states(arm: Arm, *, host_clock: bool, span_s: float = MIN_SPAN_S) -> StateTrack:
    """Make ``arm`` record every state its :data:`RECORDED_METHODS` return into a
    :class:`StateTrack` (kept on the arm, :func:`state_track`) reaching about ``span_s``
    seconds back at the arm's shortest control period; ``host_clock``: on the states'
    ``host_time_s`` (else ``time_s``). The methods are wrapped on the instance (its class and
    every other method unchanged); each call then costs one append. A second call replaces
    the recording (a new, empty track)."""
    stop_recording(arm)
    rec = StateTrack(track=PoseTrack.for_span(span_s, _shortest_period(arm)),
                     host_clock=host_clock, span_s=span_s)
    for name in RECORDED_METHODS:
        method = getattr(arm, name)
        rec._origin[name] = method

        def recorded(*args: Any, _method: Callable[..., ArmState] = method,
                     **kwargs: Any) -> ArmState:
            st = _method(*args, **kwargs)
            rec.add(st)
            return st

        functools.update_wrapper(recorded, method)
        arm.__dict__[name] = recorded
    arm.__dict__[_TRACK_ATTR] = rec
    return rec


def stop_recording(arm: Arm) -> None:
    """Undo :func:`record_states` (nothing when the arm does not record)."""
    rec = arm.__dict__.pop(_TRACK_ATTR, None)
    if rec is not None:
        for name in rec._origin:
            arm.__dict__.pop(name, None)


def state_track(arm: Any) -> StateTrack | None:
    """The arm's :class:`StateTrack` when it records its states (:func:`record_states`)."""
    return getattr(arm, "__dict__", {}).get(_TRACK_ATTR)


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


def time_offset_host_clock(calibration: CalibrationFile | None) -> bool:
    """Whether ``calibration``'s time offset was measured on the host's receive times
    (``extra.host_clock`` 1: the frames' and arm states' ``host_time_s``) rather than the
    devices' own clocks; False without one."""
    result = calibration.get("time-offset") if calibration is not None else None
    if result is None:
        return False
    flag = result.extra.get("host_clock", 0.0)
    return bool(flag) if isinstance(flag, float | int) else False


__all__ = ["MIN_SPAN_S", "RECORDED_METHODS", "StateTrack", "apply", "calibrated_tool",
           "guide_offset_rad", "nominal_tool", "record_states", "state_track",
           "stop_recording", "time_offset_host_clock", "time_offset_s", "use_tool"]
