"""pinocchio (RobotModel) against PyBullet on the simulated rig's URDF: forward kinematics,
Jacobians and gravity torques at random configurations; IK round trips."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from autobiopsy import transforms as tf
from autobiopsy.errors import ConfigError, TargetUnreachable
from autobiopsy.hardware.sim import robot_urdf
from autobiopsy.kinematics import RobotModel, tool_offset


@pytest.fixture(scope="module")
def rig():
    tool = robot_urdf.sim_tool()
    path = robot_urdf.write_urdf(tool)
    desc = robot_urdf.description(tool, path)
    model = RobotModel(desc)
    cid = pb.connect(pb.DIRECT)
    pb.setGravity(0, 0, -9.81, physicsClientId=cid)
    body = pb.loadURDF(str(path), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
                       physicsClientId=cid)
    joints = {}
    links = {}
    movable = []
    for j in range(pb.getNumJoints(body, physicsClientId=cid)):
        info = pb.getJointInfo(body, j, physicsClientId=cid)
        joints[info[1].decode()] = j
        links[info[12].decode()] = j
        if info[2] != pb.JOINT_FIXED:
            movable.append(j)
    yield {"tool": tool, "desc": desc, "model": model, "cid": cid, "body": body,
           "joints": joints, "links": links, "movable": movable}
    pb.disconnect(cid)


def _random_q(desc, rng):
    return rng.uniform(0.9 * desc.q_min, 0.9 * desc.q_max)


def _set(rig, q):
    cid, body = rig["cid"], rig["body"]
    for name, value in zip(rig["desc"].joint_names, q, strict=True):
        pb.resetJointState(body, rig["joints"][name], float(value), physicsClientId=cid)
    return [pb.getJointState(body, j, physicsClientId=cid)[0] for j in rig["movable"]]


def _link_pose(rig, link):
    st = pb.getLinkState(rig["body"], rig["links"][link], computeForwardKinematics=True,
                         physicsClientId=rig["cid"])
    R = np.array(pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)
    return tf.make(R, st[4]), st


def test_reduced_model_has_the_arm_joints_only(rig):
    model = rig["model"]
    assert model.n == 7
    assert list(model.model.names[1:]) == robot_urdf.ARM_JOINTS


def test_fk_matches_pybullet(rig):
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = _random_q(rig["desc"], rng)
        _set(rig, q)
        T_pb, _ = _link_pose(rig, robot_urdf.FLANGE_LINK)
        T_pin = rig["model"].fk(q)
        assert np.allclose(T_pin, T_pb, atol=1e-6)
        # The tool offset lands on the URDF's probe frame.
        T_u_pb, _ = _link_pose(rig, robot_urdf.PROBE_LINK)
        assert np.allclose(rig["model"].fk(q, rig["tool"].T_E_U), T_u_pb, atol=1e-6)


def test_jacobian_matches_pybullet(rig):
    rng = np.random.default_rng(2)
    cols = [rig["movable"].index(rig["joints"][n]) for n in rig["desc"].joint_names]
    zeros = [0.0] * len(rig["movable"])
    for _ in range(20):
        q = _random_q(rig["desc"], rng)
        q_all = _set(rig, q)
        for link, offset in ((robot_urdf.FLANGE_LINK, None),
                             (robot_urdf.PROBE_LINK, rig["tool"].T_E_U)):
            T_link, st = _link_pose(rig, link)
            # PyBullet's local position is relative to the link's centre of mass frame.
            T_com = tf.make(np.array(pb.getMatrixFromQuaternion(st[3])).reshape(3, 3), st[2])
            local = tf.inverse(T_com)[:3, 3]
            lin, ang = pb.calculateJacobian(rig["body"], rig["links"][link], local.tolist(),
                                            q_all, zeros, zeros, physicsClientId=rig["cid"])
            J_pb = np.vstack([np.array(lin)[:, cols], np.array(ang)[:, cols]])
            J_pin = rig["model"].jacobian(q, offset)
            assert np.allclose(J_pin, J_pb, atol=1e-6), link
            assert np.allclose(T_link, rig["model"].fk(q, offset), atol=1e-6)


def test_gravity_matches_pybullet(rig):
    rng = np.random.default_rng(3)
    idx = [rig["movable"].index(rig["joints"][n]) for n in rig["desc"].joint_names]
    zeros = [0.0] * len(rig["movable"])
    model = rig["model"]
    for _ in range(20):
        q = _random_q(rig["desc"], rng)
        q_all = _set(rig, q)
        g_pb = np.array(pb.calculateInverseDynamics(rig["body"], q_all, zeros, zeros,
                                                    physicsClientId=rig["cid"]))[idx]
        g = model.gravity(q)
        assert np.allclose(g, g_pb, atol=1e-6, rtol=1e-6)
        assert np.abs(g).max() > 1.0  # the arm does weigh something
        # At rest the nonlinear effects are gravity alone.
        assert np.allclose(model.nle(q, np.zeros(7)), g, atol=1e-9)


def test_mass_matrix_and_update(rig):
    model = rig["model"]
    rng = np.random.default_rng(4)
    q = _random_q(rig["desc"], rng)
    dq = rng.normal(0, 0.5, 7)
    M = model.mass(q)
    assert np.allclose(M, M.T)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    terms = model.update(q, dq, rig["tool"].T_E_U)
    assert np.allclose(terms.mass, M)
    assert np.allclose(terms.nle, model.nle(q, dq))
    assert np.allclose(terms.jacobian, model.jacobian(q, rig["tool"].T_E_U))
    assert np.allclose(terms.pose, model.fk(q, rig["tool"].T_E_U))
    # Kinetic energy ½ q̇ᵀ M q̇ is positive; Coriolis terms show up with velocity.
    assert not np.allclose(terms.nle, model.gravity(q))


def test_jacobian_matches_finite_differences(rig):
    model = rig["model"]
    off = tool_offset(rig["tool"].T_E_U)
    q = np.array([0.3, 0.5, -0.2, -1.2, 0.4, 0.9, 0.1])
    J = model.jacobian(q, off)
    eps = 1e-7
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = eps
        T1, T0 = model.fk(q + dq, off), model.fk(q - dq, off)
        assert np.allclose((T1[:3, 3] - T0[:3, 3]) / (2 * eps), J[:3, i], atol=1e-6)
        w = tf.axis_angle(T1[:3, :3] @ T0[:3, :3].T) / (2 * eps)
        assert np.allclose(w, J[3:, i], atol=1e-6)


def test_ik_round_trip(rig):
    model, desc = rig["model"], rig["desc"]
    off = rig["tool"].T_E_U
    rng = np.random.default_rng(5)
    for _ in range(10):
        q_true = rng.uniform(0.6 * desc.q_min, 0.6 * desc.q_max)
        target = model.fk(q_true, off)
        q0 = np.clip(q_true + rng.normal(0, 0.3, 7), desc.q_min, desc.q_max)
        q = model.ik(target, q0, off)
        assert model.within_limits(q)
        T = model.fk(q, off)
        assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 1e-5
        assert np.linalg.norm(tf.rotation_error(T[:3, :3], target[:3, :3])) < 1e-4


def test_ik_home_probe_pose_keeps_q7_off_its_limit(rig):
    model, desc = rig["model"], rig["desc"]
    off = rig["tool"].T_E_U
    # Probe pointing down, oriented as the paper's scan poses (x_U = z_U × y_B = +x_B).
    target = tf.make(np.diag([1.0, -1.0, -1.0]), [0.55, 0.05, 0.30])
    q = model.ik(target, desc.home_q, off)
    assert abs(q[6]) < 0.5 * desc.q_max[6]
    assert np.allclose(model.fk(q, off), target, atol=1e-5)


def test_ik_unreachable_raises(rig):
    target = tf.make(np.eye(3), [2.0, 0.0, 0.5])  # 2 m away: out of reach
    with pytest.raises(TargetUnreachable):
        rig["model"].ik(target, rig["desc"].home_q, rig["tool"].T_E_U)


def test_unknown_joint_is_a_config_error(rig):
    desc = rig["desc"].model_copy(update={"joint_names": [*robot_urdf.ARM_JOINTS[:6], "nope"]})
    with pytest.raises(ConfigError):
        RobotModel(desc)
