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
