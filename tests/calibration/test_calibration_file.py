"""The calibration interface: results and files (merge, FILE:LINE errors), the profile key
``calibration: FILE`` (checked by the loader, applied by build_rig to the arm's tool), and the
``autobiopsy calibrate`` command's refusals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from autobiopsy import transforms as tf
from autobiopsy.calibration import CalibrationFile, CalibrationResult, Views
from autobiopsy.calibration import file as calfile
from autobiopsy.calibration.apply import apply, calibrated_tool, nominal_tool, use_tool
from autobiopsy.cli import main
from autobiopsy.errors import CalibrationError, ConfigError
from autobiopsy.plugins.calibration.common import need_views
from autobiopsy.profiles import load_profile
from autobiopsy.tool import ToolModel

PROFILES = Path(__file__).resolve().parents[2] / "profiles"


def _probe_result(dz_m: float = 0.002) -> CalibrationResult:
    T = ToolModel().T_E_U.matrix @ tf.make(tf.rotx(0.01), [0.0, 0.0, dz_m])
    return CalibrationResult(kind="probe", method="probe", T_E_U=T,
                             residual_before={"bead_rms_mm": 1.5},
                             residual_after={"bead_rms_mm": 0.2}, views=Views(used=12))


def test_a_result_needs_the_value_of_its_kind_and_gets_its_frames():
    with pytest.raises(ValueError, match="needs T_E_C"):
        CalibrationResult(kind="hand-eye")
    r = _probe_result()
    assert (r.T_E_U.parent, r.T_E_U.child) == ("E", "U")


def test_file_round_trip_and_merge_keeps_other_kinds(tmp_path: Path):
    out = tmp_path / "cal.yaml"
    he = CalibrationResult(kind="hand-eye", T_E_C=ToolModel().T_E_C.matrix)
    calfile.update(out, he, profile="p.yaml")
    merged = calfile.update(out, _probe_result())
    assert list(merged.results) == ["hand-eye", "probe"]
    back = calfile.read(out)
    assert back.profile == "p.yaml"
    np.testing.assert_allclose(back.get("probe").T_E_U.matrix, _probe_result().T_E_U.matrix)
    # a newer result of a kind replaces the older one
    calfile.update(out, _probe_result(dz_m=0.004))
    assert calfile.read(out).get("probe").T_E_U.matrix[2, 3] == pytest.approx(
        ToolModel().T_E_U.matrix[2, 3] + 0.004)


def test_a_bad_file_is_reported_with_its_line(tmp_path: Path):
    bad = tmp_path / "cal.yaml"
    bad.write_text("date: x\nprofile: p\nresults:\n  probe:\n    kind: probe\n"
                   "    T_E_U: [[1, 0], [0, 1]]\n")
    with pytest.raises(ConfigError) as info:
        calfile.read(bad)
    assert any(p.startswith(f"{bad}:6: results.probe.T_E_U") for p in info.value.problems)


def test_profile_key_is_checked_by_the_loader(tmp_path: Path, write_profile):
    path = write_profile({"extends": str(PROFILES / "sim-impedance.yaml"),
                          "calibration": "missing.yaml"})
    with pytest.raises(ConfigError) as info:
        load_profile(path)
    [problem] = info.value.problems
    assert problem.startswith(f"{path}:") and "calibration: " in problem
    assert "no such calibration file" in problem


def test_calibrated_tool_replaces_only_the_measured_transforms():
    tool = ToolModel()
    cal = CalibrationFile().merged(_probe_result())
    new = calibrated_tool(tool, cal)
    np.testing.assert_allclose(new.T_E_U.matrix, _probe_result().T_E_U.matrix)
    np.testing.assert_allclose(new.T_E_C.matrix, tool.T_E_C.matrix)
    assert calibrated_tool(tool, None) is tool


class _Rig:
    def __init__(self, arm: object) -> None:
        self.arm = arm
        self.calibration = None

    def get(self, kind: str) -> object:
        return self.arm if kind == "arm" else None


def test_apply_gives_the_arm_the_calibrated_tool_and_keeps_its_class():
    from autobiopsy.testing.fakes import FakeArm

    arm = FakeArm()
    arm.connect()
    nominal = arm.tool
    rig = _Rig(arm)
    cal = CalibrationFile().merged(_probe_result())
    apply(rig, cal)
    assert isinstance(arm, FakeArm) and rig.calibration is cal
    np.testing.assert_allclose(arm.tool.T_E_U.matrix, _probe_result().T_E_U.matrix)
    np.testing.assert_allclose(arm.probe_pose().matrix,
                               arm.state().flange_pose.matrix @ _probe_result().T_E_U.matrix)
    assert nominal_tool(arm) == nominal
    use_tool(arm, None)
    assert type(arm) is FakeArm and arm.tool == nominal


def test_too_few_views_is_a_one_line_calibration_error():
    with pytest.raises(CalibrationError, match=r"^probe: 3 usable views, at least 10 needed "
                       r"\(2 rejected; first problem: view 1: no bead\)$"):
        need_views("probe", 3, 10, ["view 1: no bead", "view 4: no bead"])


def test_calibrate_command_refuses_an_unknown_kind():
    result = CliRunner().invoke(main, ["calibrate", "wrist", str(PROFILES / "sim-impedance.yaml")])
    assert result.exit_code == 2
    assert "unknown kind 'wrist'" in result.output and "Traceback" not in result.output
