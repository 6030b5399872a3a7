"""The simulated arm: control modes, state, safety checks, plugin wiring."""

from __future__ import annotations

import re

import numpy as np
import pytest
from pydantic import ValidationError

from autobiopsy import transforms as tf
from autobiopsy.components import Registry
from autobiopsy.context import BuildContext
from autobiopsy.devices import ArmState, Capability
from autobiopsy.errors import (
    ConfigError,
    DeviceDisconnected,
    JointLimitExceeded,
    WorkspaceViolation,
)
from autobiopsy.hardware.sim import plugin
from autobiopsy.hardware.sim.arm import SimArm, SimArmConfig, make_arm
from autobiopsy.hardware.sim.world import SimWorld, WorldConfig
from autobiopsy.kinematics import RobotModel
from autobiopsy.model import Pose


@pytest.fixture
def world():
    w = SimWorld(WorldConfig(errors="perfect"), seed=0)
    yield w
    w.close()


def _arm(world: SimWorld, **params) -> SimArm:
    arm = make_arm(SimArmConfig(**params), BuildContext(seed=0, slot="arm", world=world))
    arm.connect()
    return arm


def test_fk_matches_true_probe_pose_with_perfect_calibration(world: SimWorld) -> None:
    arm = _arm(world)
    model = RobotModel(arm.description)
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = arm.description.home_q + rng.normal(0, 0.1, 7)
        world.reset_arm(q)
        st = arm.state()
        assert np.allclose(st.q, q, atol=1e-9)
        assert np.allclose(arm.probe_pose(st).matrix, world.probe_pose_true(), atol=1e-9)
        assert np.allclose(model.fk(q, arm.tool.T_E_U), world.probe_pose_true(), atol=1e-6)


def test_calibration_error_separates_belief_from_truth() -> None:
    w = SimWorld(WorldConfig(errors="default"), seed=4)
    try:
        arm = _arm(w)
        err = np.linalg.norm(arm.probe_pose().translation - w.probe_pose_true()[:3, 3])
        assert 1e-5 < err < 0.01
    finally:
        w.close()


def test_position_servo_tracks_and_reports_contact(world: SimWorld) -> None:
    arm = _arm(world)
    model = RobotModel(arm.description)
    xy = np.array([0.50, 0.08])
    h, n = world.phantom.skin_height_and_normal(xy[None])
    z = -n[0]
    above = tf.make(tf.look_rotation(z), np.array([*xy, h[0]]) - 0.01 * z)
    inside = tf.make(tf.look_rotation(z), np.array([*xy, h[0]]) + 0.005 * z / n[0, 2])
    q_above = model.ik(above, q0=arm.description.home_q, tool=arm.tool.T_E_U)
    q_in = model.ik(inside, q0=q_above, tool=arm.tool.T_E_U)
    world.reset_arm(q_above)
    st = arm.servo_joint_positions(q_above)
    assert st.in_contact is False and np.allclose(st.wrench, 0.0)
    for k in range(1, 501):
        st = arm.servo_joint_positions(q_above + (q_in - q_above) * min(1.0, k / 400))
    assert np.allclose(st.q, q_in, atol=2e-4)
    assert st.in_contact is True
    force = st.wrench[:3]
    assert force @ n[0] == pytest.approx(1200 * world.contact_state().mean_indentation_m,
                                        rel=0.05)
    assert 3.0 < np.linalg.norm(force) < 9.0
    assert st.time_s == pytest.approx(0.501)
    stats = arm.stats()
    assert stats["position_steps"] == 501 and stats["real_time_factor"] > 0
    assert stats["max_contact_force_n"] > 3.0


def test_torque_mode_needs_gravity_from_the_controller(world: SimWorld) -> None:
    arm = _arm(world)
    model = RobotModel(arm.description)
    q0 = arm.state().q
    for _ in range(200):
        st = arm.servo_joint_torques(model.gravity(arm.state().q) - 1.0 * arm.state().dq)
    assert np.abs(st.q - q0).max() < 1e-3  # compensated: it stays
    assert np.allclose(st.tau, model.gravity(st.q) - 1.0 * st.dq, atol=0.5)
    world.reset_arm(q0)
    with pytest.raises(JointLimitExceeded):
        for _ in range(2000):
            arm.servo_joint_torques(np.zeros(7))  # it falls until it hits a limit
    assert world.arm_mode == "hold"  # and was stopped


def test_gravity_compensation_option(world: SimWorld) -> None:
    arm = _arm(world, gravity_compensation=True)
    q0 = arm.state().q
    for _ in range(200):
        st = arm.servo_joint_torques(-1.0 * arm.state().dq)
    assert np.abs(st.q - q0).max() < 2e-3


