"""``arm: pybullet-kst``: the simulated iiwa with the KST's control modes and periods, without
the wire — the like-for-like twin of ``arm: kst-iiwa`` on ``world: emulated-lab``.

It drives the same :class:`~autobiopsy.hardware.emulated_lab.lab.LabRobot` the KST emulator's
backend drives: a direct-servo set-point lets ``servo_period_s`` pass under the server's step
law, an impedance set-point ``impedance_period_s`` under the native Cartesian impedance (kT,
kR, kN; damping 0.7 only; the 100 mm stiffness centre). What it reports is what the KST arm
reports: joints measured at the end of the period, the force read with the set-point (so one
period old), forces only (no moments, no contact flag), the wrench "measured in U". So a
simulated run with this arm and a run of ``kst-iiwa`` on the emulated lab differ only by the
wire (numbers round-trip exactly), the guide's driver and the time their moves take.

Capabilities: ``JOINT_POSITION``, ``NATIVE_IMPEDANCE``, ``FORCE_SENSING``, ``SIMULATED``
(no ``JOINT_TORQUE``: the ``impedance`` controller uses the native path, as on the KUKA).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from autobiopsy.context import BuildContext
from autobiopsy.devices import Arm, ArmState, Capability, ImpedanceSettings, RobotDescription
from autobiopsy.errors import ControlError, DeviceFault, JointLimitExceeded
from autobiopsy.hardware.emulated_lab.config import KstTwinConfig
from autobiopsy.hardware.emulated_lab.lab import DIRECT_SERVO, IDLE, IMPEDANCE, EmulatedLab
from autobiopsy.hardware.emulated_lab.native_impedance import SUNRISE_DAMPING_RATIO
from autobiopsy.hardware.kst.modes import KstPeriods
from autobiopsy.hardware.sim.world import SimWorld, world_from_context
from autobiopsy.model import Pose
from autobiopsy.tool import ToolModel

FloatArray = NDArray[np.float64]

__all__ = ["KstTwinArm", "KstTwinConfig", "make_arm"]

GRAVITY = 9.81


class KstTwinArm(KstPeriods, Arm):
    """The simulated iiwa in the KST's modes (see the module docstring)."""

    capabilities: ClassVar[frozenset[Capability]] = frozenset({
        Capability.JOINT_POSITION, Capability.NATIVE_IMPEDANCE, Capability.FORCE_SENSING,
        Capability.SIMULATED})
    config: KstTwinConfig

    def __init__(self, config: KstTwinConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self._lab: EmulatedLab | None = None
        self._mode: Capability | None = None
        self._force_b = np.zeros(3)
        self._q = np.zeros(7)
        self._dq = np.zeros(7)
        self._q_last = np.zeros(7)
        self._counts = {"setpoints": 0, "servo_sessions": 0, "impedance_sessions": 0}

    # --- model -----------------------------------------------------------------------------
    @property
    def world(self) -> SimWorld:
        """The shared world."""
        return world_from_context(self.context, "arm.pybullet-kst")

    @property
    def description(self) -> RobotDescription:
        """iiwa 7 R800 kinematics and limits (with the tool)."""
        return self.world.description

    @property
    def tool(self) -> ToolModel:
        """The nominal tool."""
        return self.world.tool

    # --- lifecycle -------------------------------------------------------------------------
    def _connect(self) -> None:
        world = self.world
        if world.closed:
            raise DeviceFault("the simulated world is closed", device=self.name)
        from autobiopsy.hardware.emulated_lab.twin_guide import shared_lab

        self._lab = shared_lab(world)  # the one lab clock `needle_driver: pybullet-xm` uses
        world.hold_arm()
        self._lab.robot.command(IDLE, self._lab.robot.joints(), (0.0, 0.0, 0.0))
        self._mode = None
        self._q = self._lab.robot.joints()
        self._q_last = self._q
        self._force_b = self._lab.robot.external_force_b()

    def _close(self) -> None:
        self.stop()

    @property
    def lab(self) -> EmulatedLab:
        """The lab clock and robot controller this arm drives."""
        self._require_connected()
        assert self._lab is not None
        return self._lab

    def _tcp_rotation(self, q: FloatArray) -> FloatArray:
        """Rotation of the probe frame U in B at joints ``q`` (nominal tool)."""
        return (self.lab.robot.model.fk(q)[:3, :3]
                @ np.asarray(self.tool.T_E_U.matrix, dtype=float)[:3, :3])

    # --- state -----------------------------------------------------------------------------
    def _state(self) -> ArmState:
        flange = Pose.model_construct(matrix=self.lab.robot.model.fk(self._q), parent="B",
                                      child="E")
        wrench = np.zeros(6)
        wrench[:3] = self._force_b
        return ArmState.model_construct(
            time_s=self.world.time_s, q=self._q.copy(), dq=self._dq.copy(), tau=np.zeros(7),
            flange_pose=flange, wrench=wrench, in_contact=None, wrench_measured_in="U",
            host_time_s=None, source_time_s=None)

    def state(self) -> ArmState:
        """Joints now; when idle also the force now (during a servo: the last set-point's)."""
        self._require_connected()
        robot = self.lab.robot
        self._q = robot.joints()
        self._q_last = self._q
        if self._mode is None:
            self._force_b = robot.external_force_b()
        return self._state()

    # --- motion ----------------------------------------------------------------------------
    def _setpoint(self, q: np.ndarray, mode: Capability, name: str) -> ArmState:
        qc = np.asarray(q, dtype=float)
        if qc.shape != (7,) or not np.all(np.isfinite(qc)):
            raise JointLimitExceeded(f"a joint set-point is 7 finite values (rad), got {qc!r}")
        lab = self.lab
        period = self.period_for(mode)
        robot = lab.robot
        q_before = robot.joints()
        force_b = robot.external_force_b()  # the reply: measured before the period
        robot.command(name, qc, robot.stiffness)
        lab.advance(period)
        self._q = robot.joints()
        self._dq = (self._q - self._q_last) / period
        self._q_last = self._q
        # The KST arm turns the force (sent in TCP axes at the joints before the period, with
        # the tool's weight outside impedance) to B with the joints read after it: the same.
        R = self._tcp_rotation(self._q) @ self._tcp_rotation(q_before).T
        weight = (np.zeros(3) if mode is Capability.NATIVE_IMPEDANCE
                  else np.array([0.0, 0.0, self.tool.mass_kg * GRAVITY]))
        self._force_b = R @ (force_b - weight) + weight
        self._counts["setpoints"] += 1
        return self._state()

    def servo_joint_positions(self, q: np.ndarray) -> ArmState:
        """One direct-servo set-point ``q`` (rad) for ``servo_period_s``.

        Raises:
            ControlError: an impedance session is running.
        """
        self._require_connected()
        if self._mode is Capability.NATIVE_IMPEDANCE:
            raise ControlError("joint positions sent during an impedance session; call "
                               "stop_impedance() first")
        if self._mode is None:
            self._mode = Capability.JOINT_POSITION
            self._counts["servo_sessions"] += 1
        return self._setpoint(q, Capability.JOINT_POSITION, DIRECT_SERVO)

    def start_impedance(self, settings: ImpedanceSettings) -> None:
        """Start the native Cartesian impedance (kT, kR, kN) at the measured joints.

        Raises:
            ControlError: a damping ratio other than Sunrise's 0.7 (KST cannot set it).
        """
        if not math.isclose(settings.damping_ratio, SUNRISE_DAMPING_RATIO, abs_tol=1e-9):
            raise ControlError(f"KST cannot set the impedance damping: damping_ratio must be "
                               f"{SUNRISE_DAMPING_RATIO} (Sunrise's default), got "
                               f"{settings.damping_ratio}")
        robot = self.lab.robot
        q = robot.joints()
        robot.command(IDLE, q, (0.0, 0.0, 0.0))
        # The KST arm re-initialises the server's joint set-point with a `jp_` before the
        # session (the server does not reset joint 1's): one direct-servo period, held idle.
        self.lab.advance(self.config.servo_period_s)
        robot.command(IMPEDANCE, q, (settings.stiffness_trans_n_per_m,
                                     settings.stiffness_rot_nm_per_rad,
                                     settings.stiffness_null))
        self._q = self._q_last = q
        self._dq = np.zeros(7)
        self._mode = Capability.NATIVE_IMPEDANCE
        self._counts["impedance_sessions"] += 1

    def servo_impedance_setpoint(self, q: np.ndarray) -> ArmState:
        """One impedance set-point ``q`` (rad) for ``impedance_period_s``.

        Raises:
            ControlError: no impedance session runs.
        """
        self._require_connected()
        if self._mode is not Capability.NATIVE_IMPEDANCE:
            raise ControlError("impedance set-point without an impedance session; call "
                               "start_impedance() first")
        return self._setpoint(q, Capability.NATIVE_IMPEDANCE, IMPEDANCE)

    def stop_impedance(self) -> None:
        """End the impedance session; the arm holds position."""
        if self._mode is Capability.NATIVE_IMPEDANCE:
            self.stop()

    def stop(self) -> None:
        """Hold where the arm is. Never raises (also after the world closed)."""
        self._mode = None
        lab = self._lab
        if lab is None or lab.world.closed:
            return
        lab.robot.command(IDLE, lab.robot.joints(), (0.0, 0.0, 0.0))

    def stats(self) -> dict[str, Any]:
        """Set-points and sessions, the periods, and the world's real-time factor."""
        out: dict[str, Any] = {**self._counts, "servo_period_s": self.config.servo_period_s,
                               "impedance_period_s": self.config.impedance_period_s}
        if self._lab is not None and not self._lab.world.closed:
            out.update(self._lab.world.stats())
        return out


def make_arm(config: KstTwinConfig, context: BuildContext) -> KstTwinArm:
    """Factory of ``arm: pybullet-kst`` (needs ``context.world``)."""
    if context.world is None:
        world_from_context(context, "arm.pybullet-kst")  # raises the ConfigError
    return KstTwinArm(config, context)
