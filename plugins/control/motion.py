"""What the position and impedance controllers share: motion settings, the pinocchio model of
the arm, IK to probe poses, approach poses and the :class:`MotionResult` they return.

Poses are probe poses ``T_B^U`` (base frame, metres); the tool offset is the nominal
``arm.tool.T_E_U``. A *contact* target lies on the skin; one further than
``approach_trigger_m`` from the probe is approached from a hover pose ``approach_height_m``
above it along the probe axis, then along that axis only.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.devices import Arm, ArmState, NeedleWait
from autobiopsy.kinematics import RobotModel
from autobiopsy.model import MotionResult, Pose
from autobiopsy.plugins.control.config import MotionConfig
from autobiopsy.plugins.control.safety import ForceWatchdog
from autobiopsy.plugins.control.trajectory import JointSegment, segment_duration
from autobiopsy.stages import Controller

FloatArray = NDArray[np.float64]

__all__ = ["KinematicController", "MotionConfig"]


def shifted(T: FloatArray, distance_m: float) -> FloatArray:
    """``T`` moved by ``distance_m`` along its own z axis (the probe axis, into tissue > 0)."""
    out = T.copy()
    out[:3, 3] += distance_m * T[:3, 2]
    return out


class KinematicController(Controller):
    """Base of the controllers: lazily builds the arm's pinocchio model and plans joint
    segments between IK solutions of probe poses."""

    config: MotionConfig

    def __init__(self, config: MotionConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self._robot: RobotModel | None = None
        self._robot_key: tuple[int, str] | None = None

    # --- model ---------------------------------------------------------------------------
    def robot(self, arm: Arm) -> RobotModel:
        """The pinocchio model of ``arm`` (built on first use, then cached)."""
        desc = arm.description
        key = (id(arm), desc.urdf_path)
        if self._robot is None or self._robot_key != key:
            self._robot = RobotModel(desc)
            self._robot_key = key
        return self._robot

    @staticmethod
    def tool_offset(arm: Arm) -> FloatArray:
        """Nominal ``T_E_U`` (4, 4) of the arm's tool."""
        return np.asarray(arm.tool.T_E_U.matrix, dtype=float)

    def probe_pose_q(self, arm: Arm, q: FloatArray) -> FloatArray:
        """``T_B^U`` (4, 4) from joint positions with the nominal tool."""
        return self.robot(arm).fk(q, self.tool_offset(arm))

    def ik_probe(self, arm: Arm, T_B_U: FloatArray, q0: FloatArray) -> FloatArray:
        """Joints that put the probe at ``T_B_U``; raises ``TargetUnreachable``."""
        return self.robot(arm).ik(T_B_U, q0, self.tool_offset(arm))

    def joint_segment(self, arm: Arm, q0: FloatArray, q1: FloatArray, *, speed_m_s: float
                      ) -> JointSegment:
        """A minimum-jerk joint segment whose probe moves at about ``speed_m_s``."""
        cfg = self.config
        T0 = self.probe_pose_q(arm, q0)
        T1 = self.probe_pose_q(arm, q1)
        dist = float(np.linalg.norm(T1[:3, 3] - T0[:3, 3]))
        ang = float(np.linalg.norm(tf.rotation_error(T0[:3, :3], T1[:3, :3])))
        duration = segment_duration(
            dist, ang, q1 - q0, linear_speed_m_s=speed_m_s,
            angular_speed_rad_s=cfg.angular_speed_rad_s, dq_max=arm.description.dq_max,
            joint_speed_fraction=cfg.joint_speed_fraction, min_duration_s=cfg.min_segment_s)
        return JointSegment(q0, q1, duration, arm.control_period_s)

    def needs_approach(self, arm: Arm, state: ArmState, target: FloatArray) -> bool:
        """Whether a contact target is far enough from the probe to be approached from the
        hover pose."""
        p = self.probe_pose_q(arm, state.q)[:3, 3]
        return bool(np.linalg.norm(p - target[:3, 3]) > self.config.approach_trigger_m)

    def holder(self, arm: Arm) -> NeedleWait:
        """A ``wait(dt)`` for one needle move (:data:`~autobiopsy.devices.NeedleWait`): a
        :meth:`hold` of ``dt`` seconds per call (the controllers keep their set-up across the
        calls instead)."""
        def wait(dt: float) -> None:
            self.hold(arm, dt)
        return wait

    # --- results -------------------------------------------------------------------------
    def result(self, arm: Arm, state: ArmState, target: Pose, watchdog: ForceWatchdog,
               duration_s: float, reached: bool) -> MotionResult:
        """The :class:`MotionResult` of a motion that ended in ``state``."""
        final = arm.probe_pose(state)
        err = float(np.linalg.norm(final.translation - target.translation))
        s = watchdog.stats
        return MotionResult(
            reached=reached, final_pose=final, position_error_m=err,
            force_n=watchdog.last_force_n,
            in_contact=(state.in_contact if state.in_contact is not None
                        else watchdog.last_in_contact),
            duration_s=max(0.0, duration_s), force_mean_n=s.mean, force_sd_n=s.sd,
            force_max_n=max(0.0, s.max), out_of_contact_fraction=s.out_of_contact_fraction)

    def skipped(self, arm: Arm, target: Pose) -> MotionResult:
        """The result for a target outside the safety workspace (not attempted)."""
        final = arm.probe_pose()
        return MotionResult(reached=False, skipped=True, final_pose=final,
                            position_error_m=float(np.linalg.norm(
                                final.translation - target.translation)))

    def watchdog(self, arm: Arm) -> ForceWatchdog:
        """A fresh force watchdog with the context's safety limit."""
        return ForceWatchdog(arm, self.context.safety.force_limit_n,
                             self.config.contact_threshold_n)

    @staticmethod
    def probe_axis(state: ArmState, T_E_U: FloatArray) -> FloatArray:
        """Probe z axis (base frame) from the arm's reported flange pose."""
        return state.flange_pose.matrix[:3, :3] @ T_E_U[:3, 2]
