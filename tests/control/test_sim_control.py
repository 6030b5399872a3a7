"""The controllers on the simulated rig (PyBullet world, iiwa 7, penalty tissue contact)."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.errors import ForceLimitExceeded
from autobiopsy.model import Pose, ScanPath
from autobiopsy.plugins.control.impedance import ImpedanceConfig, ImpedanceController
from autobiopsy.plugins.control.position import PositionConfig, PositionController
from tests.control.rig import sim_rig


@pytest.fixture
def rig():
    yield from sim_rig(3)


def _controller(name, ctx, **params):
    if name == "position":
        return PositionController(PositionConfig(**params), ctx)
    return ImpedanceController(ImpedanceConfig(**params), ctx)


def _skin_pose(world, x, y, offset_m=0.0):
    """Probe pose on the skin at (x, y) moved ``offset_m`` out along the normal (paper's
    orientation: z into the tissue, x_U = z_U × y_B)."""
    h, n = world.phantom.skin_height_and_normal(np.array([[x, y]]))
    point = np.array([x, y, h[0]]) + offset_m * n[0]
    return tf.make(tf.look_rotation(-n[0]), point)


def _start_above(world, arm, ctl, pose, height_m):
    """Teleport the arm (test set-up only) so the probe hovers ``height_m`` above ``pose``."""
    T = pose.copy()
    T[:3, 3] -= height_m * T[:3, 2]
    q = ctl.robot(arm).ik(T, world.description.home_q, arm.tool.T_E_U)
    world.reset_arm(q)


def _sweep(world, xs, y, offsets):
    poses = np.stack([_skin_pose(world, x, y, o) for x, o in zip(xs, offsets, strict=True)])
    n = len(xs)
    return ScanPath(poses=poses, sweep=np.zeros(n, dtype=np.int64),
                    index=np.arange(n, dtype=np.int64))


@pytest.mark.parametrize("name", ["position", "impedance"])
def test_reaches_a_free_space_target(rig, name):
    world, arm, ctx = rig
    ctl = _controller(name, ctx)
    start = arm.probe_pose()
    R = tf.rotx(0.15) @ start.rotation
    target = Pose.from_rt(R, start.translation + [0.06, -0.04, -0.05], child="U")
    result = ctl.move_to(arm, target, contact=False)
    assert result.reached
    assert result.position_error_m < 1e-3
    true = world.probe_pose_true()
    # The true probe differs from the nominal only by the seeded calibration error (~mm).
    assert np.linalg.norm(true[:3, 3] - target.translation) < 0.01
    _, angle = result.final_pose.distance_to(target)
    assert angle < 0.01
    assert result.duration_s > 0.5  # it moved at the configured speed, not in a jump
    assert not result.in_contact


def test_impedance_keeps_contact_on_an_offset_surface(rig):
    world, arm, ctx = rig
    cx, cy = world.phantom.config.center_xy_m
    xs = cx + np.arange(-0.015, 0.0151, 0.003)
    offsets = 0.004 * np.sin(2 * np.pi * (xs - xs[0]) / 0.03)  # ±4 mm off the real skin
    path = _sweep(world, xs, cy, offsets)
    ctl = _controller("impedance", ctx)
    _start_above(world, arm, ctl, path.poses[0], 0.005)
    first = ctl.move_to(arm, path.pose(0), contact=True)
    assert first.in_contact and first.force_n == pytest.approx(5.0, abs=0.5)
    rest = ScanPath(poses=path.poses[1:], sweep=path.sweep[1:], index=path.index[1:])
    results = ctl.follow(arm, rest, lambda k, r: None)
    assert all(r.in_contact for r in results)
    assert max(r.out_of_contact_fraction for r in results) == 0.0
    steps = np.array([r.duration_s for r in results])
    means = np.array([r.force_mean_n for r in results])
    sds = np.array([r.force_sd_n for r in results])
    mean = float(np.average(means, weights=steps))
    sd = float(np.sqrt(np.average(sds**2 + means**2, weights=steps) - mean**2))
    assert mean == pytest.approx(5.0, abs=0.5)
    assert sd <= 1.5


def test_position_control_loses_contact_where_the_plan_is_above_the_skin(rig):
    world, arm, ctx = rig
    cx, cy = world.phantom.config.center_xy_m
    xs = cx + np.array([0.0, 0.003, 0.006])
    # The plan lies 6 mm above the skin: more than the 4 mm press-in.
    path = _sweep(world, xs, cy, [0.006] * 3)
    ctl = _controller("position", ctx)
    _start_above(world, arm, ctl, path.poses[0], 0.01)
    results = ctl.follow(arm, path, lambda k, r: None)
    assert all(r.reached for r in results)  # it went where it was told...
    assert not any(r.in_contact for r in results)  # ...and never touched the skin
    assert world.contact_state().force_b @ world.contact_state().force_b == 0.0


@pytest.mark.parametrize("name,params", [("position", {"contact_depth_m": 0.015}),
                                         ("impedance", {"desired_force_n": 20.0})])
def test_force_limit_stops_the_arm_when_pushing_into_the_phantom(rig, name, params):
    world, arm, ctx = rig
    cx, cy = world.phantom.config.center_xy_m
    ctl = _controller(name, ctx, **params)
    pose = _skin_pose(world, cx, cy)
    _start_above(world, arm, ctl, pose, 0.002)
    with pytest.raises(ForceLimitExceeded) as info:
        ctl.move_to(arm, Pose(matrix=pose, child="U"), contact=True)
    assert info.value.limit_n == 12.0
    assert info.value.force_n > 12.0
    # The arm was stopped: it holds its position and no longer pushes deeper.
    assert world.arm_mode == "hold"
    q_stop = arm.state().q
    depth = world.contact_state().indentation_m
    world.step(200)
    assert np.allclose(arm.state().q, q_stop, atol=2e-3)
    assert world.contact_state().indentation_m <= depth + 5e-4
    assert np.linalg.norm(world.contact_state().force_b) < 14.0
