"""The 1 kHz fast paths of the simulated rig give the same answers as the plain formulas:
the skin lookup, the contact penalty, the per-step caches of the world and the arm."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.devices import ArmState
from autobiopsy.hardware.sim.arm import SimArm, SimArmConfig
from autobiopsy.hardware.sim.bullet import pybullet as p
from autobiopsy.hardware.sim.contact import ContactConfig, TissueContact
from autobiopsy.hardware.sim.error_model import ErrorModel
from autobiopsy.hardware.sim.phantom import Phantom, PhantomConfig, SkinLookup
from autobiopsy.hardware.sim.world import SimWorld, WorldConfig
from autobiopsy.kinematics import RobotModel


def _reference_skin(look: SkinLookup, ph: Phantom, xy: np.ndarray) -> np.ndarray:
    """``[m_x, m_y, z]`` at base positions ``xy`` the plain way: bilinear interpolation of the
    node table in the mannequin frame (``scipy.ndimage.map_coordinates``, 0 off the grid),
    then the gradient rotated into B."""
    a, b = ph.placement.to_ab(xy)
    coords = np.stack([(b - look.b0) / look.d, (a - look.a0) / look.d])
    g = [ndimage.map_coordinates(look.nodes[:, i].reshape(look.nb, look.na), coords, order=1,
                                 mode="constant", cval=0.0) for i in range(3)]
    grad_b = np.column_stack([g[1], g[2]]) @ ph.placement.R2.T
    return np.column_stack([-grad_b, g[0] + ph.config.table_height_m])


@pytest.mark.parametrize(("yaw", "table"), [(0.0, 0.0), (0.5, 0.1)])
def test_skin_lookup_is_the_bilinear_interpolation_of_the_grid(yaw: float, table: float) -> None:
    ph = Phantom(PhantomConfig(yaw_rad=yaw, table_height_m=table), seed=3)
    look = ph.skin_lookup
    rng = np.random.default_rng(0)
    # over the body, at its sides and off the grid (the table)
    xy = np.vstack([rng.uniform([-0.1, -0.7], [1.2, 0.7], (600, 2)),
                    rng.uniform(0.3, 0.8, (3000, 2))])
    ref = _reference_skin(look, ph, xy)
    v = look.at(xy)
    assert np.abs(v[:, 2] - ref[:, 2]).max() < 1e-12
    assert np.abs(v[:, :2] - ref[:, :2]).max() < 1e-9  # slopes: up to ~40 on the side walls
    assert np.abs(look.height(xy) - ref[:, 2]).max() < 1e-12  # the height-only gathers
    a, b = ph.placement.to_ab(xy)
    assert np.abs(look.height_above_table_m(a, b) + table - ref[:, 2]).max() < 1e-12
    z, n = ph.skin_height_and_normal(xy)
    assert np.array_equal(z, v[:, 2]) and np.array_equal(ph.skin_height(xy), look.height(xy))
    assert np.any(z > table + 0.15) and np.any(z == table)  # both body and table were hit
    off = z == table
    assert np.allclose(n[off], (0.0, 0.0, 1.0))


def test_skin_lookup_masks_points_off_a_grid_whose_border_is_not_the_table() -> None:
    na, nb, d = 4, 3, 0.01
    A, B = np.meshgrid(np.arange(na) * d, np.arange(nb) * d, indexing="xy")
    h = 0.05 + A.ravel() + 2 * B.ravel()  # a plane: bilinear interpolation is exact
    table = np.column_stack([h, np.ones(h.size), 2 * np.ones(h.size)])
    look = SkinLookup(0.0, 0.0, d, na, nb, table, np.eye(2), np.zeros(2), table_height_m=0.2)
    inside = np.array([[0.005, 0.004], [0.029, 0.019], [0.0, 0.0]])
    v = look.at(inside)
    assert np.allclose(v[:, 2], 0.2 + 0.05 + inside[:, 0] + 2 * inside[:, 1])
    assert np.allclose(v[:, :2], (-1.0, -2.0))  # the unnormalised normal (−∂z/∂x, −∂z/∂y)
    outside = look.at(np.array([[-0.001, 0.01], [0.01, 0.05]]))
    assert np.allclose(outside, (0.0, 0.0, 0.2))


def test_contact_off_and_across_the_skin_grid_is_the_penalty_of_the_docstring() -> None:
    """The compiled contact (hardware/sim/contact_kernel.py) where face samples leave the
    skin grid (a probe lowered onto the table at the grid's corner and edges, the mannequin
    turned): the same force as the reference as for a probe on the body."""
    ph = Phantom(PhantomConfig(yaw_rad=0.5), seed=3)
    look = ph.skin_lookup
    cfg = ContactConfig()
    tc = TissueContact(ph, config=cfg, errors=ErrorModel(force_noise_sd_n=0.0))
    rng = np.random.default_rng(5)
    corner = np.array([look.a0, look.b0])
    R2 = np.array([[np.cos(0.5), -np.sin(0.5)], [np.sin(0.5), np.cos(0.5)]])
    far = np.array([look.a0 + (look.na - 1) * look.d, look.b0 + (look.nb - 1) * look.d])
    crossed = 0
    for k in range(40):
        ab = np.array([corner[0] if k % 2 else far[0], rng.uniform(corner[1], far[1])])
        c = R2 @ ab + np.asarray(ph.config.center_xy_m) + rng.uniform(-0.01, 0.01, 2)
        h, n = ph.skin_height_and_normal(c[None])
        T = tf.make(tf.look_rotation(-n[0]) @ tf.rotz(rng.uniform(-np.pi, np.pi))[:3, :3],
                    [c[0], c[1], h[0] - 0.002])
        v, w = rng.normal(0, 0.03, 3), rng.normal(0, 0.5, 3)
        st = tc.step(T, v, 1e-3, angular_velocity_b=w)
        force, _, mean_delta, centre, touching = _reference_contact(
            ph, cfg, tc.probe.footprint_m, T, v, w)
        assert st.indentation_m == pytest.approx(centre, abs=1e-12)
        assert st.contact_fraction == pytest.approx(touching / 27)
        assert np.allclose(st.force_b, force, atol=1e-10)
        assert st.mean_indentation_m == pytest.approx(mean_delta, abs=1e-12)
        F = look.features(tf.apply(T, tc._samples_u)[:, :2])
        crossed += bool(((F[:, 1] < 0) | (F[:, 1] > look.na - 1)
                         | (F[:, 2] < 0) | (F[:, 2] > look.nb - 1)).any())
    assert crossed > 10


def test_skin_grid_follows_the_analytic_surface() -> None:
    ph = Phantom(PhantomConfig(yaw_rad=0.4), seed=5)
    body = ph._body
    lo, hi = body.extent
    ab = np.random.default_rng(1).uniform([-0.12, lo + 0.045], [0.12, hi - 0.045], (20000, 2))
    h, ha, hb = body.height(ab[:, 0], ab[:, 1])
    R2 = ph.placement.R2
    z, n = ph.skin_height_and_normal(ab @ R2.T + ph.placement.c2)
    exact = np.column_stack([-ha, -hb, np.ones(len(h))])
    exact[:, :2] = exact[:, :2] @ R2.T
    exact /= np.linalg.norm(exact, axis=1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", n, exact), -1.0, 1.0)))
    err = np.abs(z - ph.config.table_height_m - h)
    navel = np.linalg.norm(ab - ph.config.landmarks_m["navel"], axis=1) < 0.012
    assert err[~navel].max() < 5e-5 and angle[~navel].max() < 0.3  # the abdomen: < 0.05 mm
    assert err[navel].max() < 1e-4 and angle[navel].max() < 1.0  # the 6 mm navel dimple


def _reference_contact(ph: Phantom, cfg: ContactConfig, footprint: float, T: np.ndarray,
                       v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, float,
                                                              float, int]:
    """The module docstring's penalty, one sample at a time: (force, point, mean
    indentation, centre indentation, touching samples)."""
    n_s = cfg.lateral_samples * cfg.elevation_samples
    k, d = cfg.stiffness_n_per_m / n_s, cfg.damping_n_s_per_m / n_s
    lat = np.linspace(-footprint / 2, footprint / 2, cfg.lateral_samples)
    ele = np.linspace(-cfg.face_elevation_m / 2, cfg.face_elevation_m / 2,
                      cfg.elevation_samples)
    force, moment, total, dsum, touching = np.zeros(3), np.zeros(3), 0.0, 0.0, 0
    for e in ele:
        for s in lat:
            pt = T[:3, :3] @ np.array([s, e, 0.0]) + T[:3, 3]
            h, n = ph.skin_height_and_normal(pt[None, :2])
            delta = (h[0] - pt[2]) * n[0, 2]
            if delta <= 0:
                continue
            vel = v + np.cross(w, pt - T[:3, 3])
            f = max(0.0, k * delta - d * float(vel @ n[0]))
            force += f * n[0]
            moment += f * pt
            total += f
            dsum += delta
            touching += 1
    if cfg.friction_coefficient > 0 and total > 0:
        fn = np.linalg.norm(force)
        u = force / fn
        vt = v - (v @ u) * u
        force = force - cfg.friction_coefficient * fn * vt / np.sqrt(
            vt @ vt + cfg.friction_velocity_m_s**2)
    h, n = ph.skin_height_and_normal(T[None, :2, 3])
    point = moment / total if total > 0 else np.full(3, np.nan)
    return force, point, dsum / n_s, float((h[0] - T[2, 3]) * n[0, 2]), touching


def test_contact_step_is_the_penalty_of_the_docstring() -> None:
    ph = Phantom(PhantomConfig(), seed=4)
    cfg = ContactConfig()
    tc = TissueContact(ph, config=cfg, errors=ErrorModel(force_noise_sd_n=0.0))
    rng = np.random.default_rng(2)
    seen_partial = seen_free = 0
    for _ in range(60):
        c = np.array(ph.config.center_xy_m) + rng.uniform(-0.1, 0.1, 2)
        h, n = ph.skin_height_and_normal(c[None])
        R = tf.look_rotation(-n[0]) @ tf.rotz(rng.uniform(-np.pi, np.pi))[:3, :3]
        tilt = rng.normal(size=3)
        R = tf.from_axis_angle(tilt, rng.uniform(0.0, 0.35))[:3, :3] @ R
        T = tf.make(R, [c[0], c[1], h[0] + rng.uniform(-0.012, 0.004)])
        v, w = rng.normal(0, 0.03, 3), rng.normal(0, 0.5, 3)
        as_floats = tc.step(T, tuple(v.tolist()), 1e-3, angular_velocity_b=tuple(w.tolist()))
        st = tc.step(T, v, 1e-3, angular_velocity_b=w)
        assert as_floats.force_b.tobytes() == st.force_b.tobytes()  # tuples: the same state
        force, point, mean_delta, centre, touching = _reference_contact(
            ph, cfg, tc.probe.footprint_m, T, v, w)
        assert st.indentation_m == pytest.approx(centre, abs=1e-12)
        assert st.contact_fraction == pytest.approx(touching / 27)
        assert st.in_contact == (touching > 0)
        assert np.allclose(st.force_b, force, atol=1e-10)
        assert st.mean_indentation_m == pytest.approx(mean_delta, abs=1e-12)
        assert np.array_equal(st.measured_force_b, st.force_b)  # no sensor noise here
        if touching and np.linalg.norm(force) > 1e-6:
            assert np.allclose(st.point_b, point, atol=1e-9)
        seen_partial += 0 < touching < 27
        seen_free += touching == 0
    assert seen_partial > 3 and seen_free > 3


@pytest.fixture
def rig():
    world = SimWorld(WorldConfig(), seed=1)
    arm = SimArm(SimArmConfig(), BuildContext(seed=1, world=world).for_slot("arm"))
    arm.connect()
    yield world, arm
    arm.close()
    world.close()


def _link_pose(world: SimWorld) -> np.ndarray:
    st = p.getLinkState(world.robot_id, world.flange_link, computeForwardKinematics=True,
                        physicsClientId=world.client)
    return tf.make(np.array(p.getMatrixFromQuaternion(st[5])).reshape(3, 3), st[4])


def test_world_reads_the_robot_once_per_step_but_never_stale(rig) -> None:
    world, _ = rig
    q0, _, _ = world.joint_states()
    T0 = world.flange_pose_true()
    T0[:3, 3] += 1.0  # callers get their own arrays
    assert np.allclose(world.flange_pose_true(), _link_pose(world), atol=1e-9)
    q, _, _ = world.joint_states()
    q[0] += 1.0
    assert np.array_equal(world.joint_states()[0], q0)
    q1 = q0 + 0.05
    world.reset_arm(q1)  # a teleport is seen at once
    assert np.allclose(world.joint_states()[0], q1)
    assert np.allclose(world.flange_pose_true(), _link_pose(world), atol=1e-9)
    world.release_arm()
    for _ in range(20):  # falling under gravity: every step is read afresh
        world.command_torques(np.zeros(7))
        world.step()
        st = p.getJointStates(world.robot_id, world.arm_joints, physicsClientId=world.client)
        assert np.array_equal(world.joint_states()[1], [s[1] for s in st])
        assert np.allclose(world.flange_pose_true(), _link_pose(world), atol=1e-9)
    assert np.allclose(world.probe_pose_true(),
                       _link_pose(world) @ world.tool_true.T_E_U.matrix, atol=1e-9)


def test_position_servo_re_engages_with_its_speed_limit_after_torque_mode(rig) -> None:
    world, arm = rig
    q0 = arm.state().q.copy()
    for _ in range(50):
        arm.servo_joint_positions(q0)
    g = RobotModel(world.description).gravity
    for _ in range(30):  # torque mode with too little gravity on joint 2: the arm sags
        st = arm.state()
        tau = g(st.q) - 2.0 * st.dq
        tau[1] *= 0.8
        arm.servo_joint_torques(tau)
    assert abs(arm.state().q[1] - q0[1]) > 1e-3
    for _ in range(400):  # the very same position command as before: must drive again
        st = arm.servo_joint_positions(q0)
    assert np.allclose(st.q, q0, atol=1e-3)
    target = q0.copy()
    target[0] += 0.4
    speeds = [abs(arm.servo_joint_positions(target).dq[0]) for _ in range(300)]
    assert 0.8 * world.description.dq_max[0] < max(speeds) <= world.description.dq_max[0]


def test_arm_state_is_a_complete_arm_state(rig) -> None:
    world, arm = rig
    st = arm.state()
    rebuilt = ArmState(**{k: getattr(st, k) for k in ArmState.model_fields})  # validates
    assert st.model_fields_set == set(ArmState.model_fields)
    for k in ("q", "dq", "tau", "wrench"):
        assert np.array_equal(getattr(rebuilt, k), getattr(st, k))
    assert np.array_equal(rebuilt.flange_pose.matrix, world.flange_pose_true())
    assert rebuilt.flange_pose.child == "E" and rebuilt.flange_pose.parent == "B"
    moved = st.model_copy(update={"time_s": 5.0})
    assert moved.time_s == 5.0 and st.time_s == world.time_s
