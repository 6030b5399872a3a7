"""The simulated rig's world: one PyBullet physics client holding the iiwa 7 with its tool, the
table and the mannequin phantom, stepped at 1 kHz with an explicit tissue-contact model.

Every simulated device of a run shares one :class:`SimWorld` through ``context.world``. The
world owns the physics client and the truth: the true flange, probe and camera poses (the
probe and camera carry the run's seeded calibration errors), the contact state, the lesions
and the needle. Devices read what a real device could measure; only evaluators read the truth.

Each :meth:`SimWorld.step` applies the contact force computed at the end of the previous step
to the probe (``applyExternalForce``, WORLD_FRAME, at the contact point), advances PyBullet by
``time_step_s`` and recomputes the contact from the new TRUE probe pose and velocity. The
contact model is explicit (:mod:`~autobiopsy.hardware.sim.contact`), not PyBullet's
``contactStiffness``; the phantom is a visual body only, nothing collides with it.

Cost (``benchmarks/sim_step.py``): a step is PyBullet's ``stepSimulation`` plus the contact model
plus bookkeeping; the arm's joint and flange states are read from PyBullet once per step (cached
until the next step or :meth:`SimWorld.reset_arm`; callers get fresh arrays), and while the
position servo runs its new targets go out in one array call (unchanged ones not at all).

Frames: everything the API returns is in the robot base frame B. The robot base sits at
``base_position_m``/``base_yaw_rad`` in PyBullet's world frame W (default W = B); renderers that
use PyBullet's camera need :attr:`SimWorld.T_W_B`.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.devices import NeedleTruth, RobotDescription, TrueLesion, World
from autobiopsy.errors import ConfigError
from autobiopsy.hardware.sim import robot_urdf
from autobiopsy.hardware.sim.bullet import pybullet as p
from autobiopsy.hardware.sim.calibration_targets import Sphere, add_board, with_bead
from autobiopsy.hardware.sim.config import WorldConfig
from autobiopsy.hardware.sim.contact import ContactState, TissueContact
from autobiopsy.hardware.sim.error_model import Calibration, ErrorModel
from autobiopsy.hardware.sim.needle_forces import NeedleForceModel
from autobiopsy.hardware.sim.needle_physics import NeedlePhysics
from autobiopsy.hardware.sim.phantom import AIR, Phantom, seeded_rng
from autobiopsy.hardware.sim.pose_history import PoseHistory
from autobiopsy.hardware.sim.water_bath import WaterBath, add_bath
from autobiopsy.model import Atlas, Pose, SurfaceMesh
from autobiopsy.tool import ToolModel

__all__ = ["SimWorld", "WorldConfig", "check_display", "perturb", "world_from_context"]

FloatArray = NDArray[np.float64]
_Vec3 = tuple[float, float, float]


def perturb(T: FloatArray, cal: Calibration, rng: np.random.Generator) -> FloatArray:
    """``T · [R(ω) t]`` with per-axis ``t ~ N(0, translation_sd_m)``, ``ω ~ N(0,
    rotation_sd_rad)`` (a rigid calibration error; always draws, so streams stay aligned)."""
    t = rng.normal(0.0, 1.0, 3) * cal.translation_sd_m
    w = rng.normal(0.0, 1.0, 3) * cal.rotation_sd_rad
    return np.asarray(T, dtype=float) @ tf.make(tf.from_axis_angle(w, float(np.linalg.norm(w))), t)


def check_display(gui: bool, environ: dict[str, str] | None = None,
                  platform: str | None = None) -> None:
    """Refuse ``gui: true`` on a Linux machine without a display (no ``DISPLAY``), where
    PyBullet's window cannot open, with a :class:`ConfigError` saying what to do.

    Args:
        gui: the world's ``gui`` setting.
        environ: the environment (default ``os.environ``); platform: default ``sys.platform``.
    """
    env = os.environ if environ is None else environ
    plat = sys.platform if platform is None else platform
    if gui and plat.startswith("linux") and not env.get("DISPLAY"):
        raise ConfigError(["world.pybullet.gui: true needs a display, but DISPLAY is not set "
                           "(a headless machine or an SSH session without X forwarding); set "
                           "`gui: false` to run headless, or run from a desktop session or "
                           "under `xvfb-run`"])


def _pose_from_state(pos: Any, orn: Any) -> FloatArray:
    """(4, 4) pose of a PyBullet (position, quaternion) pair, built in one array call.

    Once per 1 kHz step: PyBullet's own C conversion (~1 µs) rather than SciPy's
    ``Rotation.from_quat`` (~20 µs for a single rotation)."""
    m = p.getMatrixFromQuaternion(orn)
    return np.array((m[0], m[1], m[2], pos[0], m[3], m[4], m[5], pos[1],
                     m[6], m[7], m[8], pos[2], 0.0, 0.0, 0.0, 1.0)).reshape(4, 4)


class SimWorld(World):
    """One simulated rig (see the module docstring).

    Args:
        config: the world's parameters.
        seed: the run's seed; every random stream derives from it (:meth:`rng`).

    Attributes:
        client: PyBullet physics client id; robot_id: the arm's body id.
        phantom: the :class:`Phantom`; contact: the :class:`TissueContact`.
        errors: the :class:`ErrorModel`; tool: the nominal tool; tool_true: the tool with the
            seeded calibration errors (``T_E_U``, ``T_E_C``).
        time_s: simulated time, seconds.
        description: the arm's :class:`RobotDescription` (URDF written to the cache dir).
        arm_joints: PyBullet joint indices of the 7 arm joints.
        arm_mode: ``"position"``, ``"torque"`` or ``"hold"`` (who drives the arm's motors).
    """

    def __init__(self, config: WorldConfig | None = None, seed: int = 0) -> None:
        self.config = cfg = config if config is not None else WorldConfig()
        check_display(cfg.gui)
        self.seed = int(seed)
        self.errors: ErrorModel = cfg.errors
        self.tool: ToolModel = cfg.tool
        self.time_s = 0.0
        self.dt = cfg.time_step_s
        self._closed = False
        self.arm_mode = "hold"
        self._steps = 0
        self._step_wall_s = 0.0
        self._created_wall = time.perf_counter()
        self.T_W_B = tf.make(tf.rotz(cfg.base_yaw_rad), cfg.base_position_m)
        self.T_B_W = tf.inverse(self.T_W_B)
        self._base_at_origin = bool(np.array_equal(self.T_W_B, np.eye(4)))
        # the robot's physics state is read once per step (or reset): cached under this key
        self._state_gen = 0
        self._flange_cache: tuple[int, FloatArray, _Vec3, _Vec3, _Vec3] | None = None
        self._joint_cache: tuple[int, FloatArray, FloatArray, FloatArray] | None = None
        self._probe_cache: tuple[int, FloatArray] | None = None  # true T_B_U of the contact
        self._last_position_cmd: tuple[bytes, bytes] | None = None
        self.tool_true = self._true_tool()
        self._T_E_U_true = self.tool_true.T_E_U.matrix
        latency = self.errors.ultrasound.latency_s
        self.probe_history = PoseHistory(latency, self.dt) if latency > 0 else None
        # --- patient and contact
        self.phantom = Phantom(cfg.phantom, seed=self.seed,
                               keypoint_placement_sd_m=self.errors.keypoint_placement_sd_m)
        #: small structures the scanner must sample finely (the calibration beads)
        self.calibration_spheres: list[Sphere] = []
        for bead in cfg.calibration.beads:  # the probe calibration's point targets
            self.phantom.tissue = with_bead(  # type: ignore[method-assign,assignment]
                self.phantom.tissue, bead)
            self.calibration_spheres.append(bead.sphere())
        #: the water tank of the guide calibration (hardware/sim/water_bath.py), or None
        self.water_bath = (None if cfg.calibration.water_bath is None else WaterBath(
            cfg.calibration.water_bath, self.phantom.config.table_height_m))
        self.contact = TissueContact(self.phantom, probe=self.tool.probe, config=cfg.contact,
                                     errors=self.errors, rng=self.rng("contact/force_noise"))
        # --- physics
        self.urdf_path: Path = robot_urdf.write_urdf(self.tool)
        home = np.asarray(cfg.home_q, dtype=float)
        self.description: RobotDescription = robot_urdf.description(self.tool, self.urdf_path,
                                                                    home_q=home)
        self.client = p.connect(p.GUI if cfg.gui else p.DIRECT)
        if self.client < 0:
            raise ConfigError(["world.pybullet: cannot open a PyBullet client"
                               + (" with a GUI (no display?)" if cfg.gui else "")])
        try:
            self._build_scene()
        except Exception:
            p.disconnect(self.client)
            raise
        self.needle = NeedlePhysics(self.tool.needle_guide, self.errors.needle, self.rng)
        self.needle_forces = NeedleForceModel(cfg.needle_forces)
        self._needle_push_step = 0
        self.reset_arm(home)

    # --- construction ------------------------------------------------------------------
    def _true_tool(self) -> ToolModel:
        T_E_U = perturb(self.tool.T_E_U.matrix, self.errors.probe_calibration,
                        self.rng("calibration/probe"))
        T_E_C = perturb(self.tool.T_E_C.matrix, self.errors.camera_calibration,
                        self.rng("calibration/camera"))
        return self.tool.model_copy(update={
            "T_E_U": Pose(matrix=_clean(T_E_U), parent="E", child="U"),
            "T_E_C": Pose(matrix=_clean(T_E_C), parent="E", child="C"),
        })

    def _build_scene(self) -> None:
        c = self.client
        cfg = self.config
        p.setTimeStep(self.dt, physicsClientId=c)
        p.setGravity(0, 0, -cfg.gravity_m_s2, physicsClientId=c)
        p.setPhysicsEngineParameter(numSolverIterations=cfg.solver_iterations, physicsClientId=c)
        pos, orn = self._w_pose(np.eye(4))
        self.robot_id = p.loadURDF(str(self.urdf_path), pos, orn, useFixedBase=True,
                                   flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        joints: dict[str, int] = {}
        links: dict[str, int] = {}
        for j in range(p.getNumJoints(self.robot_id, physicsClientId=c)):
            info = p.getJointInfo(self.robot_id, j, physicsClientId=c)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j
        self.arm_joints = [joints[n] for n in robot_urdf.ARM_JOINTS]
        self._servo_vmax = [float(v) for v in 0.95 * robot_urdf.DQ_MAX]
        self.guide_joint = joints[robot_urdf.GUIDE_JOINT]
        self.insertion_joint = joints[robot_urdf.INSERTION_JOINT]
        self.flange_link = links[robot_urdf.FLANGE_LINK]
        self.probe_link = links[robot_urdf.PROBE_LINK]
        self.camera_link = links[robot_urdf.CAMERA_LINK]
        self.needle_link = links[robot_urdf.NEEDLE_LINK]
        for link in range(-1, p.getNumJoints(self.robot_id, physicsClientId=c)):
            p.changeDynamics(self.robot_id, link, linearDamping=0.0, angularDamping=0.0,
                             jointDamping=0.0, physicsClientId=c)
        for j in (self.guide_joint, self.insertion_joint):
            p.setJointMotorControl2(self.robot_id, j, p.POSITION_CONTROL, targetPosition=0.0,
                                    force=50.0, physicsClientId=c)
        self._add_phantom_visuals()
        board = self.config.calibration.board
        self.board_body = None if board is None else add_board(
            c, self.T_W_B, board, self.phantom.config.table_height_m,
            self.urdf_path.parent.parent / "calibration")
        self.bath_bodies = ([] if self.water_bath is None
                            else add_bath(c, self.T_W_B, self.water_bath))

    def _w_pose(self, T_B_X: FloatArray) -> tuple[list[float], list[float]]:
        """PyBullet (position, quaternion) in W of a pose given in B."""
        T = self.T_W_B @ T_B_X
        return list(T[:3, 3]), tf.quaternion(T[:3, :3]).tolist()

    def _add_phantom_visuals(self) -> None:
        c = self.client
        ph = self.phantom
        v, t = ph.surface_mesh()
        v_w = tf.apply(self.T_W_B, v)
        skin = np.array([*ph.config.skin_color, 255]) / 255.0
        vis = p.createVisualShape(p.GEOM_MESH, vertices=v_w.tolist(),
                                  indices=t.ravel().tolist(), rgbaColor=skin.tolist(),
                                  physicsClientId=c)
        self.phantom_body = p.createMultiBody(baseMass=0, baseVisualShapeIndex=vis,
                                              physicsClientId=c)
        # table under the mannequin
        centre = np.array([*ph.config.center_xy_m, ph.config.table_height_m - 0.01])
        tv = p.createVisualShape(p.GEOM_BOX, halfExtents=[0.35, 0.55, 0.01],
                                 rgbaColor=[0.45, 0.45, 0.5, 1.0], physicsClientId=c)
        pos, orn = self._w_pose(tf.make(tf.rotz(ph.config.yaw_rad), centre))
        self.table_body = p.createMultiBody(baseMass=0, baseVisualShapeIndex=tv,
                                            basePosition=pos, baseOrientation=orn,
                                            physicsClientId=c)
        self.marker_bodies: dict[str, int] = {}
        thickness = 0.0015
        for name, m in ph.markers.items():
            n = ph.marker_normals[name]
            rgba = [*(np.array(ph.marker_colors[name]) / 255.0), 1.0]
            mv = p.createVisualShape(p.GEOM_CYLINDER, radius=ph.config.marker_radius_m,
                                     length=thickness, rgbaColor=rgba, physicsClientId=c)
            R = tf.look_rotation(n, (1.0, 0.0, 0.0)) if abs(n[0]) < 0.9 else tf.look_rotation(n)
            pos, orn = self._w_pose(tf.make(R, m + n * (thickness / 2 - 0.0003)))
            self.marker_bodies[name] = p.createMultiBody(
                baseMass=0, baseVisualShapeIndex=mv, basePosition=pos, baseOrientation=orn,
                physicsClientId=c)

    # --- randomness ----------------------------------------------------------------------
    def rng(self, stream: str = "") -> np.random.Generator:
        """Independent, reproducible generator for ``(seed, stream)``."""
        return seeded_rng(self.seed, f"world/{stream}")

    # --- arm motors (used by the simulated arm) ------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise ConfigError(["the simulated world is closed"])

    def _changed(self) -> None:
        """The robot's physics state changed (a step or a reset): drop the cached reads."""
        self._state_gen += 1

    def joint_states(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Arm joint positions (rad), velocities (rad/s) and applied motor torques (N·m)
        (fresh arrays; PyBullet is asked once per step)."""
        q, dq, tau = self.joint_arrays()
        return q.copy(), dq.copy(), tau.copy()

    def joint_arrays(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """:meth:`joint_states` without the copies, for the simulated arm's 1 kHz state: the
        arrays are this step's (each step reads new ones) and the caller must not write into
        them (the arm makes them read-only in its record)."""
        cache = self._joint_cache
        if cache is None or cache[0] != self._state_gen:
            states = p.getJointStates(self.robot_id, self.arm_joints,
                                      physicsClientId=self.client)
            pos, vel, _, tau = zip(*states, strict=True)
            cache = (self._state_gen, np.array(pos), np.array(vel), np.array(tau))
            self._joint_cache = cache
        return cache[1], cache[2], cache[3]

    def command_positions(self, q: FloatArray, max_torque: FloatArray | None = None) -> None:
        """Drive the arm's joints towards ``q`` (rad) with PyBullet's position servo, its
        torque limited to ``max_torque`` (default the iiwa 7 limits) and its speed to 95 % of
        the iiwa 7 velocity limits (the drives' own limit)."""
        forces = robot_urdf.TAU_MAX if max_torque is None else max_torque
        targets = np.asarray(q, dtype=float)
        force_arr = np.asarray(forces, dtype=float)
        key = (targets.tobytes(), force_arr.tobytes())
        rid, c, mode = self.robot_id, self.client, p.POSITION_CONTROL
        kp, kd = self.config.position_gain, self.config.velocity_gain
        if self.arm_mode == "position":
            # already servoing: the speed limit set on entry stays with PyBullet's motors,
            # so one array call updates the targets (nothing at all if they are unchanged)
            if key != self._last_position_cmd:
                n = len(self.arm_joints)
                p.setJointMotorControlArray(rid, self.arm_joints, mode,
                                            targetPositions=targets.tolist(),
                                            targetVelocities=[0.0] * n,
                                            forces=force_arr.tolist(), positionGains=[kp] * n,
                                            velocityGains=[kd] * n, physicsClientId=c)
        else:
            for j, target, force, vmax in zip(self.arm_joints, targets.tolist(),
                                              force_arr.tolist(), self._servo_vmax,
                                              strict=True):
                p.setJointMotorControl2(rid, j, mode, targetPosition=target, targetVelocity=0.0,
                                        positionGain=kp, velocityGain=kd, force=force,
                                        maxVelocity=vmax, physicsClientId=c)
        self.arm_mode = "position"
        self._last_position_cmd = key

    def release_arm(self) -> None:
        """Switch the arm's motors off (VELOCITY_CONTROL with zero force) for torque control."""
        n = len(self.arm_joints)
        p.setJointMotorControlArray(self.robot_id, self.arm_joints, p.VELOCITY_CONTROL,
                                    targetVelocities=[0.0] * n, forces=[0.0] * n,
                                    physicsClientId=self.client)
        self.arm_mode = "torque"

    def command_torques(self, tau: FloatArray) -> None:
        """Apply joint torques ``tau`` (N·m) for the next step (releases the motors first if
        needed). Nothing is added: gravity compensation is the controller's job."""
        if self.arm_mode != "torque":
            self.release_arm()
        p.setJointMotorControlArray(self.robot_id, self.arm_joints, p.TORQUE_CONTROL,
                                    forces=np.asarray(tau, dtype=float).tolist(),
                                    physicsClientId=self.client)

    def hold_arm(self) -> None:
        """Hold the arm where it is (position servo at the current joints, zero velocity)."""
        q, _, _ = self.joint_states()
        self.command_positions(q)
        self.arm_mode = "hold"

    def reset_arm(self, q: FloatArray) -> None:
        """Teleport the arm to ``q`` (rad) at rest, hold it there and refresh the contact."""
        self._check_open()
        for j, v in zip(self.arm_joints, np.asarray(q, dtype=float), strict=True):
            p.resetJointState(self.robot_id, j, float(v), 0.0, physicsClientId=self.client)
        self._changed()
        self.command_positions(np.asarray(q, dtype=float))
        self.arm_mode = "hold"
        self.contact.reset()
        if self.probe_history is not None:
            self.probe_history.clear()  # a teleport: no motion before it to show late
        self._update_contact()

    # --- stepping ------------------------------------------------------------------------
    def _flange(self) -> tuple[FloatArray, _Vec3, _Vec3, _Vec3]:
        """True ``T_B_E`` (cached array: do not modify it) and the flange origin's position,
        linear and angular velocity in B as floats; read from PyBullet once per step."""
        cache = self._flange_cache
        if cache is None or cache[0] != self._state_gen:
            st = p.getLinkState(self.robot_id, self.flange_link, computeLinkVelocity=1,
                                computeForwardKinematics=1, physicsClientId=self.client)
            T = _pose_from_state(st[4], st[5])
            pos, v, w = tuple(st[4]), tuple(st[6]), tuple(st[7])
            if not self._base_at_origin:
                R = self.T_B_W[:3, :3]
                T = self.T_B_W @ T
                pos = tuple(T[:3, 3].tolist())
                v, w = tuple((R @ v).tolist()), tuple((R @ w).tolist())
            cache = (self._state_gen, T, pos, v, w)
            self._flange_cache = cache
        return cache[1], cache[2], cache[3], cache[4]

    def _flange_state(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """True ``T_B_E`` (cached: do not modify it) and the flange origin's linear and
        angular velocity in B."""
        T, _, v, w = self._flange()
        return T, np.array(v), np.array(w)

    def _update_contact(self) -> ContactState:
        T_B_E, (ex, ey, ez), (vx, vy, vz), w = self._flange()
        T_B_U = T_B_E @ self._T_E_U_true
        self._probe_cache = (self._state_gen, T_B_U)
        if self.probe_history is not None:  # for the ultrasound's latency
            self.probe_history.append(self.time_s, T_B_U)
        ux, uy, uz = T_B_U[:3, 3].tolist()
        rx, ry, rz = ux - ex, uy - ey, uz - ez
        wx, wy, wz = w
        v_u = (vx + (wy * rz - wz * ry), vy + (wz * rx - wx * rz), vz + (wx * ry - wy * rx))
        return self.contact.step(T_B_U, v_u, self.dt, angular_velocity_b=w)

    def step(self, n: int = 1) -> ContactState:
        """Advance physics and contact by ``n`` steps of ``time_step_s``; returns the contact
        state at the new pose."""
        self._check_open()
        t0 = time.perf_counter()
        c, robot, link, world_frame = self.client, self.robot_id, self.probe_link, p.WORLD_FRAME
        needle = self.needle_forces
        st = self.contact.state
        for _ in range(n):
            if st.in_contact:
                if self._base_at_origin:
                    force_w, point_w = st.force_b, st.point_b
                else:
                    force_w = self.T_W_B[:3, :3] @ st.force_b
                    point_w = tf.apply(self.T_W_B, st.point_b)
                p.applyExternalForce(robot, link, force_w.tolist(), point_w.tolist(),
                                     world_frame, physicsClientId=c)
            if needle.load is not None:
                self._apply_needle_reaction()
            p.stepSimulation(physicsClientId=c)
            self._steps += 1
            self._state_gen += 1  # self._changed(), inline
            self.time_s = self._steps * self.dt
            st = self._update_contact()
        self._step_wall_s += time.perf_counter() - t0
        return st

    def needle_reaction_b(self) -> tuple[FloatArray, FloatArray] | None:
        """The force (3,) N that the needle's tissue forces put on the probe through the
        guide, and its point (3,) m (the guide pivot), both in B, now; None without a load
        (needle out, or ``needle_forces.enabled`` false)."""
        pf = self.needle_forces.probe_force_u(self.time_s)
        if pf is None:
            return None
        f_u, p_u = pf
        cache = self._probe_cache  # the contact's T_B_U of this step, else the same product
        T = (cache[1] if cache is not None and cache[0] == self._state_gen
             else self._flange()[0] @ self._T_E_U_true)
        return T[:3, :3] @ f_u, T[:3, :3] @ p_u + T[:3, 3]

    def _apply_needle_reaction(self) -> None:
        """Apply the needle's reaction to the probe link for the next step, and refresh the
        tissue loads every 50 steps while the cutting force relaxes."""
        reaction = self.needle_reaction_b()
        if reaction is not None:
            f, pt = reaction
            if not self._base_at_origin:
                f = self.T_W_B[:3, :3] @ f
                pt = tf.apply(self.T_W_B, pt)
            p.applyExternalForce(self.robot_id, self.probe_link, f.tolist(), pt.tolist(),
                                 p.WORLD_FRAME, physicsClientId=self.client)
        if self._steps - self._needle_push_step >= 50:
            self._push_tissue_loads()

    def _push_tissue_loads(self) -> None:
        """Give the contact model the needle's current loads on the tissue (B)."""
        self._needle_push_step = self._steps
        cfg = self.needle_forces.config
        pts_u, f_u = self.needle_forces.tissue_loads(self.time_s)
        T = self.probe_pose_true()
        self.contact.set_needle_loads(
            pts_u @ T[:3, :3].T + T[:3, 3], f_u @ T[:3, :3].T,
            shear_modulus_pa=cfg.tissue_shear_modulus_pa,
            poisson_ratio=cfg.tissue_poisson_ratio, radius_m=cfg.load_core_radius_m)

    def _update_needle_load(self) -> None:
        """Recompute the needle's forces after the guide moved it (tissue classes along the
        straight needle at 0.5 mm, in the tissue as the probe has compressed it)."""
        model = self.needle_forces
        if not model.config.enabled:
            return
        _, depth = self.needle.state()
        pivot_u, d_u = self.needle.straight_u()
        T = self.probe_pose_true()
        s = np.linspace(0.0, self.tool.needle_guide.max_depth_m, 201)
        pts = tf.apply(T, pivot_u) + np.outer(s, T[:3, :3] @ d_u)
        ref = pts - self.contact.compression_displacement(pts)
        labels = np.asarray(self.phantom.tissue(ref).label, dtype=np.int64)
        model.update(depth, self.time_s, s, labels, pivot_u, d_u)
        self._push_tissue_loads()

    def advance(self, duration_s: float) -> None:
        """Let ``duration_s`` of simulated time pass while no arm controller runs (a blocking
        needle motion, a pause): an arm under torque control is held where it is first."""
        if self.arm_mode == "torque":
            self.hold_arm()
        self.step(max(1, round(duration_s / self.dt)))

    # --- truth ---------------------------------------------------------------------------
    def flange_pose_true(self) -> FloatArray:
        """True ``T_B_E`` (4, 4) from PyBullet (a fresh array)."""
        return self._flange()[0].copy()

    def probe_pose_true(self) -> FloatArray:
        """True ``T_B_U = T_B_E · tool_true.T_E_U`` (4, 4)."""
        return self._flange()[0] @ self.tool_true.T_E_U.matrix

    def camera_pose_true(self) -> FloatArray:
        """True ``T_B_C = T_B_E · tool_true.T_E_C`` (4, 4)."""
        return self._flange()[0] @ self.tool_true.T_E_C.matrix

    def contact_state(self) -> ContactState:
        """The contact at the current pose (updated every step)."""
        return self.contact.state

    def lesions_truth(self) -> list[TrueLesion]:
        """True lesion centres and radii in the undeformed tissue, B."""
        return list(self.phantom.lesions)

    def lesions_now(self) -> list[TrueLesion]:
        """True lesion centres where the probe's compression has moved them now, B."""
        les = self.phantom.lesions
        if not les:
            return []
        moved = self.contact.deformed(np.array([x.center for x in les]))
        return [x.model_copy(update={"center": m}) for x, m in zip(les, moved, strict=True)]

    def atlas(self) -> Atlas:
        """The generic CT atlas that comes with the simulated patient."""
        return self.phantom.atlas()

    def organ_truth(self, organ: str) -> SurfaceMesh | None:
        """The true liver surface in B (evaluation only); None for other organs."""
        return self.phantom.liver_mesh_b() if organ == "liver" else None

    # --- needle (the physics is in :mod:`~autobiopsy.hardware.sim.needle_physics`) ------
    def set_needle(self, angle_rad: float, depth_m: float) -> None:
        """Move the guide joints to ``angle_rad`` (rad) and ``depth_m`` (m, insertion along the
        guide). Each insertion (depth leaving 0) draws a new in-plane angle error
        (``errors.needle.angle_sd_rad``); the out-of-plane tilt is fixed per run. Raises
        :class:`~autobiopsy.errors.NeedleError` for a depth outside the guide's travel."""
        self._check_open()
        self.needle.set(angle_rad, depth_m)
        self._update_needle_load()
        c = self.client
        for j, v in ((self.guide_joint, angle_rad), (self.insertion_joint, depth_m)):
            p.resetJointState(self.robot_id, j, float(v), 0.0, physicsClientId=c)
            p.setJointMotorControl2(self.robot_id, j, p.POSITION_CONTROL,
                                    targetPosition=float(v), force=50.0, physicsClientId=c)

    def needle_state(self) -> tuple[float, float]:
        """Commanded (angle rad, depth m) of the guide joints."""
        return self.needle.state()

    def _in_tissue(self, points_b: FloatArray) -> NDArray[np.bool_]:
        """Which points (N, 3) of the tissue as it is now (deformed by the probe) are in it."""
        ref = points_b - self.contact.displacement(points_b)
        return self.phantom.tissue(ref).label != AIR

    def needle_curve(self, samples: int = 25) -> FloatArray | None:
        """Points (samples, 3) along the true needle from the guide pivot to the tip (B), or
        None when it is not inserted."""
        if not self.needle.inserted:
            return None
        return self.needle.geometry(self.probe_pose_true(), self._in_tissue, samples).curve

    def needle_polyline(self, samples: int = 25) -> FloatArray | None:
        """The part of the true (bent) needle that is in tissue, as a polyline (K, 3) in B
        from the skin entry to the tip — what the ultrasound image shows; None when the
        needle is retracted or has not reached the skin."""
        if not self.needle.inserted:
            return None
        g = self.needle.geometry(self.probe_pose_true(), self._in_tissue, samples)
        if g.depth_in_tissue_m <= 0.0:
            return None
        _, depth = self.needle.state()
        s_entry = depth - g.depth_in_tissue_m
        ss = np.linspace(0.0, depth, samples)
        entry = g.pivot + s_entry * g.direction
        return np.vstack([entry[None, :], g.curve[ss > s_entry]])

    def needle_truth(self) -> NeedleTruth | None:
        """The real needle (see :meth:`NeedlePhysics.truth`): base where it enters the skin,
        unit chord axis, deflected tip, in the tissue's current (deformed) state; None when
        retracted."""
        return self.needle.truth(self.probe_pose_true(), self._in_tissue)

    # --- bookkeeping ---------------------------------------------------------------------
    def stats(self) -> dict[str, float]:
        """Simulated time, wall time spent stepping, and their ratio (real-time factor)."""
        wall = self._step_wall_s
        return {"sim_time_s": self.time_s, "step_wall_s": wall, "steps": float(self._steps),
                "real_time_factor": self.time_s / wall if wall > 0 else 0.0}

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._closed

    def close(self) -> None:
        """Disconnect the physics client. Idempotent."""
        if not self._closed:
            self._closed = True
            with contextlib.suppress(p.error):  # already gone (GUI window closed)
                p.disconnect(self.client)

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def _clean(T: FloatArray) -> FloatArray:
    out = np.array(T, dtype=float)
    out[:3, :3] = tf.orthonormalize(out[:3, :3])
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out


def world_from_context(context: BuildContext, what: str) -> SimWorld:
    """The shared :class:`SimWorld` of ``context`` or a :class:`ConfigError` saying how to
    get one."""
    world = context.world
    if world is None:
        raise ConfigError([f"{what}: simulated devices need `world: {{plugin: pybullet}}` in "
                           "the profile"])
    if not isinstance(world, SimWorld):
        raise ConfigError([f"{what}: needs the pybullet world, got {type(world).__name__}"])
    return world
