"""The emulated lab's robot controller, clock and needle guide, on one :class:`SimWorld`.

:class:`EmulatedLab` stands for what runs on the lab's hardware: the iiwa's controller (the
KST server's servo modes, :class:`LabRobot`) and the guide's two servos. Time passes only
when a device is used — a KST set-point lets its period pass (virtual clock of the KST
emulator), a Dynamixel packet its bytes' time on the bus — and then the world is stepped at
its 1 kHz with the robot's controller running in the mode the server is in (so the arm goes
on holding, stiffly or compliantly, while the guide's bus time passes, as the real robot
does between set-points). Steps are whole physics steps; a remainder is carried to the next
advance, so no time is lost or invented.

Backends: :class:`KstLabBackend` (a :class:`~autobiopsy.hardware.kst.emulator.KstBackend`)
and :class:`GuideLabBackend` (a :class:`~autobiopsy.hardware.dynamixel.emulator.DxlBackend`).
Both emulators call them from their own server threads; one lock serialises every use of
the world (the engine's thread is blocked on the wire while they run).

Units: rad, m, N, s; frames: the robot base B.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autobiopsy.hardware.emulated_lab.native_impedance import NativeImpedanceLaw
from autobiopsy.hardware.kst.emulator import (
    IMPEDANCE_CYCLE_S,
    IMPEDANCE_SPEED_FRACTION,
    SERVO_CYCLE_S,
    servo_step,
)
from autobiopsy.hardware.sim.world import SimWorld
from autobiopsy.kinematics import RobotModel

FloatArray = NDArray[np.float64]

__all__ = ["EmulatedLab", "GuideLabBackend", "GuideMechanics", "KstLabBackend", "LabRobot"]

log = logging.getLogger("autobiopsy.hardware.emulated_lab")

PULSES_PER_REV = 4096  # XC330-T288 encoder

IDLE, DIRECT_SERVO, IMPEDANCE = "idle", "direct_servo", "impedance"


class LabRobot:
    """The simulated iiwa's controller as the KST server runs it (see the module docstring).

    - ``idle``: held where it is (the world's stiff position servo).
    - ``direct_servo``: every 1 ms cycle the joint command is the measured position plus the
      server's step ``servo_step(q_sp − q)`` (``getTheDisplacment``), tracked by the world's
      position servo.
    - ``impedance``: the set-point is taken every 30 ms (faster ones overwrite each other),
      the reference joints move towards it at 10 % of the joint speed limits (SmartServo's
      velocity override), and :class:`NativeImpedanceLaw` turns it into torques every step.

    Args:
        world: the simulated rig.
    """

    def __init__(self, world: SimWorld) -> None:
        self.world = world
        self.model = RobotModel(world.description)
        self.dt = world.dt
        self.law = NativeImpedanceLaw(self.model, self.dt,
                                      np.asarray(world.description.tau_max, dtype=float))
        self.mode = IDLE
        q, _, _ = world.joint_states()
        self.setpoint = q
        self._latched = q.copy()
        self._ref = q.copy()
        self._stiffness = (0.0, 0.0, 0.0)
        self._cycle_steps = max(1, round(IMPEDANCE_CYCLE_S / self.dt))
        self._servo_cycles = max(1, round(SERVO_CYCLE_S / self.dt))
        self._steps_in_cycle = 0
        self._vmax = (IMPEDANCE_SPEED_FRACTION * self.dt
                      * np.asarray(world.description.dq_max, dtype=float))
        self._q_min = np.asarray(world.description.q_min, dtype=float)
        self._q_max = np.asarray(world.description.q_max, dtype=float)

    @property
    def stiffness(self) -> tuple[float, float, float]:
        """The impedance's (kT N/m, kR N·m/rad, kN N·m/rad) last configured."""
        return self._stiffness

    def joints(self) -> FloatArray:
        """Measured joint positions (7,), rad."""
        return self.world.joint_states()[0]

    def external_force_b(self) -> FloatArray:
        """The external force on the tool (3,), B, N: the measured contact force (the error
        model's sensor noise included) plus the needle's reaction through the guide — what
        the iiwa's joint-torque estimate sees, without the tool's weight."""
        w = self.world
        f = np.array(w.contact_state().measured_force_b, dtype=float)
        if w.needle_forces.load is not None:
            reaction = w.needle_reaction_b()
            if reaction is not None:
                f = f + reaction[0]
        return f

    def command(self, mode: str, setpoint: FloatArray,
                stiffness: tuple[float, float, float]) -> None:
        """Switch to ``mode`` (``idle``, ``direct_servo``, ``impedance``) with the joint
        set-point ``setpoint`` (rad) and, for impedance, (kT, kR, kN)."""
        sp = np.array(setpoint, dtype=float)
        if mode != self.mode:
            q = self.joints()
            if mode == IDLE:
                self.world.hold_arm()
            elif mode == IMPEDANCE:
                self._ref = q.copy()
                self._latched = sp.copy()
                self._steps_in_cycle = 0
            self.mode = mode
        if mode == IMPEDANCE and tuple(stiffness) != self._stiffness:
            self._stiffness = (float(stiffness[0]), float(stiffness[1]), float(stiffness[2]))
            self.law.configure(*self._stiffness)
        self.setpoint = sp

    def step(self) -> None:
        """One physics step of the world under the current mode."""
        w = self.world
        if self.mode == DIRECT_SERVO:
            q = w.joint_states()[0]
            target = q + servo_step(self.setpoint - q) * self._servo_cycles
            w.command_positions(np.clip(target, self._q_min, self._q_max))
        elif self.mode == IMPEDANCE:
            if self._steps_in_cycle == 0:
                self._latched = self.setpoint.copy()
            self._steps_in_cycle = (self._steps_in_cycle + 1) % self._cycle_steps
            self._ref = self._ref + np.clip(self._latched - self._ref, -self._vmax, self._vmax)
            q, dq, _ = w.joint_states()
            w.command_torques(self.law.torque(q, dq, self._ref))
        w.step(1)


@dataclass(frozen=True)
class GuideMechanics:
    """How the guide's servo shafts move the needle (the emulated hardware's facts).

    Attributes:
        angle_id, insertion_id: servo IDs of the guide and the insertion motors.
        angle_gear_ratio: motor turns per guide turn.
        insertion_lead_m: needle travel per motor turn, m.
        angle_at_stop_rad: the guide's angle at its lower mechanical stop (shaft pulse 0), rad.
        angle_start_rad: where the guide is when the lab starts, rad.
        max_depth_m: the insertion's travel (the upper stop), m.
    """

    angle_id: int = 1
    insertion_id: int = 2
    angle_gear_ratio: float = 1.0
    insertion_lead_m: float = 0.008
    angle_at_stop_rad: float = math.radians(10.0)
    angle_start_rad: float = math.radians(20.0)
    max_depth_m: float = 0.100

    def angle_rad(self, shaft_pulses: float) -> float:
        """Guide angle (rad) of the guide motor's shaft position (pulses above its stop)."""
        return self.angle_at_stop_rad + (shaft_pulses * 2 * math.pi / PULSES_PER_REV
                                         / self.angle_gear_ratio)

    def depth_m(self, shaft_pulses: float) -> float:
        """Insertion depth (m) of the insertion motor's shaft position."""
        return shaft_pulses * self.insertion_lead_m / PULSES_PER_REV

    def angle_pulses(self, angle_rad: float) -> float:
        """Guide motor shaft position (pulses) of a guide angle (rad)."""
        return ((angle_rad - self.angle_at_stop_rad) * self.angle_gear_ratio
                * PULSES_PER_REV / (2 * math.pi))

    def depth_pulses(self, depth_m: float) -> float:
        """Insertion motor shaft position (pulses) of a depth (m)."""
        return depth_m * PULSES_PER_REV / self.insertion_lead_m


class EmulatedLab:
    """The lab's clock, robot controller and guide on ``world`` (see the module docstring).

    Args:
        world: the simulated rig; guide: the guide's mechanics.

    Attributes:
        robot: the :class:`LabRobot`; lock: serialises every use of the world.
        time_s: lab time so far (whole steps), s.
    """

    def __init__(self, world: SimWorld, guide: GuideMechanics | None = None) -> None:
        self.world = world
        self.guide = guide or GuideMechanics()
        self.robot = LabRobot(world)
        self.lock = threading.RLock()
        self._debt_steps = 0.0
        self.steps = 0
        self._needle = world.needle_state()
        #: called (under :attr:`lock`) whenever the world changed: a step or a guide move.
        self.on_change: list[Callable[[], None]] = []

    @property
    def time_s(self) -> float:
        """Lab time so far, s."""
        return self.steps * self.world.dt

    def advance(self, duration_s: float) -> None:
        """Let ``duration_s`` seconds pass: whole physics steps with the robot's controller
        running; the remainder is carried over."""
        with self.lock:
            self._debt_steps += duration_s / self.world.dt
            n = math.floor(self._debt_steps + 1e-9)
            self._debt_steps -= n
            for _ in range(n):
                self.robot.step()
            self.steps += n
            if n:
                self._changed()

    def move_guide(self, angle_rad: float, depth_m: float) -> None:
        """Put the simulated guide at ``angle_rad`` and ``depth_m`` (clipped to its travel)
        when it moved."""
        depth = min(max(depth_m, 0.0), min(self.guide.max_depth_m,
                                           self.world.tool.needle_guide.max_depth_m))
        if depth < 1e-9:
            depth = 0.0
        if (angle_rad, depth) != self._needle:
            with self.lock:
                self.world.set_needle(angle_rad, depth)
                self._changed()
            self._needle = (angle_rad, depth)

    def _changed(self) -> None:
        for callback in self.on_change:
            callback()


class KstLabBackend:
    """The KST emulator's backend: the lab's robot and clock (a
    :class:`~autobiopsy.hardware.kst.emulator.KstBackend`)."""

    def __init__(self, lab: EmulatedLab) -> None:
        self.lab = lab

    def joints(self) -> FloatArray:
        """Measured joints (7,), rad."""
        with self.lab.lock:
            return self.lab.robot.joints()

    def external_force_b(self) -> FloatArray:
        """True external force on the tool (3,), B, N."""
        with self.lab.lock:
            return self.lab.robot.external_force_b()

    def command(self, mode: str, setpoint: FloatArray,
                stiffness: tuple[float, float, float]) -> None:
        """Pass the server's mode and set-point to the robot's controller."""
        with self.lab.lock:
            self.lab.robot.command(mode, setpoint, stiffness)

    def advance(self, duration_s: float) -> None:
        """One set-point's period on the lab clock."""
        self.lab.advance(duration_s)


class GuideLabBackend:
    """The Dynamixel emulator's backend: the shafts move the simulated guide and the bus
    time passes on the lab clock (a :class:`~autobiopsy.hardware.dynamixel.emulator.DxlBackend`).
    Never raises into the bus thread: a problem is logged and counted in :attr:`errors`."""

    def __init__(self, lab: EmulatedLab) -> None:
        self.lab = lab
        self.errors = 0

    def advance(self, duration_s: float, shafts: dict[int, float]) -> None:
        """Move the guide to the shafts' positions, then let ``duration_s`` pass."""
        g = self.lab.guide
        try:
            self.lab.move_guide(g.angle_rad(shafts[g.angle_id]),
                                g.depth_m(shafts[g.insertion_id]))
            self.lab.advance(duration_s)
        except Exception:  # the bus thread must go on answering
            self.errors += 1
            log.exception("emulated lab: moving the simulated guide failed")
