"""``position`` controller: IK with pinocchio, minimum-jerk point-to-point joint motions at the
configured speed, streamed as joint set-points; no force feedback (paper: position mode).

A contact target (on the skin) is commanded ``contact_depth_m`` deeper along the probe axis, the
nominal press-in that gives the planned contact force on the planned surface; when the real
skin lies elsewhere the force changes or contact is lost, which is what this mode is compared
on. The force watchdog still stops the arm above the safety limit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from autobiopsy.context import BuildContext
from autobiopsy.devices import Arm, ArmState, Capability, NeedleWait
from autobiopsy.errors import ControlError
from autobiopsy.model import MotionResult, Pose
from autobiopsy.plugins.control.config import PositionConfig
from autobiopsy.plugins.control.motion import KinematicController, shifted
from autobiopsy.plugins.control.safety import ForceWatchdog
from autobiopsy.plugins.control.trajectory import JointSegment

FloatArray = NDArray[np.float64]

__all__ = ["PositionConfig", "PositionController"]


class PositionController(KinematicController):
    """Joint-space position control of the probe pose."""

    config: PositionConfig

    def __init__(self, config: PositionConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self._q_set: FloatArray | None = None  # the last move's joint set-point
        self._holds = 0  # holds and moves begun (a holder's state is stale after another)

    def hold(self, arm: Arm, duration_s: float) -> MotionResult:
        """Stiff hold: stream the last move's joint set-point for ``duration_s`` seconds of
        the arm's clock (the joints the arm has now if there is none, or if it is more than
        0.01 rad away: they become the set-point of the holds that follow), with the force
        watchdog active. ``final_pose`` and
        ``position_error_m`` say where the probe went from where the hold began.

        Raises:
            ForceLimitExceeded: the axial force passed the safety limit (arm stopped).
            ControlError: the arm takes no joint positions.
        """
        self._holds += 1
        self._require_joint_positions(arm)
        off = self.tool_offset(arm)
        wd = self.watchdog(arm)
        state = arm.state()
        start = arm.probe_pose(state)
        t0 = state.time_s
        state = self._hold_for(arm, state, duration_s, wd, off)
        return self.result(arm, state, start, wd, state.time_s - t0, True)

    def holder(self, arm: Arm) -> NeedleWait:
        """A ``wait(dt)`` for one needle move (:data:`~autobiopsy.devices.NeedleWait`) that
        holds as :meth:`hold` does — the first call is a :meth:`hold` — and then goes on from
        the last period's state with the same force watchdog and tool offset instead of
        reading the arm's state again and building a :class:`MotionResult` no one reads
        (between two waits of a needle move only the driver runs: the arm's clock has not
        moved). The same periods, bit for bit. A hold or move in between ends the reuse."""
        kept: list[tuple[ArmState, ForceWatchdog, FloatArray, int]] = []

        def wait(dt: float) -> None:
            if kept and kept[0][3] == self._holds:
                state, wd, off, _ = kept[0]
                state = self._hold_for(arm, state, dt, wd, off)
            else:
                self._require_joint_positions(arm)
                off = self.tool_offset(arm)
                wd = self.watchdog(arm)
                state = self._hold_for(arm, arm.state(), dt, wd, off)
            self._holds += 1
            kept[:] = [(state, wd, off, self._holds)]

        return wait

    def _hold_for(self, arm: Arm, state: ArmState, duration_s: float, wd: ForceWatchdog,
                  off: FloatArray) -> ArmState:
        """Stream the hold's set-point from ``state`` for ``duration_s`` seconds (at least one
        period); returns the last state."""
        q = self._q_set
        q_now = np.asarray(state.q, dtype=float)
        if q is None or float(np.max(np.abs(q - q_now))) > 0.01:
            q = self._q_set = q_now  # kept for the holds that follow
        for _ in range(max(1, round(duration_s / arm.control_period_s))):
            state = arm.servo_joint_positions(q)
            wd.check(state, self.probe_axis(state, off))
        return state

    @staticmethod
    def _require_joint_positions(arm: Arm) -> None:
        if not arm.has(Capability.JOINT_POSITION):
            raise ControlError(f"{type(arm).__name__} takes no joint positions; the position "
                               "controller needs Capability.JOINT_POSITION")

    def move_to(self, arm: Arm, target: Pose, *, contact: bool = True) -> MotionResult:
        """Move the probe to ``target`` (``T_B^U``); see the module docstring.

        Raises:
            ForceLimitExceeded: the axial force passed the safety limit (arm stopped).
            TargetUnreachable: no IK solution.
            ControlError: the arm takes no joint positions.
        """
        self._holds += 1
        if not self.in_workspace(target):
            return self.skipped(arm, target)
        self._require_joint_positions(arm)
        cfg = self.config
        off = self.tool_offset(arm)
        wd = self.watchdog(arm)
        state = arm.state()
        t0 = state.time_s
        T_t = np.asarray(target.matrix, dtype=float)
        goal = shifted(T_t, cfg.contact_depth_m) if contact else T_t
        q = np.asarray(state.q, dtype=float)
        if contact and self.needs_approach(arm, state, T_t):
            q_hover = self.ik_probe(arm, shifted(T_t, -cfg.approach_height_m), q)
            state = self._run(arm, self.joint_segment(arm, q, q_hover,
                                                      speed_m_s=cfg.free_speed_m_s), wd, off)
            q_goal = self.ik_probe(arm, goal, q_hover)
            state = self._run(arm, self.joint_segment(arm, q_hover, q_goal,
                                                      speed_m_s=cfg.approach_speed_m_s), wd, off)
        else:
            q_goal = self.ik_probe(arm, goal, q)
            speed = cfg.contact_speed_m_s if contact else cfg.free_speed_m_s
            state = self._run(arm, self.joint_segment(arm, q, q_goal, speed_m_s=speed), wd, off)
        self._q_set = q_goal
        state = self._settle(arm, q_goal, state, wd, off)
        reached_err = float(np.linalg.norm(self.probe_pose_q(arm, state.q)[:3, 3] - goal[:3, 3]))
        return self.result(arm, state, target, wd, state.time_s - t0,
                           reached=reached_err <= cfg.position_tolerance_m)

    def _run(self, arm: Arm, segment: JointSegment, wd: ForceWatchdog,
             off: FloatArray) -> ArmState:
        state = arm.state()
        for qk in segment.positions:
            state = arm.servo_joint_positions(qk)
            wd.check(state, self.probe_axis(state, off))
        return state

    def _settle(self, arm: Arm, q_goal: FloatArray, state: ArmState, wd: ForceWatchdog,
                off: FloatArray) -> ArmState:
        steps = round(self.config.settle_time_s / arm.control_period_s)
        tol = self.config.settle_joint_tolerance_rad
        for _ in range(steps):
            if (np.max(np.abs(state.q - q_goal)) < tol
                    and np.max(np.abs(state.dq)) < 10 * tol):
                break
            state = arm.servo_joint_positions(q_goal)
            wd.check(state, self.probe_axis(state, off))
        return state
