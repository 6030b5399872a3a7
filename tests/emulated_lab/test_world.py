"""`world: emulated-lab`: the real adapters on the emulators move the PyBullet rig, and the
twin (`arm: pybullet-kst`) moves it the same way without the wire."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from autobiopsy.components import Registry
from autobiopsy.context import BuildContext
from autobiopsy.engine.rig import build_rig
from autobiopsy.errors import ConfigError
from autobiopsy.hardware.emulated_lab.camera_twin import D435iTwinCamera
from autobiopsy.hardware.emulated_lab.config import D435iTwinConfig
from autobiopsy.hardware.emulated_lab.probe import LabProbeFrames
from autobiopsy.hardware.emulated_lab.twin import KstTwinArm, KstTwinConfig
from autobiopsy.hardware.emulated_lab.twin_guide import XmTwinConfig, XmTwinNeedleDriver
from autobiopsy.hardware.emulated_lab.world import EmulatedLabWorld
from autobiopsy.hardware.igtl.source import PlusIgtlUltrasound
from autobiopsy.hardware.kst.arm import KstArm
from autobiopsy.hardware.realsense.camera import RealSenseCamera
from autobiopsy.hardware.sim.camera import SimDepthCamera
from autobiopsy.hardware.sim.world import SimWorld, WorldConfig
from autobiopsy.preflight.bringup import check_devices
from autobiopsy.profiles import load_profile

ROOT = Path(__file__).resolve().parents[2]
PROFILE = ROOT / "profiles" / "emulated-lab.yaml"
SETPOINTS = 40


def ramp(q0: np.ndarray, k: int) -> np.ndarray:
    q = q0.copy()
    q[0] += 0.04 * min(1.0, k / 20)
    q[3] -= 0.03 * min(1.0, k / 20)
    return q


@pytest.fixture(scope="module")
def rig():
    r = build_rig(load_profile(PROFILE), Registry())
    yield r
    r.close()


def test_the_profile_points_the_real_adapters_at_the_worlds_emulators(rig):
    world = rig.world
    assert isinstance(world, EmulatedLabWorld)
    arm, needle = rig.one("arm"), rig.one("needle_driver")
    us, camera = rig.one("ultrasound"), rig.one("camera")
    assert isinstance(arm, KstArm)
    assert isinstance(us, PlusIgtlUltrasound) and isinstance(camera, RealSenseCamera)
    assert (arm.config.host, arm.config.port) == world.kst.address
    assert needle.config.port == world.bus.port
    assert (us.config.host, us.config.port) == (world.plus.host, world.plus.port)
    assert camera.config.recording == world.recording and camera.config.reopen


def test_bring_up_reports_all_four_real_adapters_on_their_emulators():
    """`autobiopsy devices profiles/emulated-lab.yaml`: each connects and gives its sample."""
    reports = {r.slot: r for r in check_devices(load_profile(PROFILE), Registry())}
    assert {s: r.plugin for s, r in reports.items()} == {
        "arm": "kst-iiwa", "needle_driver": "dynamixel-ings", "ultrasound": "plus-igtl",
        "camera": "realsense"}
    assert all(r.ok for r in reports.values()), {s: r.error for s, r in reports.items()}
    assert reports["ultrasound"].sample["image"] == [512, 512]
    assert reports["camera"].sample["rgb"] == [480, 640]
    assert reports["camera"].sample["cloud_points"] > 100_000
    assert reports["ultrasound"].describe["device"] == "Image_Reference"


def _sim_capture_at(world: SimWorld, q: np.ndarray, twin: bool = False):
    """What `camera: pybullet`'s (``twin``: `camera: pybullet-d435i`'s) first capture shows
    with the arm at ``q``, in a world like ``world`` (the rig's own is not moved: that would
    draw force noise)."""
    with SimWorld(world.config.model_copy(update={"gui": False}), seed=world.seed) as other:
        ctx = BuildContext(slot="camera", world=other)
        cfg = world.config.realsense.camera
        sim = (D435iTwinCamera(D435iTwinConfig(**cfg.model_dump(),
                                               depth_unit_m=world.config.realsense.depth_scale_m),
                               ctx) if twin else SimDepthCamera(cfg, ctx))
        other.reset_arm(q)
        sim.connect()
        direct = sim.capture()
        sim.close()
    return direct


def test_the_realsense_shows_what_the_simulated_camera_sees_from_where_the_arm_is(rig):
    world, camera, arm = rig.world, rig.one("camera"), rig.one("arm")
    camera.connect()
    try:
        first = camera.capture()
        np.testing.assert_array_equal(world.joint_states()[0], world.config.home_q)
        home = _sim_capture_at(world, world.joint_states()[0])
        # the arm moves over the KST wire: the next capture is of where it is now
        arm.connect()
        q0 = arm.state().q
        for k in range(SETPOINTS):
            arm.servo_joint_positions(ramp(q0, k))
        arm.stop()
        q = world.joint_states()[0]
        moved = camera.capture()
    finally:
        camera.close()
    step = world.config.realsense.depth_scale_m
    for played, direct in ((first, home), (moved, _sim_capture_at(world, q))):
        np.testing.assert_array_equal(played.rgb, direct.rgb)
        assert np.abs(played.depth - direct.depth).max() <= step / 2 + 1e-6
        np.testing.assert_allclose(played.intrinsics, direct.intrinsics, atol=1e-4)
    assert np.abs(moved.depth - first.depth).max() > 0.01  # it did see the move
    # the twin camera (z16 depth, float32 deprojection) gives the played capture exactly
    twin = _sim_capture_at(world, q, twin=True)
    np.testing.assert_array_equal(twin.depth, moved.depth)
    np.testing.assert_array_equal(twin.rgb, moved.rgb)
    np.testing.assert_allclose(twin.cloud.points, moved.cloud.points, rtol=0, atol=1e-9)


def test_probe_frames_are_rendered_once_the_world_stands_still(rig):
    world = rig.world
    now = [0.0]
    frames = LabProbeFrames(world, world.lab.lock, still_s=0.15, resend_s=0.05,
                            clock=lambda: now[0])
    try:
        assert frames() is None  # a state not seen before
        now[0] = 0.1
        assert frames() is None  # not still long enough
        now[0] = 0.2
        first = frames()
        assert first is not None and frames.renders == 1
        now[0] = 0.22
        assert frames() is None  # sent 20 ms ago
        now[0] = 0.3
        assert frames() is first and frames.renders == 1  # the same instant, sent again
        world.lab.advance(0.01)  # the world moves: nothing until it is still again
        now[0] = 0.4
        assert frames() is None
        now[0] = 0.6
        moved = frames()
        assert moved is not None and frames.renders == 2
    finally:
        frames.close()
    # the same instant renders the same image whatever was rendered before (noise keyed by
    # the instant): a fresh source at this state
    again = LabProbeFrames(world, world.lab.lock, still_s=0.0, clock=lambda: 0.0)
    try:
        assert again() is None
        np.testing.assert_array_equal(again(), moved)
    finally:
        again.close()


def test_kst_setpoints_move_the_simulated_iiwa_and_its_force_is_reported(rig):
    world, arm = rig.world, rig.one("arm")
    arm.connect()
    q0 = arm.state().q
    np.testing.assert_allclose(q0, world.joint_states()[0], atol=1e-12)
    t0 = world.time_s
    for k in range(SETPOINTS):
        st = arm.servo_joint_positions(ramp(q0, k))
    assert world.time_s - t0 == pytest.approx(SETPOINTS * arm.config.servo_period_s)
    q_world = world.joint_states()[0]
    np.testing.assert_allclose(st.q, q_world, atol=1e-12)
    assert q_world[0] - q0[0] > 0.03  # the PyBullet arm followed the stream
    arm.stop()
    # idle: the force is read now; the KST arm's base-frame force is the world's
    expected = world.lab.robot.external_force_b()
    np.testing.assert_allclose(arm.state().wrench[:3], expected, atol=1e-6)


def test_the_guide_on_the_emulated_bus_moves_the_simulated_needle(rig):
    world, needle = rig.world, rig.one("needle_driver")
    needle.connect()
    t0 = world.time_s
    st = needle.home()
    assert world.needle_state() == pytest.approx((world.tool.needle_guide.angle_min_rad, 0.0))
    needle.set_angle(0.5)
    st = needle.insert(0.004)
    angle, depth = world.needle_state()
    assert angle == pytest.approx(st.angle_rad, abs=1e-12)
    assert depth == pytest.approx(0.004, abs=5e-6)
    assert world.needle_truth() is not None
    assert world.time_s - t0 > 0.4  # the bus time passed in the world (the needle's 4 mm)
    needle.retract()
    assert world.needle_state()[1] == 0.0
    assert world.guide_backend.errors == 0


def test_the_twin_moves_like_the_kst_arm_on_the_emulated_lab():
    lab = build_rig(load_profile(PROFILE), Registry())
    world = SimWorld(WorldConfig(phantom={"center_xy_m": [0.66, 0.0]}, errors="default"),
                     seed=lab.world.seed)
    try:
        world.set_needle(*lab.world.needle_state())  # the lab's guide starts off its stop
        kst = lab.one("arm")
        kst.connect()
        twin = KstTwinArm(KstTwinConfig(), BuildContext(seed=7, slot="arm", world=world))
        twin.connect()
        q0 = kst.state().q
        np.testing.assert_array_equal(q0, twin.state().q)
        for k in range(SETPOINTS):
            a = kst.servo_joint_positions(ramp(q0, k))
            b = twin.servo_joint_positions(ramp(q0, k))
        np.testing.assert_allclose(a.q, b.q, atol=1e-12)
        np.testing.assert_allclose(a.wrench[:3], b.wrench[:3], atol=1e-6)
    finally:
        lab.close()
        world.close()


def test_the_twin_guide_moves_like_dynamixel_ings_on_the_emulated_lab():
    """`needle_driver: pybullet-xm` on a plain world: the same lab time after each call (its
    polls' bus time), the same whole-count angles and depths, as the adapter on the bus."""
    lab = build_rig(load_profile(PROFILE), Registry())
    world = SimWorld(WorldConfig(phantom={"center_xy_m": [0.66, 0.0]}, errors="default"),
                     seed=lab.world.seed)
    try:
        dxl = lab.one("needle_driver")
        twin = XmTwinNeedleDriver(XmTwinConfig(), BuildContext(seed=7, slot="needle_driver",
                                                               world=world))
        calls = [("connect", ()), ("home", ()), ("set_angle", (0.5,)), ("insert", (0.004,)),
                 ("state", ()), ("retract", ()), ("set_angle", (0.3127,))]
        for name, args in calls:
            a, b = getattr(dxl, name)(*args), getattr(twin, name)(*args)
            assert world.lab.steps == lab.world.lab.steps, name  # the same bus time
            assert world.needle_state() == lab.world.needle_state(), name
            if a is not None:
                assert (a.angle_rad, a.depth_m, a.homed, a.moving) == (
                    b.angle_rad, b.depth_m, b.homed, b.moving), name
        # whole encoder counts: 0.3127 rad is not a count, the guide stops on the nearest one
        count = 2 * np.pi / 4096
        angle = world.needle_state()[0] - world.tool.needle_guide.angle_min_rad
        assert angle == pytest.approx(round(angle / count) * count, abs=1e-12)
        assert abs(world.needle_state()[0] - 0.3127) > 1e-6
        assert world.lab.steps > 1000  # homing and four moves, ~20 ms of bus time a poll
    finally:
        lab.close()
        world.close()


def test_world_as_an_address_needs_a_world_that_publishes_it(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(f"extends: {ROOT / 'profiles' / 'sim-impedance.yaml'}\n"
                    "devices:\n  arm: {plugin: kst-iiwa, params: {host: world}}\n")
    with pytest.raises(ConfigError, match=r"devices\.arm.*params\.host.*publishes no 'host'"):
        rig = build_rig(load_profile(path), Registry())
        rig.close()
