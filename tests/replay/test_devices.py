"""The replay devices over a recording: frames in order, the arm state recorded with each,
the capture through the RealSense playback, and one-line errors for missing or damaged files."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy.context import BuildContext
from autobiopsy.errors import ConfigError, DeviceFault, DeviceTimeout, PlanningFailed
from autobiopsy.hardware.recording.formats import SEQ_NRRD, RecordingError
from autobiopsy.hardware.replay.config import ReplayArmConfig, ReplayConfig
from autobiopsy.hardware.replay.devices import (
    ReplayArm,
    ReplayCamera,
    ReplayNeedleDriver,
    ReplayUltrasound,
    make_ultrasound,
)
from autobiopsy.hardware.replay.planner import ReplayPlanner
from autobiopsy.hardware.replay.world import ReplayWorld
from autobiopsy.testing import samples
from tests.replay.recorded import ROOT, TOOL, atlas, record, scan_path


def rig(path: object) -> tuple[ReplayUltrasound, ReplayArm, ReplayCamera]:
    """As the engine builds it: the world first, then the devices in kind order; only the
    ultrasound is given the path."""
    ctx = BuildContext()
    ctx.world = ReplayWorld(ReplayConfig(), ctx.for_slot("world"))
    arm = ReplayArm(ReplayArmConfig(), ctx.for_slot("arm"))
    camera = ReplayCamera(ReplayConfig(), ctx.for_slot("camera"))
    us = make_ultrasound(ReplayConfig(path=str(path)), ctx.for_slot("ultrasound"))
    return us, arm, camera


def test_frames_and_arm_states_play_back_as_recorded(tmp_path):
    got = record(tmp_path)
    us, arm, camera = rig(tmp_path)
    with us, arm, camera:  # the arm finds the recording through the ultrasound's
        assert arm.tool.model_dump_json() == TOOL.model_dump_json()
        cap = camera.capture()  # capture 0, through the RealSense playback
        assert np.array_equal(cap.rgb, got["capture"].rgb)
        assert np.allclose(cap.depth, got["capture"].depth, atol=1e-4)
        assert arm.state() is arm.session.states[0].state  # the capture's arm state
        for k, (f, s) in enumerate(zip(got["frames"], got["states"], strict=True)):
            frame = us.frame()
            assert np.array_equal(frame.image, f.image) and frame.timestamp == f.timestamp
            now = arm.state()  # exactly the state recorded with the frame
            assert np.array_equal(now.flange_pose.matrix, s.flange_pose.matrix)
            assert np.array_equal(now.q, s.q) and now.time_s == s.time_s
            # moves are accepted and follow the recording: the clock goes on, the pose stays
            moved = arm.servo_joint_positions(np.zeros(7))
            assert moved.time_s == pytest.approx(s.time_s + 1e-3)
            assert np.array_equal(moved.flange_pose.matrix, s.flange_pose.matrix)
            assert k == frame.index
        with pytest.raises(DeviceTimeout, match="ended after 3 frames"):
            us.frame()
        with pytest.raises(DeviceTimeout, match="holds 1 captures"):
            camera.capture()


def test_the_recording_folder_itself_may_be_named(tmp_path):
    got = record(tmp_path)
    us, arm, _ = rig(tmp_path / "recording")
    with us, arm:
        assert np.array_equal(us.frame().image, got["frames"][0].image)
        assert arm.state().time_s == got["states"][0].time_s


def test_a_replay_that_uses_fewer_frames_says_so(tmp_path, caplog):
    record(tmp_path)
    us, _, _ = rig(tmp_path)
    with us:
        us.frame()
    assert "replayed 1 of the 3 recorded frames" in caplog.text


def test_the_replay_world_gives_the_recorded_atlas(tmp_path):
    record(tmp_path)
    us, _, _ = rig(tmp_path)
    world = us.context.world
    assert isinstance(world, ReplayWorld)
    assert world.atlas().model_dump_json() == atlas().model_dump_json()
    assert world.lesions_truth() == [] and world.needle_truth() is None


def test_the_needle_moves_in_memory_only(tmp_path):
    driver = ReplayNeedleDriver(ReplayConfig(), BuildContext(slot="needle_driver"))
    with driver:
        assert driver.home().homed and driver.set_angle(0.3).angle_rad == 0.3
        assert driver.insert(0.02).depth_m == 0.02
        with pytest.raises(DeviceFault, match="outside the guide"):
            driver.insert(0.2)
        assert driver.retract().depth_m == 0.0


def test_the_replay_profile_stops_before_the_assessment():
    from autobiopsy.profiles import load_profile

    prof = load_profile(ROOT / "profiles" / "replay.yaml")
    assert prof.workflow.stop_after == "needles"  # a recording holds no ground truth


def test_missing_and_damaged_recordings_name_the_file(tmp_path):
    us, _, _ = rig(tmp_path / "nowhere")
    with pytest.raises(RecordingError, match=rf"^{tmp_path / 'nowhere'}: no such run folder"):
        us.connect()
    (tmp_path / "empty").mkdir()
    us, _, _ = rig(tmp_path / "empty")
    with pytest.raises(RecordingError, match=r"recording\.json: missing"):
        us.connect()
    record(tmp_path / "run")
    seq = tmp_path / "run" / "recording" / SEQ_NRRD
    seq.write_bytes(seq.read_bytes()[:2000])  # truncated
    us, _, _ = rig(tmp_path / "run")
    with pytest.raises(RecordingError, match=rf"^{seq}: not a readable NRRD"):
        us.connect()
    (tmp_path / "run" / "recording" / "atlas.json").write_text("{}")
    world = ReplayWorld(ReplayConfig(path=str(tmp_path / "run")), BuildContext())
    with pytest.raises(ConfigError, match=r"atlas\.json: not an atlas file"):
        world.atlas()


def test_an_arm_without_a_recording_says_what_to_set():
    arm = ReplayArm(ReplayArmConfig(), BuildContext(slot="arm"))
    with arm, pytest.raises(RecordingError, match=r"devices\.ultrasound\.params\.path"):
        arm.state()


def test_the_replay_planner_returns_the_recorded_path(tmp_path):
    record(tmp_path, n_frames=4)
    us, _, _ = rig(tmp_path)
    planner = ReplayPlanner(ReplayConfig(), BuildContext(world=us.context.world))
    got = planner.plan(samples.skin_patch())
    want = scan_path(4)
    assert np.array_equal(got.poses, want.poses) and np.array_equal(got.sweep, want.sweep)
    (tmp_path / "recording" / "scan_path.json").unlink()
    with pytest.raises(PlanningFailed, match=r"scan_path\.json: missing"):
        planner.plan(samples.skin_patch())
    with pytest.raises(PlanningFailed, match="no recording"):
        ReplayPlanner(ReplayConfig(), BuildContext()).plan(samples.skin_patch())


def test_a_recording_without_a_tool_is_refused_not_defaulted(tmp_path):
    import json

    record(tmp_path)
    manifest = tmp_path / "recording" / "recording.json"
    doc = json.loads(manifest.read_text())
    manifest.write_text(json.dumps({**doc, "tool": None}))
    us, arm, _ = rig(tmp_path)
    with us, arm, pytest.raises(RecordingError, match=r"recording\.json: no tool model"):
        _ = arm.tool
