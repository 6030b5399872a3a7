"""The probe calibration (T_E^U) on the simulated rig recovers the injected error, zero and
the default error model's (seed 7), within 1 mm and 0.3 deg: reduced runs (12 views instead
of 16; ~28 s CPU each) of what ``autobiopsy calibrate probe profiles/sim-calibration.yaml``
does. The search window is 30 px (6 mm): the simulated beads are where the profile says."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from autobiopsy.plugins.calibration.common import rotation_deg

PROFILES = Path(__file__).resolve().parents[2] / "profiles"


@pytest.mark.slow
@pytest.mark.parametrize("injected", [False, True])
def test_probe_calibration_on_the_simulated_rig(tmp_path: Path, injected: bool):
    import autobiopsy.engine.rig as rig_module
    from autobiopsy.calibration.run import calibrate
    from autobiopsy.profiles import load_profile

    built = []
    original = rig_module.build_rig

    def keep(*args, **kwargs):  # type: ignore[no-untyped-def]
        built.append(original(*args, **kwargs))
        return built[-1]

    overrides = ["seed=7", "stages.calibration=[{plugin: probe, params: {views: 12, "
                 "min_views: 9, window_px: 30}}]"]
    if not injected:
        overrides.append("world.params.errors.probe_calibration={translation_sd_m: 0.0, "
                         "rotation_sd_rad: 0.0}")
    profile = load_profile(PROFILES / "sim-calibration.yaml", overrides=overrides)
    rig_module.build_rig = keep
    try:
        run = calibrate(profile, "probe", tmp_path / "cal.yaml")
    finally:
        rig_module.build_rig = original
    world = built[0].world
    true, nominal = world.tool_true.T_E_U.matrix, world.tool.T_E_U.matrix
    est = run.result.T_E_U.matrix
    injected_m = np.linalg.norm(nominal[:3, 3] - true[:3, 3])
    assert (injected_m > 1e-3) if injected else (injected_m == 0.0)
    assert np.linalg.norm(est[:3, 3] - true[:3, 3]) < 1e-3
    assert rotation_deg(est, true) < 0.3
    assert run.result.residual_after["bead_rms_mm"] < 0.3
    assert run.result.views.used >= 9
