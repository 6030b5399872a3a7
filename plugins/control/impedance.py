"""``impedance`` controller: Cartesian impedance of the probe with pinocchio dynamics, and a
contact-force loop along the probe axis.

Torque law (arm with ``Capability.JOINT_TORQUE``), per control period::

    e   = [p_sp − p ; log(R_sp Rᵀ)]                        pose error of the probe (B)
    v   = q̇ − q̇_ref                                        velocity relative to the set-point
    τ   = Jᵀ (K e − D J v)                                  Cartesian spring-damper
        + (I − Jᵀ (J Jᵀ)⁻¹ J) M(q) (k_n (q_n − q) − 2√k_n v) null-space posture, scaled by M
        + M(q) q̈_ref + c(q, q̇) + g(q)                     feed-forward, pinocchio nle

with K = diag(k_t I₃, k_r I₃) in KUKA Sunrise's ranges (0–5000 N/m, 0–300 N·m/rad) and
D = ζ (Λ^½ K^½ + K^½ Λ^½) from the damping ratio ζ (0.1–1.0) and the task-space inertia
Λ(q) = (J M⁻¹ Jᵀ)⁻¹ (the "2ζ√(K·m)" rule with the arm's real apparent mass: a fixed unit mass
over-damps the iiwa's light wrist, which diverges at 1 kHz, and under-damps its heavy
translations). The damping is capped at half the explicit-integration bound per joint.

The set-point ``T_sp`` follows a minimum-jerk joint trajectory between IK solutions of the
targets (its forward kinematics; the trajectory is also the null-space posture, which keeps
the redundant elbow and q7 where IK put them, inside the limits). For a *contact* target the
set-point is shifted along the probe axis by an offset ``d`` that a force loop integrates,
``ḋ = k_f (F_d − F)`` (rate-limited to the approach speed), so the probe presses with the
desired force F_d (default 5 N) on top of the spring whatever the real skin height; for
free-space targets ``d = 0`` and it is a plain Cartesian impedance.

An arm with built-in impedance (``Capability.NATIVE_IMPEDANCE`` without ``JOINT_TORQUE``, the
KUKA) is configured with :meth:`~autobiopsy.devices.Arm.start_impedance` instead, and the
same shifted set-points are streamed as joint positions with
:meth:`~autobiopsy.devices.Arm.servo_impedance_setpoint`.

Every step checks the axial force against ``context.safety.force_limit_n`` (stop, then
``ForceLimitExceeded``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.linalg import _umath_linalg as _la
from numpy.typing import NDArray

from autobiopsy.context import BuildContext
from autobiopsy.devices import Arm, ArmState, Capability, ImpedanceSettings, NeedleWait
from autobiopsy.errors import ControlError
from autobiopsy.kinematics import IkOptions, RobotModel
from autobiopsy.model import MotionResult, Pose
from autobiopsy.plugins.control.config import ImpedanceConfig
from autobiopsy.plugins.control.impedance_kernel import impedance_torque
from autobiopsy.plugins.control.motion import KinematicController, shifted
from autobiopsy.plugins.control.safety import ForceWatchdog
from autobiopsy.plugins.control.trajectory import JointSegment

FloatArray = NDArray[np.float64]

__all__ = ["ImpedanceConfig", "ImpedanceController"]

#: Largest b_j·dt / M_jj allowed for the joint-space share b_j of the Cartesian damping.
_DAMPING_BOUND = 0.5


# The damping's LAPACK calls (every ``inertia_update_s``) go straight to the gufuncs behind
# numpy.linalg.inv/solve/eigh: the same routines on the same arrays, so the same results bit
# for bit, without the ~5-10 µs of argument checks and error-state set-up per call around
# them. They run under one ``np.errstate(all="ignore")`` per refresh instead of one each,
# so a singular or non-converging case returns NaN instead of raising LinAlgError: checked on
# the results, and raised the same way.
def _finite(a: FloatArray, what: str) -> FloatArray:
    if not np.isfinite(a).all():
        raise np.linalg.LinAlgError(f"{what}: singular matrix or no convergence")
    return a


def _inv(a: FloatArray) -> FloatArray:
    """``numpy.linalg.inv`` of a float64 square matrix."""
    return _finite(_la.inv(a, signature="d->d"), "inv")


def _solve(a: FloatArray, b: FloatArray) -> FloatArray:
    """``numpy.linalg.solve(a, b)`` for float64 ``a`` (n, n) and ``b`` (n, k)."""
    return _finite(_la.solve(a, b, signature="dd->d"), "solve")


def _eigh(a: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``numpy.linalg.eigh(a)`` (lower triangle) of a float64 symmetric matrix: (w, V)."""
    w, V = _la.eigh_lo(a, signature="d->dd")
    return _finite(w, "eigh"), V


