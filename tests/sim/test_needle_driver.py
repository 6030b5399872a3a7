"""The simulated needle guide: homing, ranges, speed-limited moves, the true needle."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext, SafetyLimits
from autobiopsy.errors import DeviceDisconnected, NeedleError
from autobiopsy.hardware.sim.needle import SimNeedleConfig, SimNeedleDriver, make_needle_driver
from autobiopsy.hardware.sim.world import SimWorld, WorldConfig
from autobiopsy.kinematics import RobotModel


@pytest.fixture
def world():
    w = SimWorld(WorldConfig(errors="perfect"), seed=0)
    yield w
    w.close()


def _driver(world: SimWorld, safety: SafetyLimits | None = None, **params) -> SimNeedleDriver:
    ctx = BuildContext(seed=0, slot="needle_driver", world=world,
                       safety=safety or SafetyLimits())
    drv = make_needle_driver(SimNeedleConfig(**params), ctx)
    drv.connect()
    return drv


def test_homing_and_ranges(world: SimWorld) -> None:
    drv = _driver(world, insertion_speed_m_s=0.1, angle_speed_rad_s=5.0)
    guide = world.tool.needle_guide
    with pytest.raises(NeedleError, match="homed"):
        drv.set_angle(0.5)
    st = drv.home()
    assert st.homed and st.depth_m == 0.0 and st.angle_rad == pytest.approx(guide.angle_min_rad)
    with pytest.raises(NeedleError):
        drv.set_angle(guide.angle_max_rad + 0.1)
    with pytest.raises(NeedleError):
        drv.insert(0.101)
    with pytest.raises(NeedleError):
        drv.insert(-0.01)
    drv.set_angle(np.deg2rad(30))
    drv.insert(0.02)
    with pytest.raises(NeedleError, match="inserted"):
        drv.set_angle(np.deg2rad(40))
    st = drv.retract()
    assert st.depth_m == 0.0 and world.needle_truth() is None
    drv.stop()


def test_safety_limit_caps_the_depth(world: SimWorld) -> None:
    drv = _driver(world, safety=SafetyLimits(max_insertion_depth_m=0.05))
    drv.home()
    with pytest.raises(NeedleError):
        drv.insert(0.06)


def test_moves_take_simulated_time(world: SimWorld) -> None:
    drv = _driver(world, insertion_speed_m_s=0.05, angle_speed_rad_s=2.0)
    drv.home()
    t0 = world.time_s
    drv.set_angle(drv.state().angle_rad + 0.3)
    assert world.time_s - t0 == pytest.approx(0.15, abs=0.011)
    t1 = world.time_s
    st = drv.insert(0.06)
    assert world.time_s - t1 == pytest.approx(1.2, abs=0.011)
    assert st.depth_m == pytest.approx(0.06)
    assert world.arm_mode in ("hold", "position")  # the arm was held meanwhile


def test_inserted_needle_hits_a_target_in_the_image_plane(world: SimWorld) -> None:
    model = RobotModel(world.description)
    les = world.lesions_truth()[0]
    # probe on the skin above the lesion, pointing down; aim the guide at the lesion
    xy = les.center[:2] + np.array([0.02, 0.0])
    h = world.phantom.skin_height(xy[None])[0]
    target_pose = tf.make(tf.look_rotation([0, 0, -1.0]), [xy[0], xy[1], h - 0.003])
    world.reset_arm(model.ik(target_pose, q0=world.description.home_q, tool=world.tool.T_E_U))
    T = world.probe_pose_true()
    guide = world.tool.needle_guide
    target_u = tf.apply(tf.inverse(T), les.center) - guide.pivot_u
    angle = float(np.arctan2(target_u[0], target_u[2]))
    depth = float(np.hypot(target_u[0], target_u[2]))
    drv = _driver(world, insertion_speed_m_s=0.1, angle_speed_rad_s=5.0)
    drv.home()
    drv.set_angle(angle)
    st = drv.insert(depth)
    assert st.depth_m == pytest.approx(depth)
    nt = world.needle_truth()
    assert nt is not None
    assert np.linalg.norm(nt.tip - world.lesions_now()[0].center) < 0.002
    drv.retract()
    assert world.needle_truth() is None


def test_use_before_connect(world: SimWorld) -> None:
    drv = make_needle_driver(SimNeedleConfig(), BuildContext(seed=0, world=world))
    with pytest.raises(DeviceDisconnected):
        drv.state()
    drv.stop()
