"""``arm: kst-iiwa``: the KUKA LBR iiwa 7 R800 through the KST 1.7 server.

Capabilities: ``JOINT_POSITION`` (KST direct servo), ``NATIVE_IMPEDANCE`` (KST SmartServo
with Cartesian impedance), ``FORCE_SENSING`` (the server's external force estimate). There is
no PTP motion: a PTP move cannot be aborted from the client, so every motion goes through the
servo modes the ``position`` and ``impedance`` controllers already stream.

Sessions on the wire (one command per period, paced to the mode's period):

- connect: ``TFtrans_`` mounts the probe frame U as the TCP (``ToolModel.T_E_U`` in mm and
  KUKA A, B, C in rad), then ``getJointsPositions``;
- joint position: ``startDirectServoJoints`` once, then per period ``jpEEfFrelEEF_`` (the
  set-point; the reply is the force) and ``getJointsPositions`` (answered by the server's
  socket thread at any time); ``feedback="joints"`` sends ``jpJP_`` only and drops
  ``FORCE_SENSING``;
- impedance: ``jp_`` with the measured joints (the server re-initialises joints 2–7 of the
  set-point but not joint 1), then ``startSmartImpedneceJoints_m_cx_cy_cz_kT_kR_kN_`` (mass kg,
  centre of mass mm), then set-points as above at the 30 ms impedance period;
  ``stop_impedance`` reads both ``done`` of ``stopDirectServoJoints``;
- ``close()`` stops any servo and sends ``end``.

While a servo runs no ``Eef_*``/``Torques_*``/``TFtrans`` request is sent (the server answers
them only when idle). A bare ``done`` among the feedback replies means the servo ended on the
robot: :class:`~autobiopsy.hardware.kst.client.KstServoEnded` (a ``DeviceFault``), the arm is
then idle. A dropped link is final (the server accepts one client per start):
``DeviceDisconnected``; the arm is then considered stopped (the robot holds its last
set-point: the server has no client watchdog).

Force: the server reports the external force on the TCP in TCP axes (here U); it is rotated
to the base frame with the arm's own kinematics. Outside impedance the server's tool has zero
mass, so the reported force includes the tool's weight; it is removed with the tool model's
mass. In impedance the load is declared, so nothing is removed. Moments are not streamed
(zero). ``tau`` is not streamed (zero); ``dq`` is the difference of successive joint readings
over the mode's period.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autobiopsy.context import BuildContext
from autobiopsy.devices import (
    Arm,
    ArmState,
    Capability,
    ImpedanceSettings,
    RobotDescription,
)
from autobiopsy.errors import ControlError, DeviceDisconnected, DeviceError
from autobiopsy.hardware.kst.client import KstClient, KstServoEnded
from autobiopsy.hardware.kst.config import KstArmConfig
from autobiopsy.hardware.kst.frames import kst_from_matrix
from autobiopsy.hardware.kst.modes import KstPeriods
from autobiopsy.hardware.sim import robot_urdf
from autobiopsy.kinematics import RobotModel
from autobiopsy.model import Pose
from autobiopsy.tool import ToolModel

FloatArray = NDArray[np.float64]

__all__ = ["KstArm", "KstArmConfig", "Pacer", "make_arm"]

GRAVITY = 9.81
SUNRISE_DAMPING_RATIO = 0.7  # the server never sets the damping: Sunrise's default


class Pacer:
    """Holds a periodic loop to its period: :meth:`end_period` sleeps until the current period
    ends, or counts an overrun when it already has.

    Args:
        clock, sleep: the time source (seconds) and sleep function (injectable for tests).
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self._clock = clock
        self._sleep = sleep
        self._start: float | None = None
        self.overruns = 0
        self.periods = 0
        self.max_busy_s = 0.0

    def begin_period(self, period_s: float) -> None:
        """Mark the start of a call: it keeps the schedule unless the loop paused for more than
        a whole period (then the schedule restarts now)."""
        now = self._clock()
        if self._start is None or now > self._start + period_s:
            self._start = now

    def end_period(self, period_s: float, pace: bool = True) -> None:
        """End the call's period: sleep until it ends (when ``pace``), or count an overrun."""
        assert self._start is not None, "begin_period() first"
        now = self._clock()
        end = self._start + period_s
        self.periods += 1
        self.max_busy_s = max(self.max_busy_s, now - self._start)
        if now > end:
            self.overruns += 1
            self._start = now
            return
        if pace:
            self._sleep(end - now)
        self._start = end

    def reset(self) -> None:
        """Forget the schedule (a new servo session)."""
        self._start = None