class ImpedanceController(KinematicController):
    """Cartesian impedance control of the probe with a contact-force loop."""

    config: ImpedanceConfig

    def __init__(self, config: ImpedanceConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        c = config
        self._K = np.array([c.stiffness_trans_n_per_m] * 3 + [c.stiffness_rot_nm_per_rad] * 3)
        self._K_sqrt = np.sqrt(self._K)
        self._D = np.zeros((6, 6))  # Cartesian damping matrix, from Λ(q)
        self._W: FloatArray = np.eye(6)  # (J Jᵀ + εI)⁻¹ for the null-space projection
        self._D_age = math.inf  # seconds since the damping was computed
        self._kn = float(c.stiffness_null)
        self._dn = 2.0 * math.sqrt(c.stiffness_null)
        self._reg6 = 1e-4 * np.eye(6)  # regularises J Jᵀ near singularities
        self._reg6_lam = 1e-3 * np.eye(6)  # regularises Λ⁻¹ = J M⁻¹ Jᵀ
        self._ks_row, self._ks_col = self._K_sqrt[None, :], self._K_sqrt[:, None]
        self._ik = IkOptions(limit_margin_rad=c.ik_limit_margin_rad)
        # Motion state carried from one move to the next (a sweep is a chain of moves).
        self._base_q: FloatArray | None = None  # joints of the unshifted set-point
        self._offset = 0.0  # set-point shift along the probe axis, m
        self._in_sweep = False  # the last move ended at a contact target
        self._native_arm: Arm | None = None
        # the set-point (T_B^U), null-space posture and end time of the last hold
        self._hold_chain: tuple[FloatArray, FloatArray, float] | None = None
        self._moves = 0  # moves begun (a holder's loop is stale after one)

    # --- public ----------------------------------------------------------------------------
    def uses_native_impedance(self, arm: Arm) -> bool:
        """Whether ``arm`` is driven through its built-in impedance (no torque interface)."""
        return arm.has(Capability.NATIVE_IMPEDANCE) and not arm.has(Capability.JOINT_TORQUE)

    def impedance_settings(self, arm: Arm) -> ImpedanceSettings:
        """The built-in impedance settings this controller asks a native arm for."""
        c = self.config
        return ImpedanceSettings(
            stiffness_trans_n_per_m=c.stiffness_trans_n_per_m,
            stiffness_rot_nm_per_rad=c.stiffness_rot_nm_per_rad,
            stiffness_null=c.stiffness_null, damping_ratio=c.damping_ratio,
            load_mass_kg=arm.tool.mass_kg,
            load_com_m=(float(arm.tool.com_e[0]), float(arm.tool.com_e[1]),
                        float(arm.tool.com_e[2])))

    def move_to(self, arm: Arm, target: Pose, *, contact: bool = True) -> MotionResult:
        """Move the probe to ``target`` (``T_B^U``) under impedance; at a contact target,
        press with ``desired_force_n`` along the probe axis.

        Raises:
            ForceLimitExceeded: the axial force passed the safety limit (arm stopped).
            TargetUnreachable: no IK solution for the target.
            ControlError: the arm offers neither joint torques nor built-in impedance.
        """
        self._moves += 1
        if not self.in_workspace(target):
            return self.skipped(arm, target)
        native = self._prepare(arm)
        try:
            return self._move(arm, target, contact, native)
        except ControlError:
            self._in_sweep = False
            self._base_q = None
            raise

    def hold(self, arm: Arm, duration_s: float) -> MotionResult:
        """Compliant hold: run the same impedance law for ``duration_s`` seconds of the arm's
        clock, so an external force F — the needle's reaction through the guide — moves the
        probe by about F/k (k the controller's stiffness, in series with the skin's along
        the probe axis). The force watchdog stays active; ``final_pose`` and
        ``position_error_m`` say where the probe went from where the hold began.

        The set-point is taken when a chain of holds begins (a needle move is one hold per
        update; a hold that starts when the previous one ended on the arm's clock continues
        it): the last move's set-point — its orientation, and along the probe axis its
        shift of the force loop, frozen (the force loop is paused) — with its lateral
        position replaced by the probe's own, so the probe does not go on settling towards
        the set-point after the plan was aimed from where it stands. Without a set-point of
        this controller's (or far from it) the probe is held where it is.

        Raises:
            ForceLimitExceeded: the axial force passed the safety limit (arm stopped).
            ControlError: the arm offers neither joint torques nor built-in impedance.
        """
        loop, start, t0 = self._hold_loop(arm)
        self._hold_for(loop, duration_s)
        return self.result(arm, loop.state, start, loop.wd, loop.state.time_s - t0, True)

    def holder(self, arm: Arm) -> NeedleWait:
        """A ``wait(dt)`` for one needle move (:data:`~autobiopsy.devices.NeedleWait`) that
        holds as :meth:`hold` does — the first call is a :meth:`hold` — and then continues
        that hold's chain with its control loop, set-point and force watchdog instead of
        setting them up again and building a :class:`MotionResult` no one reads (a needle
        move is hundreds of 10 ms waits, and between two of them only the driver runs: the
        arm's clock has not moved). The same control periods, bit for bit. A hold or move in
        between ends the reuse (the next call is a :meth:`hold` again)."""
        kept: list[tuple[_Loop, tuple[FloatArray, FloatArray, float] | None, int]] = []

        def wait(dt: float) -> None:
            if kept and kept[0][1] is self._hold_chain and kept[0][2] == self._moves:
                loop = kept[0][0]
            else:
                loop, _, _ = self._hold_loop(arm)
            self._hold_for(loop, dt)
            kept[:] = [(loop, self._hold_chain, self._moves)]

        return wait

    def _hold_loop(self, arm: Arm) -> tuple[_Loop, Pose, float]:
        """A control loop from the arm's state with the hold's set-point (``hold_sp``), the
        probe pose and the time (s) it starts from."""
        native = self._prepare(arm)
        off = self.tool_offset(arm)
        wd = self.watchdog(arm)
        state = arm.state()
        start = arm.probe_pose(state)
        t0 = state.time_s
        loop = _Loop(self, arm, wd, off, native, state)
        chain = self._hold_chain
        if chain is not None and chain[2] == t0:
            T_sp, q_base = chain[0], chain[1]
        else:
            q_now = np.asarray(state.q, dtype=float)
            T_now = loop.robot.fk(q_now, off)
            q_move = self._base_q
            if q_move is None or float(np.max(np.abs(q_move - q_now))) > 0.05:
                q_move = self._base_q = q_now  # nothing of ours to hold: hold here
                self._offset, self._in_sweep = 0.0, False
            offset = self._offset if self._in_sweep else 0.0
            T_sp = shifted(loop.robot.fk(q_move, off), offset)
            z = T_sp[:3, 2]
            lateral = T_now[:3, 3] - T_sp[:3, 3]
            T_sp[:3, 3] += lateral - (lateral @ z) * z
            q_base = q_now
        loop.hold_sp = (T_sp, q_base)
        return loop, start, t0

    def _hold_for(self, loop: _Loop, duration_s: float) -> None:
        """Run the hold's control periods for ``duration_s`` seconds (at least one)."""
        assert loop.hold_sp is not None
        T_sp, q_base = loop.hold_sp
        for _ in range(max(1, round(duration_s / loop.dt))):
            loop.servo(T_sp, q_base)
        self._hold_chain = (T_sp, q_base, loop.state.time_s)

    def release(self, arm: Arm) -> None:
        """Leave the arm's built-in impedance mode if this controller started it."""
        self._moves += 1
        self._in_sweep = False
        self._base_q = None
        native = self._native_arm
        self._native_arm = None
        if native is not None and native is arm:
            native.stop_impedance()

    # --- motion ----------------------------------------------------------------------------
    def _prepare(self, arm: Arm) -> bool:
        if self.uses_native_impedance(arm):
            if self._native_arm is not arm:
                arm.start_impedance(self.impedance_settings(arm))
                self._native_arm = arm
            return True
        if not arm.has(Capability.JOINT_TORQUE):
            raise ControlError(f"{type(arm).__name__} offers neither joint torques nor "
                               "built-in impedance; the impedance controller needs one")
        return False

    def _move(self, arm: Arm, target: Pose, contact: bool, native: bool) -> MotionResult:
        cfg = self.config
        off = self.tool_offset(arm)
        wd = self.watchdog(arm)
        state = arm.state()
        t0 = state.time_s
        T_t = np.asarray(target.matrix, dtype=float)
        q_meas = np.asarray(state.q, dtype=float)
        ik = self.robot(arm).ik
        loop = _Loop(self, arm, wd, off, native, state)
        if contact and (not self._in_sweep or self.needs_approach(arm, state, T_t)):
            if self.needs_approach(arm, state, T_t):
                # Free-space move to the hover pose, then down the probe axis under force
                # control until the desired force is reached.
                q_hover = ik(shifted(T_t, -cfg.approach_height_m), q_meas, off, self._ik)
                loop.free(self.joint_segment(arm, q_meas, q_hover, speed_m_s=cfg.free_speed_m_s))
                q_goal = ik(T_t, q_hover, off, self._ik)
                self._offset = -cfg.approach_height_m
            else:
                # Near the target but not sliding along a sweep: start the set-point where the
                # probe is and let the force loop find the skin.
                q_goal = ik(T_t, q_meas, off, self._ik)
                p = self.probe_pose_q(arm, q_meas)[:3, 3]
                self._offset = float((p - T_t[:3, 3]) @ T_t[:3, 2])
                loop.contact(self.joint_segment(arm, q_meas, q_goal,
                                                speed_m_s=cfg.contact_speed_m_s))
            budget = (cfg.approach_height_m + cfg.max_offset_m) / cfg.approach_speed_m_s
            loop.settle_contact(q_goal, budget + cfg.settle_time_s)
        elif contact:
            assert self._base_q is not None
            q_goal = ik(T_t, self._base_q, off, self._ik)
            loop.contact(self.joint_segment(arm, self._base_q, q_goal,
                                            speed_m_s=cfg.contact_speed_m_s))
            loop.settle_contact(q_goal, cfg.settle_time_s)
        else:
            self._offset = 0.0
            q_goal = ik(T_t, q_meas, off, self._ik)
            loop.free(self.joint_segment(arm, q_meas, q_goal, speed_m_s=cfg.free_speed_m_s))
            loop.settle_free(q_goal, cfg.settle_time_s)
        state = loop.state
        self._base_q = q_goal
        self._in_sweep = contact and wd.last_in_contact
        T_end = self.probe_pose_q(arm, state.q)
        err = T_end[:3, 3] - T_t[:3, 3]
        if contact:
            lateral = err - (err @ T_t[:3, 2]) * T_t[:3, 2]
            reached = (float(np.linalg.norm(lateral)) <= cfg.position_tolerance_m
                       and wd.last_in_contact)
        else:
            reached = float(np.linalg.norm(err)) <= cfg.position_tolerance_m
        return self.result(arm, state, target, wd, state.time_s - t0, reached)

    # --- one control period ----------------------------------------------------------------
    def torque(self, arm: Arm, state: ArmState, T_sp: FloatArray, q_null: FloatArray,
               off: FloatArray, dq_ref: FloatArray | None = None,
               ddq_ref: FloatArray | None = None) -> FloatArray:
        """Joint torques (N·m, gravity and Coriolis included) of the impedance law for the
        probe set-point ``T_sp`` and null-space posture ``q_null``. ``dq_ref`` (rad/s) and
        ``ddq_ref`` (rad/s²) are the set-point trajectory's joint velocity and acceleration:
        the damping acts on the velocity relative to it and M(q)·q̈_ref is fed forward, so a
        moving set-point is tracked without lag (default: at rest)."""
        zero = np.zeros(len(state.q))
        ref = zero if dq_ref is None else np.asarray(dq_ref, dtype=float)
        acc = zero if ddq_ref is None else np.asarray(ddq_ref, dtype=float)
        return self._torque(self.robot(arm), state.q, state.dq, T_sp, q_null, ref, acc, off,
                            arm.control_period_s, arm.description.tau_max)

    def _torque(self, robot: RobotModel, q: FloatArray, dq: FloatArray, T_sp: FloatArray,
                q_null: FloatArray, dq_ref: FloatArray, ddq_ref: FloatArray,
                off: FloatArray, dt: float, tau_max: FloatArray) -> FloatArray:
        terms = robot.update(q, dq, off)
        J = terms.jacobian
        M = terms.mass
        self._D_age += dt
        if self._D_age >= self.config.inertia_update_s:
            self._D = self.damping_matrix(J, M, dt)
            self._W = np.asarray(np.linalg.inv(J @ J.T + self._reg6), dtype=np.float64)
            self._D_age = 0.0
        # (I − Jᵀ (J Jᵀ)⁻¹ J) · M (k_n (q_n − q) − d_n q̇) without forming the projector;
        # (J Jᵀ)⁻¹ is refreshed with the damping (it changes slowly)
        return impedance_torque(
            terms.pose, np.asarray(T_sp, dtype=float), J, M, terms.nle,
            np.asarray(q, dtype=float), np.asarray(dq, dtype=float),
            np.asarray(dq_ref, dtype=float), np.asarray(ddq_ref, dtype=float),
            np.asarray(q_null, dtype=float), self._K, self._D, self._W, self._kn, self._dn,
            np.asarray(tau_max, dtype=float))

    def damping_matrix(self, J: FloatArray, M: FloatArray, dt: float) -> FloatArray:
        """Cartesian damping D = ζ (Λ^½ K^½ + K^½ Λ^½) from the task-space inertia
        Λ = (J M⁻¹ Jᵀ)⁻¹, so the damping ratio holds for the arm's real (configuration
        dependent) apparent mass and inertia — a light wrist gets little rotational damping.
        Capped so no joint's share exceeds half the explicit-integration bound
        (b_j·dt ≤ M_jj / 2) at the control period ``dt``."""
        with np.errstate(all="ignore"):
            lam = _inv(J @ _solve(M, J.T) + self._reg6_lam)
            w, V = _eigh(0.5 * (lam + lam.T))
        lam_sqrt = (V * np.sqrt(np.maximum(w, 0.0))) @ V.T
        D = self.config.damping_ratio * (lam_sqrt * self._ks_row + self._ks_col * lam_sqrt)
        b = np.einsum("ij,ik,kj->j", J, D, J)  # diagonal of Jᵀ D J
        worst = float(np.max(b * dt / M.diagonal()))
        if worst > _DAMPING_BOUND:
            D = D * (_DAMPING_BOUND / worst)
        return D

    def update_offset(self, force_n: float, dt: float, force_sensing: bool) -> float:
        """Advance the force loop by one period: the set-point shift along the probe axis (m)
        for the measured axial force ``force_n``."""
        c = self.config
        if not force_sensing:
            self._offset = c.desired_force_n / max(c.stiffness_trans_n_per_m, 1e-9)
            return self._offset
        rate = c.force_gain_m_per_ns * (c.desired_force_n - force_n)
        vmax = c.approach_speed_m_s
        rate = min(max(rate, -vmax), vmax)
        lo = -(c.approach_height_m + c.max_offset_m)
        self._offset = min(max(self._offset + rate * dt, lo), c.max_offset_m)
        return self._offset


class _Loop:
    """Runs control periods for one move and keeps the latest state."""

    def __init__(self, ctl: ImpedanceController, arm: Arm, wd: ForceWatchdog,
                 off: FloatArray, native: bool, state: ArmState) -> None:
        self.ctl = ctl
        self.arm = arm
        self.wd = wd
        self.off = off
        self.native = native
        self.state = state
        self.dt = arm.control_period_s
        self.robot = ctl.robot(arm)
        self.force_sensing = arm.has(Capability.FORCE_SENSING)
        self.tau_max = np.asarray(arm.description.tau_max, dtype=float)
        self.force = wd.last_force_n
        self.hold_sp: tuple[FloatArray, FloatArray] | None = None  # set by a hold
        # what the torque law looks up once per move instead of every period
        self.frame = self.robot.frame_id(off)
        self.zero = np.zeros(len(self.tau_max))  # q̇_ref, q̈_ref of a set-point at rest
        self.inertia_update_s = ctl.config.inertia_update_s

    def step(self, q_base: FloatArray, contact: bool, dq_base: FloatArray | None = None,
             ddq_base: FloatArray | None = None, T_base: FloatArray | None = None) -> None:
        T_b = self.robot.frame_pose(q_base, self.frame) if T_base is None else T_base
        if contact:
            d = self.ctl.update_offset(self.force, self.dt, self.force_sensing)
            T_sp = shifted(T_b, d)
        else:
            T_sp = T_b
        self.servo(T_sp, q_base, dq_base, ddq_base)

    def servo(self, T_sp: FloatArray, q_base: FloatArray, dq_base: FloatArray | None = None,
              ddq_base: FloatArray | None = None) -> None:
        """One control period towards the probe set-point ``T_sp`` (null-space posture and
        IK seed ``q_base``), then the force watchdog."""
        if self.native:
            q_cmd = self.robot.ik_step(T_sp, q_base, self.off, iterations=1)
            self.state = self.arm.servo_impedance_setpoint(q_cmd)
        else:
            state = self.state
            tau = self.torque(state.q, state.dq, T_sp, q_base, dq_base, ddq_base)
            self.state = self.arm.servo_joint_torques(tau)
        self.force = self.wd.check(self.state, self.ctl.probe_axis(self.state, self.off))

    def torque(self, q: FloatArray, dq: FloatArray, T_sp: FloatArray, q_null: FloatArray,
               dq_ref: FloatArray | None, ddq_ref: FloatArray | None) -> FloatArray:
        """:meth:`ImpedanceController._torque` for this move's arm and tool (the same
        torques bit for bit; ``tests/control/test_law.py``: both call
        :func:`~autobiopsy.plugins.control.impedance_kernel.impedance_torque`) without its
        per-period set-up: the tool frame is looked up once, c + g is used in pinocchio's
        workspace, not copied, and a reference velocity or acceleration that is None (at
        rest) is a zero vector kept for the loop (q̇ − 0 = q̇ and M·0 = 0 exactly)."""
        ctl = self.ctl
        T, J, M, nle = self.robot.terms(q, dq, self.frame)
        ctl._D_age += self.dt
        if ctl._D_age >= self.inertia_update_s:
            ctl._D = ctl.damping_matrix(J, M, self.dt)
            with np.errstate(all="ignore"):
                ctl._W = _inv(J @ J.T + ctl._reg6)
            ctl._D_age = 0.0
        zero = self.zero
        return impedance_torque(T, T_sp, J, M, nle, q, dq,
                                zero if dq_ref is None else dq_ref,
                                zero if ddq_ref is None else ddq_ref, q_null, ctl._K, ctl._D,
                                ctl._W, ctl._kn, ctl._dn, self.tau_max)

    def free(self, segment: JointSegment) -> None:
        for qk, dqk, ddqk in zip(segment.positions, segment.velocities,
                                 segment.accelerations, strict=True):
            self.step(qk, False, dqk, ddqk)

    def contact(self, segment: JointSegment) -> None:
        for qk, dqk, ddqk in zip(segment.positions, segment.velocities,
                                 segment.accelerations, strict=True):
            self.step(qk, True, dqk, ddqk)

    def settle_free(self, q_goal: FloatArray, max_s: float) -> None:
        tol = self.ctl.config.position_tolerance_m
        T_goal = self.robot.fk(q_goal, self.off)
        for _ in range(round(max_s / self.dt)):
            p = self.probe_position()
            if (np.linalg.norm(p - T_goal[:3, 3]) < 0.5 * tol
                    and np.max(np.abs(self.state.dq)) < 1e-3):
                break
            self.step(q_goal, False, T_base=T_goal)

    def settle_contact(self, q_goal: FloatArray, max_s: float) -> None:
        cfg = self.ctl.config
        T_goal = self.robot.fk(q_goal, self.off)
        z = T_goal[:3, 2]
        calm = 0
        need = max(1, round(0.02 / self.dt))  # 20 ms within tolerance
        for _ in range(round(max_s / self.dt)):
            err = self.probe_position() - T_goal[:3, 3]
            lateral = float(np.linalg.norm(err - (err @ z) * z))
            ok = (self.wd.last_in_contact
                  and abs(self.force - cfg.desired_force_n) < cfg.force_tolerance_n
                  and lateral < cfg.position_tolerance_m)
            calm = calm + 1 if ok else 0
            if calm >= need:
                break
            self.step(q_goal, True, T_base=T_goal)

    def probe_position(self) -> FloatArray:
        """Probe position (B) from the arm's reported flange pose and the nominal tool."""
        T = self.state.flange_pose.matrix
        return T[:3, :3] @ self.off[:3, 3] + T[:3, 3]
