"""Issue 10 item 7 through the engine, for the faults the other suites check only at the
device: a KST reply with garbage in it, a Dynamixel servo that stops answering or answers
with a bad CRC during the insertion, and a RealSense recording whose stream stops, ends or
holds a damaged frame at the capture. Each ends the run with its typed error, the arm
stopped and the run folder kept.

Where the rest is: the KST timeout and dropped link and the Dynamixel alert and unplugged
bus in `tests/faults/test_engine_faults.py`; every OpenIGTLink fault (stall, close mid-frame,
bad CRC, truncated, wrong pixel type, wrong body size) in `tests/igtl/test_run_faults.py`.
"""

from __future__ import annotations

import contextlib
import json
import sqlite3
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("dynamixel_sdk")
pytest.importorskip("pyrealsense2")

from tests import fakes
from tests.faults.lab import BEFORE_INSERT, INSERTION_ID, lab_emulators, lab_registry, run_lab

ROOT = Path(__file__).resolve().parents[2]


def saved_report(run_dir: Path) -> dict[str, Any]:
    """The run folder is kept: its report as written to disk."""
    assert (run_dir / "profile.yaml").exists()
    return dict(json.loads((run_dir / "report.json").read_text()))


@pytest.fixture
def lab() -> Any:
    with lab_emulators(lab_registry()) as emulators:
        yield emulators


def test_kst_garbage_in_a_reply_mid_motion(lab, write_profile, tmp_path):
    kst, bus, registry = lab
    kst.inject("garbage", "jpEEfFrelEEF_", count=1)
    _, report = run_lab(kst, bus, registry, write_profile, tmp_path)
    assert (report.status, report.failed_step, report.error_type) == (
        "failed", "camera_pose", "ProtocolError")
    assert report.safe_actions[0] == "arm stopped"
    assert saved_report(tmp_path / "run")["error_type"] == "ProtocolError"


@pytest.mark.parametrize(("fault", "error"), [("no_reply", "DeviceTimeout"),
                                              ("bad_crc", "ProtocolError")])
def test_dynamixel_fault_during_the_insertion(fault, error, lab, write_profile, tmp_path):
    kst, bus, registry = lab
    BEFORE_INSERT.append(lambda: bus.inject(INSERTION_ID, fault))
    _, report = run_lab(kst, bus, registry, write_profile, tmp_path)
    assert (report.status, report.error_type) == ("failed", error), report.error
    assert report.failed_step.startswith("needle")
    assert "arm stopped" in report.safe_actions
    assert saved_report(tmp_path / "run")["error_type"] == error


# A damaged frame is decoded by the SDK's own code (which once aborted the interpreter on a
# frame of random bytes, see tests/realsense/test_faults.py): the runs go in one child process.
_RUN = """
import json, sys
from autobiopsy.components import Registry
from autobiopsy.engine import Engine
from autobiopsy.profiles import load_profile
from tests import fakes
registry = Registry(plugins=[fakes])
for profile_path, out in zip(sys.argv[1::2], sys.argv[2::2]):
    fakes.JOURNAL.clear()
    report = Engine(load_profile(profile_path, registry), out_dir=out, registry=registry).run()
    print(json.dumps({"status": report.status, "failed_step": report.failed_step,
                      "error_type": report.error_type, "error": report.error,
                      "safe_actions": report.safe_actions, "journal": list(fakes.JOURNAL)}))
"""


def _damage_second_depth_frame(path: Path) -> None:
    with contextlib.closing(sqlite3.connect(path)) as db, db:
        second = db.execute(
            "SELECT messages.id FROM messages JOIN topics ON messages.topic_id = topics.id "
            "WHERE topics.name LIKE '%/Depth_0/image/data%' ORDER BY messages.id "
            "LIMIT 1 OFFSET 1").fetchone()[0]
        db.execute("UPDATE messages SET data = substr(data, 1, 40) WHERE id = ?", (second,))


#: case: (error, framesets, depth framesets); connect() plays the first frameset as its
#: warm-up, so the capture step meets the fault.
CASES = {
    "stops": ("DeviceTimeout", 6, 1),          # the depth stream stops: no frameset with both
    "ends": ("DeviceDisconnected", 1, None),   # the recording has played to its end
    "damaged": ("ProtocolError", 4, None),     # the next depth frame cannot be decoded
}


def test_realsense_faults_at_the_capture(write_profile, tmp_path):
    from tests.realsense import scenes

    args = []
    for case, (_, frames, depth_frames) in CASES.items():
        rec = scenes.plane_recording(tmp_path / f"{case}.db3", 0.5, frames=frames,
                                     depth_frames=depth_frames)
        if case == "damaged":
            _damage_second_depth_frame(rec)
        data = fakes.full_profile_data()
        data["devices"]["camera"] = {"plugin": "realsense", "params": {
            "source": f"file:{rec}", "warmup_frames": 1, "timeout_s": 1.0}}
        args += [str(write_profile(data, f"{case}.yaml")), str(tmp_path / case)]
    out = subprocess.run([sys.executable, "-c", _RUN, *args], capture_output=True, text=True,
                         timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    reports = [json.loads(line) for line in out.stdout.strip().splitlines()[-len(CASES):]]
    for (case, (error, _, _)), report in zip(CASES.items(), reports, strict=True):
        assert (report["status"], report["failed_step"], report["error_type"]) == (
            "failed", "capture", error), (case, report["error"])
        assert "arm stopped" in report["safe_actions"] and "arm.stop" in report["journal"]
        assert saved_report(tmp_path / case)["error_type"] == error
