"""The simulated iiwa 7 (plugin ``arm: pybullet``): joint position and joint torque control at
1 kHz in the shared :class:`~autobiopsy.hardware.sim.world.SimWorld`.

Each ``servo_*`` call applies one command for one physics step (``world.time_step_s``) and
returns the state at its end.

- ``servo_joint_positions(q)``: PyBullet's POSITION_CONTROL servo towards ``q`` with the
  world's gains and the iiwa 7 torque limits as the motors' maximum force — a stiff position
  controller, like KUKA's position mode.
- ``servo_joint_torques(tau)``: the motors are released (VELOCITY_CONTROL, force 0) and
  ``tau`` is applied as is. **Gravity is not compensated by the arm**: the controller must add
  g(q) (and, if it wants, Coriolis terms) itself, e.g. from pinocchio on the same URDF
  (:attr:`description`). ``SimArmConfig.gravity_compensation = True`` makes the arm add
  PyBullet's g(q), like a robot whose torque interface is gravity-compensated.

Safety: a commanded or reached joint position beyond the limits, a joint speed above the iiwa
7 velocity limits or a torque command above the torque limits stops the arm (holds position)
and raises :class:`~autobiopsy.errors.JointLimitExceeded`; the flange or the probe leaving the
workspace box stops the arm and raises :class:`~autobiopsy.errors.WorkspaceViolation`.

The state carries the measured contact force (with the error model's sensor noise), plus the
inserted needle's reaction through the guide (``world.needle_reaction_b()``), as the probe
wrench, and the contact flag; the flange pose is the arm's own (exact) kinematics.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from operator import sub
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from autobiopsy.context import BuildContext
from autobiopsy.devices import Arm, ArmState, Capability, RobotDescription
from autobiopsy.errors import DeviceFault, JointLimitExceeded, WorkspaceViolation
from autobiopsy.hardware.sim.bullet import pybullet as p
from autobiopsy.hardware.sim.config import SimArmConfig
from autobiopsy.hardware.sim.world import SimWorld, world_from_context
from autobiopsy.model import Pose
from autobiopsy.tool import ToolModel

__all__ = ["SimArm", "SimArmConfig"]

FloatArray = NDArray[np.float64]


@dataclass(slots=True)
class _Sample:
    """The arm at one step, as the 1 kHz checks use it: plain arrays, not yet a record.

    Attributes:
        time_s: simulated time, seconds.
        q, dq, tau: (7,) joint positions (rad), velocities (rad/s), torques (N·m).
        T_B_E: (4, 4) flange pose in B from the arm's kinematics.
        wrench: (6,) measured force (N) and moment (N·m) at the nominal probe tip, B.
        in_contact: probe-skin contact.
        tip: (3,) nominal probe tip in B, metres (for the workspace check).
    """

    time_s: float
    q: FloatArray
    dq: FloatArray
    tau: FloatArray
    T_B_E: FloatArray
    wrench: FloatArray
    in_contact: bool
    tip: FloatArray

    def record(self) -> ArmState:
        """The :class:`ArmState` (the port's answer) built from this sample, without pydantic's
        validation (``model_construct``) when the sample is finite (see :meth:`_trusted`): the
        same record, field for field, as the validating constructor, which it falls back on
        otherwise."""
        if self._trusted():
            for a in (self.q, self.dq, self.tau, self.T_B_E, self.wrench):
                a.setflags(write=False)
            # pydantic's own non-validating constructor (public API: nothing here writes
            # pydantic's internals), every field given
            return ArmState.model_construct(
                time_s=self.time_s, q=self.q, dq=self.dq, tau=self.tau,
                flange_pose=Pose.model_construct(matrix=self.T_B_E, parent="B", child="E"),
                wrench=self.wrench, in_contact=self.in_contact,
                wrench_measured_in=None, host_time_s=None, source_time_s=None)
        return self.validated()

    def validated(self) -> ArmState:
        """The :class:`ArmState` through pydantic's validation (raises on a bad sample)."""
        return ArmState(time_s=self.time_s, q=self.q, dq=self.dq, tau=self.tau,
                        flange_pose=Pose(matrix=self.T_B_E, parent="B", child="E"),
                        wrench=self.wrench, in_contact=self.in_contact,
                        wrench_measured_in=None, host_time_s=None, source_time_s=None)

    def _trusted(self) -> bool:
        """Whether the validation would pass on this sample and may be skipped (validating
        costs ≈ 18 µs, ``model_construct`` with this check ≈ 10 µs, at load ~18). What it
        checks holds by construction except finiteness, which is checked here:

        - dtypes and shapes: ``q``, ``dq``, ``tau`` (7,), ``wrench`` (6,) and ``T_B_E`` (4, 4)
          are float64 arrays built by :meth:`SimArm._sample` (asserted below, cheaply);
        - the arrays are this step's: new arrays, or the world's reads of this step, which
          it never writes into and replaces at the next step (``SimWorld.joint_arrays``,
          ``SimWorld._flange``), so making them read-only in place gives what ``ArraySpec``
          gives, a read-only array no one writes;
        - ``T_B_E``'s rotation is PyBullet's ``getMatrixFromQuaternion``, which scales by
          ``2/|q|²`` and so is a proper rotation for any quaternion (to rounding, ~1e-16,
          far inside ``Pose``'s 1e-6), with the last row written as ``0, 0, 0, 1``;
        - finiteness: a sum of floats is finite only if every term is (a NaN or an infinity
          propagates); a finite sum can only overflow to infinity for values near 1e308, and
          then the validating path decides, as before.
        """
        q, dq, tau, T, w = self.q, self.dq, self.tau, self.T_B_E, self.wrench
        if not (q.shape == dq.shape == tau.shape == (7,) and w.shape == (6,)
                and T.shape == (4, 4) and q.dtype == dq.dtype == tau.dtype == w.dtype
                == T.dtype == np.float64):
            return False
        return math.isfinite(self.time_s + sum(q.tolist()) + sum(dq.tolist())
                             + sum(tau.tolist()) + sum(w.tolist()) + sum(T.ravel().tolist()))


@dataclass(frozen=True)
class _Limits:
    """The arm's limits, gathered once (the description and config are fixed): arrays for
    the error messages, tuples of floats for the per-step checks (plain Python comparisons
    of 7 values beat numpy's per-call overhead)."""

    q_min: FloatArray
    q_max: FloatArray
    q_lo: FloatArray  # reached positions: q_min − tolerance
    q_hi: FloatArray
    dq_max: FloatArray  # scaled by velocity_limit_scale
    tau_max: FloatArray
    ws_lo: FloatArray  # (3,) workspace box
    ws_hi: FloatArray
    t_E_U: FloatArray  # (4,) nominal probe origin in the flange frame, homogeneous

    def tuples(self) -> tuple[tuple[float, ...], ...]:
        """(q_min, q_max, q_lo, q_hi, dq_max, tau_max, ws_lo, ws_hi) as tuples."""
        return tuple(tuple(a.tolist()) for a in (self.q_min, self.q_max, self.q_lo, self.q_hi,
                                                  self.dq_max, self.tau_max, self.ws_lo,
                                                  self.ws_hi))


def _beyond(values: list[float], lo: tuple[float, ...], hi: tuple[float, ...]) -> bool:
    """Some value below its lower or above its upper bound (exact: the sign of a float
    difference is the comparison)."""
    return min(map(sub, values, lo)) < 0.0 or max(map(sub, values, hi)) > 0.0


class SimArm(Arm):
    """The simulated arm (see the module docstring). Built by ``factory(config, context)``
    with ``context.world`` a :class:`SimWorld`."""

    capabilities: ClassVar[frozenset[Capability]] = frozenset({
        Capability.JOINT_POSITION, Capability.JOINT_TORQUE, Capability.FORCE_SENSING,
        Capability.CONTACT_SENSING, Capability.SIMULATED})

    config: SimArmConfig

    def __init__(self, config: SimArmConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self._world: SimWorld | None = context.world
        self._last_tau = np.zeros(7)
        self._counts = {"position_steps": 0, "torque_steps": 0, "stops": 0}
        self._max_force = 0.0
        self._connected_wall = 0.0
        self._limits_cache: tuple[SimWorld, _Limits, tuple[tuple[float, ...], ...]] | None = None

    # --- properties ----------------------------------------------------------------------
    @property
    def world(self) -> SimWorld:
        """The shared world."""
        return world_from_context(self.context, "arm.pybullet")

    @property
    def description(self) -> RobotDescription:
        """iiwa 7 R800 kinematics, limits and URDF (with the tool)."""
        return self.world.description

    @property
    def tool(self) -> ToolModel:
        """The nominal tool (CAD ``T_E_U``, ``T_E_C``); the world holds the true one."""
        return self.world.tool

    @property
    def control_period_s(self) -> float:
        """One physics step, seconds."""
        return self.world.dt

    def _limits(self, world: SimWorld) -> _Limits:
        return self._limit_cache(world)[1]

    def _limit_cache(self, world: SimWorld
                     ) -> tuple[SimWorld, _Limits, tuple[tuple[float, ...], ...]]:
        cache = self._limits_cache
        if cache is None or cache[0] is not world:
            d = world.description
            cfg = self.config
            tol = cfg.limit_tolerance_rad
            q_min, q_max = np.asarray(d.q_min, dtype=float), np.asarray(d.q_max, dtype=float)
            lim = _Limits(
                q_min=q_min, q_max=q_max, q_lo=q_min - tol, q_hi=q_max + tol,
                dq_max=np.asarray(d.dq_max, dtype=float) * cfg.velocity_limit_scale,
                tau_max=np.asarray(d.tau_max, dtype=float),
                ws_lo=np.asarray(cfg.workspace_lower_m, dtype=float),
                ws_hi=np.asarray(cfg.workspace_upper_m, dtype=float),
                t_E_U=np.array(world.tool.T_E_U.matrix[:, 3], dtype=float))
            cache = (world, lim, lim.tuples())
            self._limits_cache = cache
        return cache

    # --- lifecycle -----------------------------------------------------------------------
    def _connect(self) -> None:
        world = self.world
        if world.closed:
            raise DeviceFault("the simulated world is closed", device=self.name)
        world.hold_arm()
        self._connected_wall = time.perf_counter()

    def _close(self) -> None:
        self.stop()

    # --- control -------------------------------------------------------------------------
    def servo_joint_positions(self, q: np.ndarray) -> ArmState:
        """Track joint positions ``q`` (rad) for one step with the position servo."""
        self._require_connected()
        target, values = self._vector(q, "q")
        world = self.world
        _, lim, (q_min, q_max, *_rest) = self._limit_cache(world)
        if _beyond(values, q_min, q_max):
            self.stop()
            bad = np.flatnonzero((target < lim.q_min) | (target > lim.q_max))
            raise JointLimitExceeded(f"commanded joint(s) {[int(i) + 1 for i in bad]} beyond "
                                     f"their position limits: {np.round(target[bad], 4)}")
        world.command_positions(target)
        world.step(1)
        self._counts["position_steps"] += 1
        return self._checked_state()

    def servo_joint_torques(self, tau: np.ndarray) -> ArmState:
        """Apply joint torques ``tau`` (N·m) for one step. Gravity is NOT added unless
        ``gravity_compensation`` is set: the controller supplies it."""
        self._require_connected()
        cmd, values = self._vector(tau, "tau")
        world = self.world
        _, lim, t = self._limit_cache(world)
        if max(map(sub, map(abs, values), t[5])) > 0.0:
            self.stop()
            bad = np.flatnonzero(np.abs(cmd) > lim.tau_max)
            raise JointLimitExceeded(f"torque command on joint(s) {[int(i) + 1 for i in bad]} "
                                     f"beyond the limits: {np.round(cmd[bad], 2)} N·m")
        if self.config.gravity_compensation:
            cmd = cmd + self._gravity()
        world.command_torques(cmd)
        world.step(1)
        self._last_tau = cmd
        self._counts["torque_steps"] += 1
        return self._checked_state()

    def _gravity(self) -> FloatArray:
        world = self.world
        n = p.getNumJoints(world.robot_id, physicsClientId=world.client)
        movable = [j for j in range(n) if p.getJointInfo(world.robot_id, j,
                   physicsClientId=world.client)[2] != p.JOINT_FIXED]
        states = p.getJointStates(world.robot_id, movable, physicsClientId=world.client)
        q = [s[0] for s in states]
        zeros = [0.0] * len(movable)
        g = p.calculateInverseDynamics(world.robot_id, q, zeros, zeros,
                                       physicsClientId=world.client)
        index = {j: i for i, j in enumerate(movable)}
        return np.array([g[index[j]] for j in world.arm_joints])

    def stop(self) -> None:
        """Hold the current position. Safe at any time, also when disconnected or after the
        world closed."""
        world = self._world if self._world is not None else self.context.world
        if not isinstance(world, SimWorld) or world.closed:
            return
        world.hold_arm()
        self._counts["stops"] += 1

    # --- state ---------------------------------------------------------------------------
    def state(self) -> ArmState:
        """Joints, flange pose, measured probe wrench and contact flag at the current time."""
        self._require_connected()
        return self._sample().validated()

    def _sample(self) -> _Sample:
        """The state at the current time, with the probe tip (nominal tool) in B."""
        world = self.world
        # this step's arrays, not copies: nothing writes into them (the world reads new ones
        # every step) and the record makes them read-only
        q, dq, tau = world.joint_arrays()
        if world.arm_mode == "torque":
            tau = self._last_tau.copy()
        T_B_E = world._flange()[0]
        contact = world.contact_state()
        tip = T_B_E[:3] @ self._limits(world).t_E_U
        fx, fy, fz = contact.measured_force_b.tolist()
        if contact.in_contact:
            rx, ry, rz = (contact.point_b - tip).tolist()
            wrench = np.array((fx, fy, fz, ry * fz - rz * fy, rz * fx - rx * fz,
                               rx * fy - ry * fx))
        else:
            wrench = np.array((fx, fy, fz, 0.0, 0.0, 0.0))
        reaction = world.needle_reaction_b() if world.needle_forces.load is not None else None
        if reaction is not None:
            # the needle's reaction through the guide is an external force on the tool too
            # (the iiwa estimates the external wrench from its joint torques)
            f, pt = reaction
            wrench[:3] += f
            # (pt − tip) × f on plain floats, the same products and differences bit for bit:
            # np.cross on 3-vectors costs >10× as much (3 % of the needle step's samples)
            (ax, ay, az), (bx, by, bz) = (pt - tip).tolist(), f.tolist()
            wrench[3:] += (ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx)
        tx, ty, tz = contact.force_b.tolist()
        self._max_force = max(self._max_force, (tx * tx + ty * ty + tz * tz) ** 0.5)
        return _Sample(time_s=world.time_s, q=q, dq=dq, tau=tau, T_B_E=T_B_E, wrench=wrench,
                       in_contact=bool(contact.in_contact), tip=tip)

    def _checked_state(self) -> ArmState:
        """The state after a step, once the joint, speed and workspace limits are checked
        on the plain sample (a violation stops the arm and raises)."""
        st = self._sample()
        _, lim, (_, _, q_lo, q_hi, dq_max, _, ws_lo, ws_hi) = self._limit_cache(self.world)
        q, dq, tip = st.q, st.dq, st.tip
        if _beyond(q.tolist(), q_lo, q_hi):
            over = (q < lim.q_lo) | (q > lim.q_hi)
            self.stop()
            raise JointLimitExceeded(f"joint(s) {[int(i) + 1 for i in np.flatnonzero(over)]} "
                                     f"reached their position limits: "
                                     f"{np.round(q[over], 4)} rad")
        if max(map(sub, map(abs, dq.tolist()), dq_max)) > 0.0:
            fast = np.abs(dq) > lim.dq_max
            self.stop()
            raise JointLimitExceeded(f"joint(s) {[int(i) + 1 for i in np.flatnonzero(fast)]} "
                                     f"exceed their velocity limits: "
                                     f"{np.round(dq[fast], 3)} rad/s")
        flange = st.T_B_E[:3, 3]
        lo, hi = lim.ws_lo, lim.ws_hi
        if _beyond(flange.tolist(), ws_lo, ws_hi) or _beyond(tip.tolist(), ws_lo, ws_hi):
            for name, pt in (("flange", flange), ("probe", tip)):
                if np.any(pt < lo) or np.any(pt > hi):
                    self.stop()
                    raise WorkspaceViolation(f"{name} at {np.round(pt, 4)} m left the workspace "
                                             f"box {lo.tolist()}..{hi.tolist()}")
        return st.record()

    def _vector(self, value: np.ndarray, what: str) -> tuple[FloatArray, list[float]]:
        """The command as a (7,) float array and as a list of floats (checked finite)."""
        arr = np.asarray(value, dtype=float).reshape(-1)
        values = arr.tolist()
        if len(values) != 7 or not all(map(math.isfinite, values)):
            self.stop()
            raise JointLimitExceeded(f"{what} must be 7 finite values, got {arr.shape}")
        return arr, values

    # --- bookkeeping ---------------------------------------------------------------------
    def stats(self) -> dict[str, Any]:
        """Sim time, wall time spent stepping, real-time factor, step counts, peak force."""
        world = self._world if isinstance(self._world, SimWorld) else None
        out: dict[str, Any] = dict(self._counts)
        out["max_contact_force_n"] = self._max_force
        if world is not None:
            ws = world.stats()
            out.update(sim_time_s=ws["sim_time_s"], step_wall_s=ws["step_wall_s"],
                       real_time_factor=ws["real_time_factor"])
            if self._connected_wall:
                out["wall_time_s"] = time.perf_counter() - self._connected_wall
        return out


class SimArmGui(SimArm):
    """The simulated arm in a world with the PyBullet window open."""

    capabilities: ClassVar[frozenset[Capability]] = SimArm.capabilities | {Capability.GUI}


def make_arm(config: SimArmConfig, context: BuildContext) -> SimArm:
    """Factory of ``arm: pybullet`` (needs ``context.world``)."""
    if context.world is None:
        world_from_context(context, "arm.pybullet")  # raises the ConfigError
    world = context.world
    gui = isinstance(world, SimWorld) and world.config.gui
    return SimArmGui(config, context) if gui else SimArm(config, context)