class KstArm(KstPeriods, Arm):
    """The iiwa through KST (see the module docstring)."""

    capabilities = frozenset({Capability.JOINT_POSITION, Capability.NATIVE_IMPEDANCE,
                              Capability.FORCE_SENSING})
    config: KstArmConfig

    def __init__(self, config: KstArmConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self._tool: ToolModel | None = None
        self._desc: RobotDescription | None = None
        self._model: RobotModel | None = None
        self._client: KstClient | None = None
        self._mode: Capability | None = None  # the servo mode running (None: idle)
        self._pacer = Pacer()
        self._q = np.zeros(7)
        self._dq = np.zeros(7)
        self._force_u = np.zeros(3)
        self._t0 = 0.0
        self._counts = {"setpoints": 0, "servo_sessions": 0, "impedance_sessions": 0}
        self._server_tcp_error_m: float | None = None

    # --- model -----------------------------------------------------------------------------
    @property
    def tool(self) -> ToolModel:
        """The nominal tool (the rig's tool model, probe mounted rotated by π about z)."""
        if self._tool is None:
            self._tool = robot_urdf.sim_tool()
        return self._tool

    @property
    def description(self) -> RobotDescription:
        """iiwa 7 R800 kinematics and limits (the rig's URDF with the tool)."""
        if self._desc is None:
            self._desc = robot_urdf.description(self.tool, robot_urdf.write_urdf(self.tool))
        return self._desc

    @property
    def model(self) -> RobotModel:
        """pinocchio model for the flange pose and the force rotation."""
        if self._model is None:
            self._model = RobotModel(self.description)
        return self._model

    def has(self, capability: Capability) -> bool:
        """As declared, except that ``feedback="joints"`` reads no force."""
        if capability is Capability.FORCE_SENSING and self.config.feedback == "joints":
            return False
        return super().has(capability)

    @property
    def in_servo(self) -> Capability | None:
        """The servo mode running on the robot (None when idle)."""
        return self._mode

    # --- lifecycle -------------------------------------------------------------------------
    def _connect(self) -> None:
        cfg = self.config
        client = KstClient(cfg.host, cfg.port, timeout_s=cfg.timeout_s,
                           connect_timeout_s=cfg.connect_timeout_s, device=self.name)
        client.connect()
        self._client = client
        try:
            tcp = kst_from_matrix(self.tool.T_E_U.matrix)
            client.mount_tool(tcp[:3], tcp[3:])
            self._q = client.joints()
            self._dq = np.zeros(7)
            pose = client.eef_pose()
            fk = self.model.fk(self._q, self.tool.T_E_U)
            self._server_tcp_error_m = float(np.linalg.norm(pose[:3] / 1000.0 - fk[:3, 3]))
            self._force_u = client.eef_force()
        except BaseException:
            client.close()
            self._client = None
            raise
        self._mode = None
        self._pacer.reset()
        self._t0 = time.monotonic()

    def _close(self) -> None:
        client = self._client
        try:
            self.stop()
        finally:
            self._client = None
            if client is not None:
                try:
                    client.end()
                except DeviceError:
                    client.close()

    def describe(self) -> dict[str, str]:
        """Model, address, and (once connected) the server's TCP against this arm's
        kinematics."""
        out = {"model": "KUKA LBR iiwa 7 R800 (KST 1.7 server)", "serial": "",
               "firmware": "KST 1.7", "address": f"{self.config.host}:{self.config.port}"}
        if self._server_tcp_error_m is not None:
            out["tcp_check"] = (f"server TCP vs kinematics "
                                f"{self._server_tcp_error_m * 1000:.2f} mm")
        return out

    def _link(self) -> KstClient:
        self._require_connected()
        client = self._client
        if client is None or not client.connected:
            self._mode = None
            raise DeviceDisconnected("the KST link has ended (the server accepts one client "
                                     "per start)", device=self.name)
        return client

    # --- state -----------------------------------------------------------------------------
    def _state(self) -> ArmState:
        q = self._q
        flange = Pose.model_construct(matrix=self.model.fk(q), parent="B", child="E")
        R_B_U = flange.matrix[:3, :3] @ self.tool.T_E_U.matrix[:3, :3]
        force_b = R_B_U @ self._force_u
        if self._mode is not Capability.NATIVE_IMPEDANCE:
            force_b = force_b + np.array([0.0, 0.0, self.tool.mass_kg * GRAVITY])
        wrench = np.zeros(6)
        if self.has(Capability.FORCE_SENSING):
            wrench[:3] = force_b
        now = time.monotonic()
        return ArmState.model_construct(
            time_s=now - self._t0, q=q.copy(), dq=self._dq.copy(), tau=np.zeros(7),
            flange_pose=flange, wrench=wrench, in_contact=None, wrench_measured_in="U",
            host_time_s=now, source_time_s=None)

    def state(self) -> ArmState:
        """Joints now (``getJointsPositions``); when idle also the force (``Eef_force``),
        during a servo the force of the last set-point."""
        client = self._link()
        try:
            self._q = client.joints()
            if self._mode is None and self.has(Capability.FORCE_SENSING):
                self._force_u = client.eef_force()
        except DeviceDisconnected:
            self._mode = None
            raise
        return self._state()

    # --- motion ----------------------------------------------------------------------------
    def _setpoint(self, q: np.ndarray, mode: Capability) -> ArmState:
        qc = np.asarray(q, dtype=float)
        if qc.shape != (7,) or not np.all(np.isfinite(qc)):
            raise ValueError(f"a joint set-point is 7 finite values (rad), got {qc!r}")
        client = self._link()
        period = self.period_for(mode)
        self._pacer.begin_period(period)
        q_before = self._q
        try:
            if self.has(Capability.FORCE_SENSING):
                self._force_u = client.servo_joints_force(qc)
                self._q = client.joints()
            else:
                self._q = client.servo_joints(qc)
        except (KstServoEnded, DeviceDisconnected):
            self._mode = None
            raise
        self._counts["setpoints"] += 1
        self._dq = (self._q - q_before) / period
        self._pacer.end_period(period, self.config.pace)
        return self._state()

    def servo_joint_positions(self, q: np.ndarray) -> ArmState:
        """One direct-servo set-point ``q`` (rad) for one ``servo_period_s``; starts the direct
        servo on the first call.

        Raises:
            ControlError: an impedance session is running (``stop_impedance()`` first).
            KstServoEnded, DeviceDisconnected, DeviceTimeout, ProtocolError: from the link.
        """
        client = self._link()
        if self._mode is Capability.NATIVE_IMPEDANCE:
            raise ControlError("joint positions sent during an impedance session; call "
                               "stop_impedance() first")
        if self._mode is None:
            client.start_direct_servo()
            self._mode = Capability.JOINT_POSITION
            self._counts["servo_sessions"] += 1
            self._pacer.reset()
        return self._setpoint(q, Capability.JOINT_POSITION)

    def start_impedance(self, settings: ImpedanceSettings) -> None:
        """Start the server's Cartesian impedance (ends a running direct servo first).

        The stiffness centre is the server's own impedance tool, 100 mm beyond the flange
        along its z axis (hard-coded in the server), not the probe face: a force along the
        probe axis acts through it, a lateral one also turns the probe about it.

        Raises:
            ControlError: a damping ratio other than Sunrise's 0.7 (the server cannot set it).
        """
        if not math.isclose(settings.damping_ratio, SUNRISE_DAMPING_RATIO, abs_tol=1e-9):
            raise ControlError(f"KST cannot set the impedance damping: damping_ratio must be "
                               f"{SUNRISE_DAMPING_RATIO} (Sunrise's default), got "
                               f"{settings.damping_ratio}")
        client = self._link()
        if self._mode is Capability.NATIVE_IMPEDANCE:
            self.stop_impedance()
        elif self._mode is not None:
            client.stop_servo()
            self._mode = None
        try:
            q = client.joints()
            client.set_joints(q)  # joint 1 of the set-point is not re-initialised by the server
            com_mm = [1000.0 * c for c in settings.load_com_m]
            client.start_impedance(settings.load_mass_kg, com_mm,
                                   settings.stiffness_trans_n_per_m,
                                   settings.stiffness_rot_nm_per_rad, settings.stiffness_null)
        except DeviceDisconnected:
            self._mode = None
            raise
        self._q = q
        self._dq = np.zeros(7)
        self._mode = Capability.NATIVE_IMPEDANCE
        self._counts["impedance_sessions"] += 1
        self._pacer.reset()

    def servo_impedance_setpoint(self, q: np.ndarray) -> ArmState:
        """One impedance set-point ``q`` (rad) for one ``impedance_period_s``.

        Raises:
            ControlError: no impedance session runs.
            KstServoEnded: the servo ended on the robot (a bare ``done``).
        """
        self._link()
        if self._mode is not Capability.NATIVE_IMPEDANCE:
            raise ControlError("impedance set-point without an impedance session; call "
                               "start_impedance() first")
        return self._setpoint(q, Capability.NATIVE_IMPEDANCE)

    def stop_impedance(self) -> None:
        """End the impedance session (reads both ``done``); the arm holds position."""
        if self._mode is not Capability.NATIVE_IMPEDANCE:
            return
        client = self._link()
        try:
            client.stop_servo(impedance=True, end_timeout_s=self.config.impedance_end_timeout_s)
        finally:
            self._mode = None

    def stop(self) -> None:
        """End any servo (the robot holds position). Never raises: a broken link is logged
        and the arm is then considered stopped."""
        mode, self._mode = self._mode, None
        client = self._client
        if mode is None or client is None or not client.connected:
            return
        try:
            client.stop_servo(impedance=mode is Capability.NATIVE_IMPEDANCE,
                              end_timeout_s=self.config.impedance_end_timeout_s)
        except DeviceError as exc:
            self.context.log.warning("%s: stopping the servo failed: %s", self.name, exc)

    def stats(self) -> dict[str, Any]:
        """Set-points sent, sessions, overruns and the longest call, for the report."""
        return {**self._counts, "overruns": self._pacer.overruns,
                "max_call_s": round(self._pacer.max_busy_s, 6),
                "servo_period_s": self.config.servo_period_s,
                "impedance_period_s": self.config.impedance_period_s}


def make_arm(config: KstArmConfig, context: BuildContext) -> KstArm:
    """Factory of ``arm: kst-iiwa``."""
    return KstArm(config, context)