def test_joint_limit_violations_raise_and_stop(world: SimWorld) -> None:
    arm = _arm(world)
    q = arm.state().q
    bad = q.copy()
    bad[3] = -2.2  # beyond -120 deg
    with pytest.raises(JointLimitExceeded):
        arm.servo_joint_positions(bad)
    assert world.arm_mode == "hold"
    with pytest.raises(JointLimitExceeded):
        arm.servo_joint_torques(np.array([0, 0, 0, 0, 0, 50.0, 0]))  # 40 N·m limit
    with pytest.raises(JointLimitExceeded):
        arm.servo_joint_positions(np.zeros(6))
    # a torque that spins joint 7 up past its velocity limit
    with pytest.raises(JointLimitExceeded, match="velocity"):
        for _ in range(3000):
            arm.servo_joint_torques(np.array([0, 0, 0, 0, 0, 0, 39.0]))
    assert np.abs(arm.state().q - arm.state().q).max() == 0


def test_workspace_violation(world: SimWorld) -> None:
    arm = _arm(world, workspace_lower_m=(-0.9, -0.9, 0.39))
    q = arm.state().q.copy()
    q[1] += 0.05  # lean forward and down
    with pytest.raises(WorkspaceViolation):
        for _ in range(500):
            arm.servo_joint_positions(q)
    assert world.arm_mode == "hold"


def test_lifecycle_and_capabilities(world: SimWorld) -> None:
    arm = make_arm(SimArmConfig(), BuildContext(seed=0, slot="arm", world=world))
    assert arm.has(Capability.JOINT_TORQUE) and arm.has(Capability.FORCE_SENSING)
    assert not arm.has(Capability.GUI) and not arm.has(Capability.NATIVE_IMPEDANCE)
    with pytest.raises(DeviceDisconnected):
        arm.state()
    arm.stop()  # safe when disconnected
    with arm:
        assert arm.control_period_s == pytest.approx(1e-3)
        assert arm.description.joint_names[0] == "iiwa_joint_1"
    world.close()
    arm.stop()  # safe after the world closed


def test_plugin_registration_and_missing_world() -> None:
    reg = Registry(plugins=[plugin], autoload=False)
    assert "pybullet" in reg.names("world") and "pybullet" in reg.names("arm")
    assert "pybullet" in reg.names("needle_driver")
    with pytest.raises(ConfigError, match=re.escape("world: {plugin: pybullet}")):
        reg.create("arm", "pybullet", BuildContext(seed=1, slot="arm"))
    world = reg.create("world", "pybullet", BuildContext(seed=5, slot="world"),
                       errors="perfect")
    try:
        assert isinstance(world, SimWorld) and world.seed == 5
        arm = reg.create("arm", "pybullet", BuildContext(seed=5, slot="arm", world=world))
        needle = reg.create("needle_driver", "pybullet",
                            BuildContext(seed=5, slot="needle_driver", world=world))
        assert not arm.connected and not needle.connected  # factories only build
    finally:
        world.close()


def test_conformance_kit(world: SimWorld) -> None:
    from autobiopsy.testing import check_component

    reg = Registry(plugins=[plugin], autoload=False)
    for kind in ("arm", "needle_driver"):
        check_component(kind, "pybullet", registry=reg,
                        context=BuildContext(seed=0, world=world))


def test_position_servo_is_speed_limited(world: SimWorld) -> None:
    arm = _arm(world)
    q = arm.state().q.copy()
    target = q.copy()
    target[0] += 0.5  # a jump: the drives take it at their top speed
    speeds = []
    for _ in range(400):
        st = arm.servo_joint_positions(target)
        speeds.append(abs(st.dq[0]))
    assert max(speeds) <= arm.description.dq_max[0]
    assert max(speeds) > 0.8 * arm.description.dq_max[0]
    assert st.q[0] == pytest.approx(target[0], abs=1e-3)


def test_servo_record_is_the_validated_record(world: SimWorld) -> None:
    """The servo's state skips pydantic's validation (``model_construct``) only when it may:
    the record equals the validated one, its arrays are read-only and not the next step's, and
    a non-finite sample goes through the validation and is refused as before."""
    arm = _arm(world)
    st = arm.servo_joint_positions(arm.description.home_q)
    ref = arm.state()  # the public state() validates
    assert type(st) is ArmState and type(st.flange_pose) is Pose
    assert st.model_dump_json() == ref.model_dump_json() and repr(st) == repr(ref)
    assert st.model_fields_set == ref.model_fields_set
    for a in (st.q, st.dq, st.tau, st.wrench, st.flange_pose.matrix):
        assert not a.flags.writeable
    assert not np.shares_memory(st.q, arm.servo_joint_positions(arm.description.home_q).q)
    sample = arm._sample()
    assert sample._trusted()  # the fast path is the one taken
    sample.dq = sample.dq.copy()  # (this step's arrays are read-only now)
    sample.dq[3] = np.nan
    assert not sample._trusted()
    with pytest.raises(ValidationError, match="NaN"):
        sample.record()
