"""A small kinematic arm with *built-in* Cartesian impedance (like the KUKA through KST) for
testing the impedance controller's native path without physics.

With ``position=True`` it also takes joint positions (a very stiff spring instead of the
requested impedance), for quick tests of the position controller.

The probe points down at a flat skin at height ``skin_z`` (base frame). A streamed set-point
below the skin is met by the arm's own spring ``k_arm`` (the stiffness the controller asked
for) in series with the tissue ``k_tissue``: the probe settles where the two forces balance
and the arm reports that force as its measured wrench.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from autobiopsy.context import BuildContext
from autobiopsy.devices import Arm, ArmState, Capability, ImpedanceSettings, RobotDescription
from autobiopsy.errors import DeviceFault
from autobiopsy.hardware.sim import robot_urdf
from autobiopsy.kinematics import RobotModel
from autobiopsy.model import Pose
from autobiopsy.tool import ToolModel


class NativeImpedanceArm(Arm):
    capabilities = frozenset({Capability.NATIVE_IMPEDANCE, Capability.FORCE_SENSING})

    def __init__(self, skin_z: float, k_tissue: float = 1200.0, torque: bool = False,
                 position: bool = False, context: BuildContext | None = None,
                 start: np.ndarray | None = None) -> None:
        super().__init__(None, context or BuildContext(slot="arm"))  # type: ignore[arg-type]
        self._tool = robot_urdf.sim_tool()
        self._desc = robot_urdf.description(self._tool, robot_urdf.write_urdf(self._tool))
        self.model = RobotModel(self._desc)
        self.skin_z = skin_z
        self.k_tissue = k_tissue
        self.q = self._desc.home_q.copy()
        if start is not None:  # start with the probe at this pose T_B_U
            self.q = self.model.ik(start, self.q, self._tool.T_E_U)
        self.t = 0.0
        self.force = 0.0
        self.settings: ImpedanceSettings | None = None
        self.setpoints = 0
        self.stopped = False
        self.impedance_stopped = 0
        self.calls: list[str] = []
        if torque:
            self.capabilities = self.capabilities | {Capability.JOINT_TORQUE}
        if position:
            self.capabilities = self.capabilities | {Capability.JOINT_POSITION}

    def _connect(self) -> None:
        pass

    def _close(self) -> None:
        pass

    @property
    def description(self) -> RobotDescription:
        return self._desc

    @property
    def tool(self) -> ToolModel:
        return self._tool

    @property
    def control_period_s(self) -> float:
        return 1e-3

    def state(self) -> ArmState:
        flange = Pose.model_construct(matrix=self.model.fk(self.q), parent="B", child="E")
        return ArmState.model_construct(
            time_s=self.t, q=self.q, dq=np.zeros(7), tau=np.zeros(7), flange_pose=flange,
            wrench=np.array([0.0, 0.0, self.force, 0.0, 0.0, 0.0]), in_contact=None)

    def stop(self) -> None:
        self.calls.append("stop")
        self.stopped = True

    def start_impedance(self, settings: ImpedanceSettings) -> None:
        self.calls.append("start_impedance")
        self.settings = settings
        self.stopped = False

    def stop_impedance(self) -> None:
        self.calls.append("stop_impedance")
        self.settings = None
        self.impedance_stopped += 1

    def servo_impedance_setpoint(self, q: np.ndarray) -> ArmState:
        if self.settings is None:
            raise DeviceFault("set-point streamed before start_impedance", device="fake")
        if self.stopped:
            raise DeviceFault("set-point streamed after stop", device="fake")
        self.setpoints += 1
        return self._comply(q, self.settings.stiffness_trans_n_per_m)

    def servo_joint_positions(self, q: np.ndarray) -> ArmState:
        """Stiff joint position control (a 1e6 N/m arm) when ``JOINT_POSITION`` is declared."""
        if Capability.JOINT_POSITION not in self.capabilities:
            raise AssertionError("joint positions sent to an arm without JOINT_POSITION")
        self.calls.append("servo_joint_positions")
        self.stopped = False
        return self._comply(q, 1e6)

    def _comply(self, q: np.ndarray, k_arm: float) -> ArmState:
        T_sp = self.model.fk(q, self._tool.T_E_U)
        z_sp = T_sp[2, 3]
        if z_sp < self.skin_z:  # the set-point is inside the tissue
            z = (k_arm * z_sp + self.k_tissue * self.skin_z) / (k_arm + self.k_tissue)
            self.force = self.k_tissue * (self.skin_z - z)
        else:
            z = z_sp
            self.force = 0.0
        T = T_sp.copy()
        T[2, 3] = z
        self.q = self.model.ik_step(T, q, self._tool.T_E_U, iterations=2)
        self.t += self.control_period_s
        return self.state()

    def servo_joint_torques(self, tau: np.ndarray) -> ArmState:
        self.calls.append("servo_joint_torques")
        raise AssertionError("the native path must not send torques")

    def stats(self) -> dict[str, Any]:
        return {"setpoints": self.setpoints}
