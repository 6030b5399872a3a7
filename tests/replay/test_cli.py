"""``autobiopsy run --record`` and the replay's one-line errors, on the fake rig."""

from __future__ import annotations

import json

from click.testing import CliRunner

from autobiopsy.cli import main
from tests import fakes


def test_record_keeps_the_streams_in_the_run_folder(registry, write_profile, tmp_path):
    path = write_profile(fakes.full_profile_data())
    res = CliRunner().invoke(main, ["run", str(path), "--out", str(tmp_path / "run"),
                                    "--record"])
    assert res.exit_code == 0, res.output
    manifest = json.loads((tmp_path / "run" / "recording" / "recording.json").read_text())
    assert manifest["complete"] and manifest["run_status"] == "completed"
    assert manifest["frames"] > 0
    assert (tmp_path / "run" / "recording" / "ultrasound.seq.nrrd").is_file()
    # the recorder is registered for that run only
    assert registry.pm.get_plugin("stream-recorder") is None


def test_without_record_nothing_is_recorded(registry, write_profile, tmp_path):
    path = write_profile(fakes.full_profile_data())
    res = CliRunner().invoke(main, ["run", str(path), "--out", str(tmp_path / "run")])
    assert res.exit_code == 0, res.output
    assert not (tmp_path / "run" / "recording").exists()


def test_a_missing_recording_is_one_line_naming_it(registry, write_profile, tmp_path):
    data = fakes.full_profile_data()
    data["devices"]["ultrasound"] = {"plugin": "replay",
                                     "params": {"path": str(tmp_path / "nowhere")}}
    res = CliRunner().invoke(main, ["run", str(write_profile(data)), "--out",
                                    str(tmp_path / "run")])
    assert res.exit_code == 1
    # the console wraps long lines (where depends on the path's length): compare the words
    flat = "".join(res.output.split())
    assert "".join(f"RecordingError: {tmp_path / 'nowhere'}: no such run folder".split()) in flat
    assert "Traceback" not in res.output
