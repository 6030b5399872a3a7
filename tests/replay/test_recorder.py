"""The --record observer: what it writes, the probe pose at the frame's time, failing runs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import yaml

from autobiopsy.engine import Engine
from autobiopsy.hardware.recording.formats import (
    MANIFEST,
    SEQ_NRRD,
    interpolate_pose,
    read_arm_states,
    read_ultrasound,
)
from autobiopsy.hardware.recording.recorder import StreamRecorder
from autobiopsy.profiles import load_profile
from tests import fakes
from tests.replay.recorded import TOOL, record, state

ROOT = Path(__file__).resolve().parents[2]


def test_the_recording_holds_every_stream(tmp_path):
    got = record(tmp_path)
    folder = tmp_path / "recording"
    manifest = json.loads((folder / MANIFEST).read_text())
    assert manifest["complete"] and manifest["run_status"] == "completed"
    assert manifest["captures"] == ["camera_000.db3"] and manifest["frames"] == 3
    assert manifest["atlas"] == "atlas.json" and (folder / "atlas.json").is_file()
    assert manifest["scan_path"] == "scan_path.json" and (folder / "scan_path.json").is_file()
    assert manifest["tool"] == TOOL.model_dump(mode="json")
    lines = read_arm_states(folder / "arm_states.jsonl")
    assert [(x.event, x.index) for x in lines] == [("capture", 0), ("frame", 0), ("frame", 1),
                                                   ("frame", 2)]
    seq = read_ultrasound(folder)
    assert np.array_equal(np.stack(seq.images), np.stack([f.image for f in got["frames"]]))


def test_probe_pose_is_interpolated_at_the_frame_time_not_read_after_it(tmp_path):
    record(tmp_path)
    seq = read_ultrasound(tmp_path / "recording")
    # frame 1 at t = 3.5, between the state of frame 0 (t = 2, k = 1) and its own (t = 4)
    before, after = state(2.0, 1), state(4.0, 2)
    flange, inside = interpolate_pose([2.0, 4.0], [before.flange_pose.matrix,
                                                   after.flange_pose.matrix], 3.5)
    assert inside
    expected = flange @ TOOL.T_E_U.matrix
    expected[:3, 3] *= 1e3
    got = np.asarray(seq.meta[1]["probe_to_reference_mm"])
    assert np.allclose(got, expected, atol=1e-9)
    read_after = TOOL.probe_pose(after.flange_pose).matrix[:3, 3] * 1e3
    assert np.linalg.norm(got[:3, 3] - read_after) > 2.0  # 5 mm of the 10 mm move
    # frame 0 (t = 1.5) lies between the capture's state (t = 1) and its own (t = 2)
    assert seq.meta[0]["probe_to_reference_mm"] is not None


def test_a_run_that_fails_keeps_what_was_recorded(registry, write_profile, tmp_path):
    data = fakes.full_profile_data(ultrasound={"fail_after": 3})
    profile = load_profile(write_profile(yaml.safe_dump(data)), registry)
    recorder = StreamRecorder()
    registry.pm.register(recorder, name="stream-recorder")
    try:
        report = Engine(profile, out_dir=tmp_path / "run", registry=registry).run()
    finally:
        registry.pm.unregister(recorder)
    assert report.status == "failed" and report.failed_step == "scan"
    folder = tmp_path / "run" / "recording"
    manifest = json.loads((folder / MANIFEST).read_text())
    assert manifest["complete"] and manifest["run_status"] == "failed"
    assert (folder / SEQ_NRRD).is_file()
    assert len(read_ultrasound(folder)) == 2  # the frames before the failing third
    assert len(read_arm_states(folder / "arm_states.jsonl")) == 3  # the capture's + 2


def test_a_killed_run_keeps_its_frames(tmp_path):
    """A process that dies without run_finished (os._exit: no cleanup) keeps every frame."""
    code = ("import os, sys; from pathlib import Path; from tests.replay.recorded import record;"
            "record(Path(sys.argv[1]), n_frames=2, finish=False); os._exit(9)")
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 9, done.stderr
    folder = tmp_path / "recording"
    assert not (folder / SEQ_NRRD).exists()
    assert not json.loads((folder / MANIFEST).read_text())["complete"]
    assert len(read_ultrasound(folder)) == 2


def test_frames_of_another_size_stay_in_the_parts_and_replay(tmp_path):
    """A sequence file holds one geometry: when the frames change size the recording keeps
    them in its part files, which replay reads, and is still marked complete."""
    from tests.replay.recorded import frame

    got = record(tmp_path, n_frames=2, finish=False)
    rec = got["recorder"]
    rng = np.random.default_rng(2)
    odd = frame(2, 5.5, rng).model_copy(update={"image": np.zeros((10, 12), np.uint8)})
    rec.autobiopsy_frame_acquired(frame=odd, arm_state=state(6.0, 3), tool=TOOL,
                                  run_dir=str(tmp_path))
    rec.autobiopsy_run_finished(report=SimpleNamespace(status="completed"),
                                run_dir=str(tmp_path))
    folder = tmp_path / "recording"
    assert not (folder / SEQ_NRRD).exists()
    assert json.loads((folder / MANIFEST).read_text())["complete"]
    frames = read_ultrasound(folder)
    assert len(frames) == 3 and frames.frame(2).image.shape == (10, 12)


def test_the_host_clock_is_used_when_both_streams_carry_it(tmp_path):
    """A lab run: the arm's clock and the probe's differ; both carry host times."""
    from tests.replay.recorded import frame

    rng = np.random.default_rng(5)
    rec = StreamRecorder()
    rec.autobiopsy_step_started(step="scan", run_dir=str(tmp_path))
    a = state(100.0, 0).model_copy(update={"host_time_s": 10.0})
    b = state(101.0, 1).model_copy(update={"host_time_s": 11.0})
    f0 = frame(0, 5000.0, rng).model_copy(update={"host_time_s": 9.5})
    f1 = frame(1, 5000.9, rng).model_copy(update={  # a quarter of the way on the host clock
        # stamped by the engine at another state's pose (as with a calibrated time offset):
        # the recording keeps the pose at the frame's own time, from the tool
        "host_time_s": 10.25, "probe_pose": TOOL.probe_pose(a.flange_pose)})
    rec.autobiopsy_frame_acquired(frame=f0, arm_state=a, tool=TOOL, run_dir=str(tmp_path))
    rec.autobiopsy_frame_acquired(frame=f1, arm_state=b, tool=TOOL, run_dir=str(tmp_path))
    rec.autobiopsy_run_finished(report=SimpleNamespace(status="completed"),
                                run_dir=str(tmp_path))
    seq = read_ultrasound(tmp_path / "recording")
    assert seq.meta[0]["probe_to_reference_mm"] is None  # before every arm state: INVALID
    # no capture: the tool comes with the frames
    flange, inside = interpolate_pose([10.0, 11.0], [a.flange_pose.matrix,
                                                     b.flange_pose.matrix], 10.25)
    assert inside
    expected = flange @ TOOL.T_E_U.matrix
    expected[:3, 3] *= 1e3
    assert np.allclose(np.asarray(seq.meta[1]["probe_to_reference_mm"]), expected, atol=1e-9)
