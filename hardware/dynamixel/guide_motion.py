"""What the Dynamixel needle guide and its simulated twin share: one motor's encoder-count
conversions, the configuration sequence of an axis and the guide's state from one poll.

``needle_driver: dynamixel-ings`` (``needle_guide.py``) runs the sequence over the wire;
``needle_driver: pybullet-xm`` (``hardware/emulated_lab/twin_guide.py``) runs the same
transactions on the emulator's servo models without one. Keeping them here keeps the two
issuing the same writes in the same order: the twin's lockstep test
(``tests/emulated_lab/test_emulated_run.py``) depends on it.

Units: joint values in radians (guide) or metres (needle depth along the guide); speeds in
rad/s or m/s; currents in amperes; Profile Velocity in the control table's 0.229 rpm units.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

from autobiopsy.devices import NeedleState
from autobiopsy.errors import NeedleError
from autobiopsy.hardware.dynamixel import control_table as ct
from autobiopsy.hardware.dynamixel.control_table import OperatingMode, Reg

__all__ = ["GuideAxis", "GuideAxisSetup", "Poll", "guide_state"]

Poll = dict[int, tuple[int, int, int, int]]
"""One sync read of the guide's motors: ID → (hardware error, Present Velocity units, Present
Position pulses, Present Current mA)."""

#: The largest Profile Velocity / Velocity Limit of the XC330-T288 (control table units).
MAX_VELOCITY_UNITS = 2047


class GuideAxis:
    """Conversions of one motor: encoder counts ↔ joint value (rad or m).

    Args:
        dxl_id: the servo's ID on the bus.
        per_pulse: joint units (rad or m) per encoder count, before ``direction``.
        direction: +1 or −1, the motor's sense relative to the joint's.
        at_zero: the joint value at the homing reference (the mechanical stop).
    """

    def __init__(self, dxl_id: int, per_pulse: float, direction: int, at_zero: float) -> None:
        self.id = dxl_id
        self.per_pulse = per_pulse * direction  # joint units per encoder count
        self.at_zero = at_zero  # joint value at the homing reference
        self.ref: int | None = None  # encoder count at the stop, once homed
        self.goal: int = 0

    def value(self, pulses: int) -> float:
        """The joint value (rad or m) at encoder count ``pulses``."""
        return self.at_zero + (pulses - (self.ref or 0)) * self.per_pulse

    def pulses(self, value: float) -> int:
        """The whole encoder count nearest the joint value ``value`` (rad or m)."""
        return (self.ref or 0) + round((value - self.at_zero) / self.per_pulse)


class _SetupConfig(Protocol):
    angle_speed_rad_s: float
    insertion_speed_m_s: float
    current_limit_a: float
    homing_current_a: float
    homing_detect_fraction: float
    angle_tolerance_rad: float
    depth_tolerance_m: float


class GuideAxisSetup:
    """The configuration of an axis, the arrival test of a move and the start and end of a
    homing seek, for a driver that provides ``config`` (speeds, currents, tolerances),
    ``_angle`` / ``_depth`` (:class:`GuideAxis`), ``_write(id, address, size, value)``,
    ``_poll()`` (ID → (hardware error, velocity, position, current)), ``_check_faults(poll)``
    and ``_sync_goals(angle_goal, depth_goal)``. The polling loops stay the drivers' own: the
    adapter waits on the wall clock, the twin counts polls."""

    config: Any
    _angle: GuideAxis
    _depth: GuideAxis

    def _write(self, dxl_id: int, address: int, size: int, value: int) -> None:
        raise NotImplementedError

    def _poll(self) -> dict[int, tuple[int, int, int, int]]:
        raise NotImplementedError

    def _sync_goals(self, angle_goal: int, depth_goal: int) -> None:
        raise NotImplementedError

    def _check_faults(self, poll: dict[int, tuple[int, int, int, int]]) -> None:
        raise NotImplementedError

    def _arrived(self, poll: dict[int, tuple[int, int, int, int]],
                 goals: dict[int, int]) -> bool:
        """Both motors within tolerance of their ``goals`` (encoder counts, by ID; at least
        one count) and still."""
        cfg: _SetupConfig = self.config
        tol = {self._angle.id: cfg.angle_tolerance_rad / abs(self._angle.per_pulse),
               self._depth.id: cfg.depth_tolerance_m / abs(self._depth.per_pulse)}
        return all(abs(poll[i][2] - goals[i]) <= max(tol[i], 1.0) and poll[i][1] == 0
                   for i in goals)

    def _start_seek(self, axis: GuideAxis, travel: float, speed: float) -> tuple[int, float]:
        """Drive ``axis`` toward its lower stop: the homing current and ``speed`` (rad/s or
        m/s), a goal ``travel`` (rad or m) below where it is, the other motor held. Returns
        the goal (counts) and the current (mA) that marks the stop."""
        cfg: _SetupConfig = self.config
        other = self._depth if axis is self._angle else self._angle
        poll = self._poll()
        self._check_faults(poll)
        here = poll[axis.id][2]
        other.goal = poll[other.id][2] if other.ref is None else other.goal
        homing_ma = round(cfg.homing_current_a * 1e3)
        self._write(axis.id, Reg.GOAL_CURRENT, 2, homing_ma)
        self._write(axis.id, Reg.PROFILE_VELOCITY, 4, self._velocity_units(axis, speed))
        target = int(here - math.copysign(round(travel / abs(axis.per_pulse)), axis.per_pulse))
        goals = {axis.id: target, other.id: other.goal}
        self._sync_goals(goals[self._angle.id], goals[self._depth.id])
        return target, cfg.homing_detect_fraction * homing_ma

    def _finish_seek(self, axis: GuideAxis, position: int) -> None:
        """``position`` (counts) is ``axis``'s zero: hold there, back to the move's current
        limit and speed."""
        cfg: _SetupConfig = self.config
        axis.ref = position
        self._sync_goals(*(position if a is axis else a.goal
                           for a in (self._angle, self._depth)))
        self._write(axis.id, Reg.GOAL_CURRENT, 2, round(cfg.current_limit_a * 1e3))
        self._write(axis.id, Reg.PROFILE_VELOCITY, 4, self._velocity_units(
            axis, cfg.angle_speed_rad_s if axis is self._angle else cfg.insertion_speed_m_s))

    def _configure(self, axis: GuideAxis) -> None:
        """Torque off; Operating Mode 5 (current-based position) and the Current and Velocity
        Limits (EEPROM); Goal Current and Profile Velocity; torque on, holding where the
        motors are (both goals set to the positions read)."""
        cfg: _SetupConfig = self.config
        self._write(axis.id, Reg.TORQUE_ENABLE, 1, 0)
        self._write(axis.id, Reg.OPERATING_MODE, 1, OperatingMode.CURRENT_BASED_POSITION)
        self._write(axis.id, Reg.CURRENT_LIMIT, 2, round(cfg.current_limit_a * 1e3))
        speed = cfg.angle_speed_rad_s if axis is self._angle else cfg.insertion_speed_m_s
        units = self._velocity_units(axis, speed)
        self._write(axis.id, Reg.VELOCITY_LIMIT, 4, max(units, 1))
        self._write(axis.id, Reg.GOAL_CURRENT, 2, round(cfg.current_limit_a * 1e3))
        self._write(axis.id, Reg.PROFILE_VELOCITY, 4, units)
        self._write(axis.id, Reg.TORQUE_ENABLE, 1, 1)
        poll = self._poll()
        axis.goal = poll[axis.id][2]
        self._sync_goals(*(poll[a.id][2] for a in (self._angle, self._depth)))

    def _velocity_units(self, axis: GuideAxis, speed: float) -> int:
        """Profile Velocity units (0.229 rpm) of a joint speed (rad/s or m/s) on ``axis``.

        Raises:
            NeedleError: the speed needs more than the XC330-T288's 2047 units.
        """
        motor_rad_s = speed / abs(axis.per_pulse) * 2 * math.pi / ct.PULSES_PER_REV
        units = round(ct.rad_s_to_velocity_units(motor_rad_s))
        if units > MAX_VELOCITY_UNITS:
            raise NeedleError(f"speed {speed:g} needs {units} velocity units on ID {axis.id}; "
                              f"the XC330-T288 allows {MAX_VELOCITY_UNITS}")
        return max(units, 1)


def guide_state(angle: GuideAxis, depth: GuideAxis, poll: Poll, homed: bool) -> NeedleState:
    """The guide's :class:`~autobiopsy.model.NeedleState` from one poll of its two motors:
    joint values (0 before homing; the depth also once its reference is known), moving when
    either motor turns, every motor's hardware error named, currents in amperes."""
    a, d = poll[angle.id], poll[depth.id]
    faults = tuple(f"ID {i}: {name}" for i, (hw, *_r) in poll.items()
                   for name in ct.hardware_error_names(hw))
    return NeedleState(
        angle_rad=angle.value(a[2]) if homed else 0.0,
        depth_m=depth.value(d[2]) if homed or depth.ref is not None else 0.0,
        homed=homed, moving=a[1] != 0 or d[1] != 0, faults=faults,
        motor_current_a=(a[3] * ct.CURRENT_UNIT_A, d[3] * ct.CURRENT_UNIT_A))
