"""The probe calibration through the real adapters on the emulated lab
(``profiles/emulated-lab.yaml``: the KST arm over its wire protocol, the PLUS/OpenIGTLink
ultrasound): the beads are found in the streamed frames and a result is written. A reduced
run (4 views, the fewest that fix T_E^U and the two beads, 9-frame sweeps) — it checks the
path through the adapters, not the accuracy (that is test_probe.py's and the sim's)."""

from __future__ import annotations

from pathlib import Path

import pytest

from autobiopsy.calibration import file as calfile
from autobiopsy.calibration.run import calibrate
from autobiopsy.profiles import load_profile

PROFILES = Path(__file__).resolve().parents[2] / "profiles"


@pytest.mark.slow
def test_probe_calibration_through_the_real_adapters(tmp_path: Path):
    profile = load_profile(PROFILES / "emulated-lab.yaml", overrides=[
        "world.params.calibration={beads: [{position_m: [0.68, -0.16, 0.163]}, "
        "{position_m: [0.68, -0.13, 0.129]}]}",
        "world.params.errors={tissue_compression: 0.0}",
        "stages.calibration=[{plugin: probe, params: {views: 4, min_views: 3, "
        "sweep_steps: 9}}]",
        "stages.controller.params={stiffness_trans_n_per_m: 3000, "
        "stiffness_rot_nm_per_rad: 300, desired_force_n: 2.0, settle_time_s: 0.05}"])
    assert profile.slots()["arm"][0].plugin == "kst-iiwa"
    assert profile.slots()["ultrasound"][0].plugin == "plus-igtl"
    run = calibrate(profile, "probe", tmp_path / "cal.yaml")
    assert run.result.views.used >= 3
    assert run.result.residual_before["bead_rms_mm"] > 0
    assert calfile.read(tmp_path / "cal.yaml").get("probe") is not None


@pytest.mark.slow
def test_time_offset_through_the_real_adapters_on_the_host_clock(tmp_path: Path):
    """The PLUS frames' timestamps are the scanner's and the KST states count from the arm's
    start: only the host's receive times (both adapters' ``host_time_s``) are one clock. On
    them the lifted bead's spread has a minimum inside the search and shrinks; the delay found
    is the emulator's (render and send, a moving world rendered as it goes: ``still_s: 0``),
    which grows with the machine's load and varies from frame to frame there, so only its
    sign and that the spread shrinks are checked (on the devices' clocks the best offset lies
    at the search's edge: a CalibrationError)."""
    from autobiopsy.plugins.calibration.time_offset import TimeOffsetConfig

    target = list(TimeOffsetConfig().target_m)
    profile = load_profile(PROFILES / "emulated-lab.yaml", overrides=[
        f"world.params.calibration={{beads: [{{position_m: {target}}}]}}",
        "world.params.errors={tissue_compression: 0.0}",
        "world.params.plus={still_s: 0.0}",  # frames of the moving probe too
        "stages.calibration=[{plugin: time-offset, params: {cycles: 1, min_views: 8, "
        "search_s: 1.5, grid_step_s: 0.02, max_rms_mm: 10.0}}]",
        "stages.controller.params={stiffness_trans_n_per_m: 3000, "
        "stiffness_rot_nm_per_rad: 300, desired_force_n: 2.0, settle_time_s: 0.05}"])
    run = calibrate(profile, "time-offset", tmp_path / "cal.yaml")
    r = run.result
    assert r.extra["host_clock"] == 1.0
    assert r.time_offset_s is not None and r.time_offset_s < 0.0  # frames arrive late
    assert r.residual_after["rms_mm"] < 0.9 * r.residual_before["rms_mm"]
    assert calfile.read(tmp_path / "cal.yaml").get("time-offset") is not None


@pytest.mark.slow
def test_hand_eye_through_the_real_adapters(tmp_path: Path):
    """The camera (``realsense`` on the recording the world renders at the reached pose)
    sees the ChArUco board from 4 poses; the board is found and the fit reduces the
    reprojection error (accuracy: test_hand_eye.py's sim test)."""
    profile = load_profile(PROFILES / "emulated-lab.yaml", overrides=[
        "world.params.calibration={board: {}}",
        "safety.workspace={lower: [0.30, -0.55, 0.05], upper: [0.95, 0.35, 0.90]}",
        "stages.calibration=[{plugin: hand-eye, params: {views: 4, min_views: 3}}]"])
    assert profile.slots()["camera"][0].plugin == "realsense"
    run = calibrate(profile, "hand-eye", tmp_path / "cal.yaml")
    r = run.result
    assert r.views.used >= 3
    assert r.residual_after["reprojection_rms_px"] < r.residual_before["reprojection_rms_px"]
    assert r.residual_after["reprojection_rms_px"] < 1.0
    assert calfile.read(tmp_path / "cal.yaml").get("hand-eye") is not None


@pytest.mark.slow
def test_guide_through_the_real_adapters(tmp_path: Path):
    """The guide sweep with the Dynamixel adapter (the emulated bus) turning the guide and
    inserting the needle and the PLUS frames showing it: 3 angles (30, 35, 40°), in water (no
    bend); the needle is found in each and the offset found explains the measured angles
    (accuracy: test_guide.py and test_guide_sim.py)."""
    profile = load_profile(PROFILES / "emulated-lab.yaml", overrides=[
        "world.params.errors={needle: {deflection_per_m: 0.0}}",
        "devices.needle_driver.params.insertion_speed_m_s=0.05",
        "stages.calibration=[{plugin: guide, params: {step_deg: 5.0, min_views: 3}}]"])
    assert profile.slots()["needle_driver"][0].plugin == "dynamixel-ings"
    run = calibrate(profile, "guide", tmp_path / "cal.yaml")
    r = run.result
    assert r.views.used == 3 and r.guide is not None
    assert r.residual_after["rms_deg"] < r.residual_before["rms_deg"]
    assert calfile.read(tmp_path / "cal.yaml").get("guide") is not None
