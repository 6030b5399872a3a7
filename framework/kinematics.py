"""Rigid-body kinematics and dynamics of the arm with pinocchio (base frame B, metres, radians).

:class:`RobotModel` is built from a :class:`~autobiopsy.devices.RobotDescription`. The URDF may
hold joints that are not actuated by the arm (the needle guide's ``guide_angle`` and
``needle_insertion``); every joint not in ``description.joint_names`` is locked at zero in a
reduced model, so all vectors here have one entry per actuated joint, in the order of
``joint_names``.

Conventions:
- poses are 4x4 homogeneous matrices ``T_B_X`` (frame X in the base frame B);
- Jacobians are (6, n): linear rows first, then angular, LOCAL_WORLD_ALIGNED (the velocity of
  the flange origin, or of a tool point, expressed in B axes);
- a *tool offset* is a fixed ``T_E_X`` (for the probe: ``tool.T_E_U``); with one, poses and
  Jacobians refer to frame X instead of the flange E.

Per-call pinocchio cost is about a microsecond; the methods avoid copies and Python loops so a
1 kHz control loop spends its time in physics, not here. :meth:`RobotModel.update` evaluates
everything a torque controller needs in one pass.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from autobiopsy.devices import RobotDescription
from autobiopsy.errors import ConfigError, TargetUnreachable
from autobiopsy.model import Pose

FloatArray = NDArray[np.float64]

__all__ = ["DynamicsTerms", "IkOptions", "RobotModel", "tool_offset"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def tool_offset(offset: Pose | ArrayLike | None) -> FloatArray | None:
    """A tool offset ``T_E_X`` as a 4x4 array (``None`` stays ``None``: the flange itself).

    Accepts a :class:`~autobiopsy.model.Pose` (e.g. ``tool.T_E_U``) or an array-like 4x4.
    """
    if offset is None:
        return None
    if isinstance(offset, Pose):
        return np.asarray(offset.matrix, dtype=float)
    arr = np.asarray(offset, dtype=float)
    if arr.shape != (4, 4):
        raise ValueError(f"tool offset must be 4x4, got {arr.shape}")
    return arr


@dataclass
class DynamicsTerms:
    """Everything a torque controller needs at one state (see :meth:`RobotModel.update`).

    Attributes:
        pose: (4, 4) pose of the flange or of the tool frame, base frame.
        jacobian: (6, n) LOCAL_WORLD_ALIGNED Jacobian of that frame (linear, angular).
        mass: (n, n) joint-space inertia matrix M(q), kg·m².
        nle: (n,) Coriolis, centrifugal and gravity torques c(q, q̇) + g(q), N·m.
    """

    pose: FloatArray
    jacobian: FloatArray
    mass: FloatArray
    nle: FloatArray


@dataclass(frozen=True)
class IkOptions:
    """Damped-least-squares IK settings.

    Attributes:
        max_iterations: iterations per start configuration.
        position_tolerance_m, rotation_tolerance_rad: convergence thresholds.
        damping: base DLS damping λ (dimensionless; grows with the error).
        max_step_rad: largest joint change per iteration.
        limit_margin_rad: solutions keep this far inside the joint limits.
        posture_gain: pull towards the start configuration in the Jacobian's null space
            (keeps the redundant elbow where it was and the wrist off its limits).
        restarts: extra start configurations tried (home, mid-range) when the first fails.
        local_restarts: then this many starts near the first one (seeded perturbations of
            SD ``local_spread_rad``), which find nearby solutions close to a joint limit.
        random_restarts: then this many seeded random starts inside the limits.
    """

    max_iterations: int = 200
    position_tolerance_m: float = 1e-6
    rotation_tolerance_rad: float = 1e-5
    damping: float = 1e-3
    max_step_rad: float = 0.3
    limit_margin_rad: float = 0.02
    posture_gain: float = 0.1
    restarts: int = 2
    local_restarts: int = 6
    local_spread_rad: float = 0.35
    random_restarts: int = 6


class RobotModel:
    """pinocchio model of an arm (reduced to its actuated joints), base frame B.

    Args:
        description: the arm's description (URDF path, base and flange links, joint names and
            limits).

    Raises:
        ConfigError: the URDF lacks a named joint or link, or a joint is not 1-DoF.
    """

    def __init__(self, description: RobotDescription) -> None:
        self.description = description
        try:
            full = pin.buildModelFromUrdf(description.urdf_path)
        except (RuntimeError, ValueError) as exc:
            raise ConfigError([f"{description.urdf_path}: cannot build a pinocchio model: "
                               f"{exc}"]) from exc
        wanted = list(description.joint_names)
        missing = [j for j in wanted if not full.existJointName(j)]
        if missing:
            raise ConfigError([f"{description.urdf_path}: joints not in the URDF: {missing}"])
        lock = [full.getJointId(name) for name in full.names[1:] if name not in wanted]
        model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
        if model.nq != len(wanted) or model.nv != len(wanted):
            raise ConfigError([f"{description.urdf_path}: the reduced model has nq={model.nq}, "
                               f"nv={model.nv}; expected {len(wanted)} 1-DoF joints"])
        for link in (description.flange_link, description.base_link):
            if not model.existFrame(link):
                raise ConfigError([f"{description.urdf_path}: no link {link!r}"])
        self.model = model
        self.data = model.createData()
        self.n = len(wanted)
        # Pinocchio orders joints by tree traversal; map to the description's order.
        model_order = [model.getJointId(name) - 1 for name in wanted]
        self._perm = None if model_order == list(range(self.n)) else np.array(model_order)
        self._inv_perm = None if self._perm is None else np.argsort(self._perm)
        self.flange_frame = model.getFrameId(description.flange_link)
        self._base_frame = model.getFrameId(description.base_link)
        # The base link must be fixed to the URDF root (no actuated joint above it).
        if model.frames[self._base_frame].parentJoint != 0:
            raise ConfigError([f"{description.urdf_path}: base link "
                               f"{description.base_link!r} is not fixed to the root"])
        pin.framesForwardKinematics(model, self.data, pin.neutral(model))
        T_root_base = self.data.oMf[self._base_frame].homogeneous.copy()
        self._base_is_root = bool(np.allclose(T_root_base, np.eye(4), atol=1e-12))
        self._T_base_root = np.linalg.inv(T_root_base)
        self._R_base_root = self._T_base_root[:3, :3].copy()
        self.q_min = np.asarray(description.q_min, dtype=float)
        self.q_max = np.asarray(description.q_max, dtype=float)
        self.home_q = np.asarray(description.home_q, dtype=float)
        self._lower = np.tril_indices(self.n, -1)
        self._tool_frames: dict[bytes, int] = {}
        # Whether computeAllTerms fills the whole (symmetric) M or only its upper triangle.
        q_test = np.linspace(-0.5, 0.5, self.n)
        pin.computeAllTerms(model, self.data, q_test, np.zeros(self.n))
        self._full_mass = bool(np.allclose(self.data.M, self.data.M.T, atol=1e-12))

    # --- ordering -----------------------------------------------------------------------
    def _to_model(self, q: ArrayLike) -> FloatArray:
        v = np.asarray(q, dtype=float)
        return v if self._perm is None else v[self._inv_perm]

    def _from_model_vec(self, v: FloatArray) -> FloatArray:
        return v if self._perm is None else v[self._perm]

    def _from_model_cols(self, J: FloatArray) -> FloatArray:
        return J if self._perm is None else J[:, self._perm]

    # --- base-frame helpers -------------------------------------------------------------
    def _pose_root(self, frame: int) -> FloatArray:
        return self.data.oMf[frame].homogeneous

    def _to_base(self, T_root: FloatArray) -> FloatArray:
        return T_root if self._base_is_root else self._T_base_root @ T_root

    def _jac_to_base(self, J: FloatArray) -> FloatArray:
        if self._base_is_root:
            return J
        out = np.empty_like(J)
        out[:3] = self._R_base_root @ J[:3]
        out[3:] = self._R_base_root @ J[3:]
        return out

    # --- frames -------------------------------------------------------------------------
    def frame_id(self, tool: Pose | ArrayLike | None = None) -> int:
        """pinocchio frame id of the flange, or of the tool frame ``T_E_X`` (added to the
        model as an operational frame on first use, so pinocchio computes its pose and
        Jacobian directly)."""
        if tool is None:
            return self.flange_frame
        off = tool_offset(tool)
        assert off is not None
        key = off.tobytes()
        fid = self._tool_frames.get(key)
        if fid is None:
            flange = self.model.frames[self.flange_frame]
            placement = flange.placement * pin.SE3(np.ascontiguousarray(off[:3, :3]),
                                                   np.ascontiguousarray(off[:3, 3]))
            fid = self.model.addFrame(pin.Frame(f"tool_{len(self._tool_frames)}",
                                                flange.parentJoint, self.flange_frame,
                                                placement, pin.FrameType.OP_FRAME))
            self.data = self.model.createData()
            self._tool_frames[key] = fid
        return fid

    # --- kinematics ---------------------------------------------------------------------
    def fk(self, q: ArrayLike, tool: Pose | ArrayLike | None = None) -> FloatArray:
        """Pose (4, 4) in B of the flange, or of the tool frame ``T_E_X`` when given."""
        return self.frame_pose(q, self.frame_id(tool))

    def frame_pose(self, q: ArrayLike, frame: int) -> FloatArray:
        """:meth:`fk` of pinocchio frame ``frame`` (from :meth:`frame_id`, looked up once per
        loop): its pose (4, 4) in B."""
        pin.forwardKinematics(self.model, self.data, self._to_model(q))
        return self._to_base(pin.updateFramePlacement(self.model, self.data, frame).homogeneous)

    def jacobian(self, q: ArrayLike, tool: Pose | ArrayLike | None = None) -> FloatArray:
        """(6, n) Jacobian of the flange origin (or of the tool frame origin), linear rows then
        angular, LOCAL_WORLD_ALIGNED, base-frame axes."""
        fid = self.frame_id(tool)
        J = pin.computeFrameJacobian(self.model, self.data, self._to_model(q), fid, _LWA)
        return self._from_model_cols(self._jac_to_base(J))

    def _current_pose(self, fid: int) -> FloatArray:
        """Pose of frame ``fid`` from the last kinematics pass (after :meth:`jacobian`)."""
        return self._to_base(self.data.oMf[fid].homogeneous)

    # --- dynamics -----------------------------------------------------------------------
    def _symmetric(self, M_upper: FloatArray) -> FloatArray:
        # pinocchio's CRBA may fill the upper triangle only.
        M = np.array(M_upper)
        M[self._lower] = M.T[self._lower]
        return M

    def gravity(self, q: ArrayLike) -> FloatArray:
        """(n,) gravity torques g(q), N·m (gravity along −z of the URDF root)."""
        g = pin.computeGeneralizedGravity(self.model, self.data, self._to_model(q))
        return self._from_model_vec(g)

    def nle(self, q: ArrayLike, dq: ArrayLike) -> FloatArray:
        """(n,) nonlinear effects c(q, q̇) + g(q), N·m."""
        out = pin.nonLinearEffects(self.model, self.data, self._to_model(q), self._to_model(dq))
        return self._from_model_vec(out)

    def mass(self, q: ArrayLike) -> FloatArray:
        """(n, n) symmetric joint-space inertia matrix M(q)."""
        M = self._symmetric(pin.crba(self.model, self.data, self._to_model(q)))
        return M if self._perm is None else M[np.ix_(self._perm, self._perm)]

    def update(self, q: ArrayLike, dq: ArrayLike,
               tool: Pose | ArrayLike | None = None) -> DynamicsTerms:
        """Pose, Jacobian (at the tool frame if given), M(q) and c + g in one pass."""
        T, J, M, nle = self.terms(q, dq, self.frame_id(tool))
        return DynamicsTerms(pose=T, jacobian=J, mass=M, nle=nle.copy())

    def terms(self, q: ArrayLike, dq: ArrayLike, frame: int
              ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """:meth:`update` for a control loop: the pose (4, 4, B), Jacobian (6, n), M(q)
        (n, n, kg·m²) and c + g (n, N·m) of pinocchio frame ``frame`` (from
        :meth:`frame_id`, looked up once per loop), as a tuple. The same values as
        :meth:`update`, bit for bit, but c + g may be a view of the model's workspace: valid
        until the next call on this model (copy it to keep it). M is a C-ordered copy
        (pinocchio's is column-major, and a product with it sums in another order)."""
        md, dd = self.model, self.data
        pin.computeAllTerms(md, dd, self._to_model(q), self._to_model(dq))
        T = self._to_base(pin.updateFramePlacement(md, dd, frame).homogeneous)
        J = self._jac_to_base(pin.getFrameJacobian(md, dd, frame, _LWA))
        M = dd.M.copy() if self._full_mass else self._symmetric(dd.M)
        nle = dd.nle
        if self._perm is not None:
            J = J[:, self._perm]
            M = M[np.ix_(self._perm, self._perm)]
            nle = nle[self._perm]
        return T, J, M, nle

    # --- inverse kinematics -------------------------------------------------------------
    def within_limits(self, q: ArrayLike, margin_rad: float = 0.0) -> bool:
        """Whether ``q`` lies inside the joint limits shrunk by ``margin_rad``."""
        v = np.asarray(q, dtype=float)
        return bool(np.all(v >= self.q_min + margin_rad) and np.all(v <= self.q_max - margin_rad))

    def pose_error(self, T: FloatArray, target: FloatArray) -> FloatArray:
        """(6,) twist error (position, rotation vector; B axes) that takes ``T`` to ``target``."""
        e = np.empty(6)
        e[:3] = target[:3, 3] - T[:3, 3]
        e[3:] = pin.log3(target[:3, :3] @ T[:3, :3].T)
        return e

    def ik(self, target: ArrayLike, q0: ArrayLike | None = None,
           tool: Pose | ArrayLike | None = None,
           options: IkOptions | None = None) -> FloatArray:
        """Joint positions (rad) that put the flange (or the tool frame) at ``target``.

        Damped least squares with joint limits, starting from ``q0`` (default: home) and
        pulling towards it in the null space; if that fails, retries from ``q0`` without the
        pull, then from ``options.restarts`` other starts (home, mid-range), then from seeded
        perturbations of ``q0`` and finally from seeded random starts. The restarts are
        deterministic (fixed seed), so the same call gives the same answer.

        Raises:
            TargetUnreachable: no start converged within the tolerances.
        """
        opt = options or IkOptions()
        T_d = np.asarray(target, dtype=float)
        if T_d.shape != (4, 4):
            raise ValueError(f"target must be 4x4, got {T_d.shape}")
        off = tool_offset(tool)
        first = np.asarray(q0, dtype=float) if q0 is not None else self.home_q
        free = replace(opt, posture_gain=0.0)
        # The posture pull can hold a joint on its limit; retry without it, then elsewhere.
        attempts = [(first, opt), (first, free)]
        extra = [self.home_q, 0.5 * (self.q_min + self.q_max)]
        attempts += [(start, free) for start in extra[: opt.restarts]]
        best_err = np.inf
        for start, attempt in attempts:
            q, err = self._dls(T_d, start, off, attempt)
            if q is not None:
                return q
            best_err = min(best_err, err)
        rng = np.random.default_rng(0)
        span = self.q_max - self.q_min
        starts = [first + rng.normal(0.0, opt.local_spread_rad, self.n)
                  for _ in range(opt.local_restarts)]
        starts += [self.q_min + span * rng.uniform(0.1, 0.9, self.n)
                   for _ in range(opt.random_restarts)]
        for start in starts:
            q, err = self._dls(T_d, start, off, free)
            if q is not None:
                return q
            best_err = min(best_err, err)
        p = T_d[:3, 3]
        raise TargetUnreachable(f"IK did not converge for the pose at "
                                f"({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m; "
                                f"best residual {best_err:.2e}")

    def _dls(self, T_d: FloatArray, start: FloatArray, off: FloatArray | None,
             opt: IkOptions) -> tuple[FloatArray | None, float]:
        lo = self.q_min + opt.limit_margin_rad
        hi = self.q_max - opt.limit_margin_rad
        q = np.clip(start, lo, hi)
        rest = q.copy()
        eye = np.eye(self.n)
        err_norm = np.inf
        fid = self.frame_id(off)
        for _ in range(opt.max_iterations):
            J = self.jacobian(q, off)
            e = self.pose_error(self._current_pose(fid), T_d)
            ep = float(np.linalg.norm(e[:3]))
            er = float(np.linalg.norm(e[3:]))
            err_norm = ep + er
            if ep < opt.position_tolerance_m and er < opt.rotation_tolerance_rad:
                return q, err_norm
            lam2 = opt.damping**2 + 1e-3 * float(e @ e)
            JJt = J @ J.T
            JJt[np.diag_indices(6)] += lam2
            dq = J.T @ np.linalg.solve(JJt, e)
            # Secondary task: stay near the start posture, in the exact null space of J.
            if opt.posture_gain > 0:
                null = eye - np.linalg.pinv(J, rcond=1e-6) @ J
                dq += null @ (opt.posture_gain * (rest - q))
            step = float(np.max(np.abs(dq)))
            if step > opt.max_step_rad:
                dq *= opt.max_step_rad / step
            q = np.clip(q + dq, lo, hi)
        return None, err_norm

    def ik_step(self, target: ArrayLike, q: ArrayLike, tool: Pose | ArrayLike | None = None,
                damping: float = 1e-2, iterations: int = 1) -> FloatArray:
        """A few DLS iterations from ``q`` towards ``target`` (for streaming set-points, where
        the previous solution is a good start). Clipped to the joint limits; never raises."""
        off = tool_offset(tool)
        T_d = np.asarray(target, dtype=float)
        qc = np.asarray(q, dtype=float).copy()
        fid = self.frame_id(off)
        for _ in range(iterations):
            J = self.jacobian(qc, off)
            e = self.pose_error(self._current_pose(fid), T_d)
            JJt = J @ J.T
            JJt[np.diag_indices(6)] += damping**2
            qc = np.clip(qc + J.T @ np.linalg.solve(JJt, e), self.q_min, self.q_max)
        return qc
