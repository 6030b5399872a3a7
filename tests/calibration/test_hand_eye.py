"""Camera hand-eye calibration: the solver recovers seeded injected T_E^C errors (and zero)
from synthetic board views, and the whole calibration on the simulated rig (ChArUco board
rendered by PyBullet, arm moved by the impedance controller) recovers the default error
model's camera error within 1 mm and 0.3°."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.hardware.sim.calibration_targets import charuco_board
from autobiopsy.hardware.sim.error_model import Calibration
from autobiopsy.hardware.sim.world import perturb
from autobiopsy.plugins.calibration.common import rotation_deg
from autobiopsy.plugins.calibration.config import HandEyeConfig
from autobiopsy.plugins.calibration.hand_eye import BoardView, HandEyeCalibrator, solve_hand_eye
from autobiopsy.tool import ToolModel

PROFILES = Path(__file__).resolve().parents[2] / "profiles"
K = np.array([[615.0, 0.0, 320.0], [0.0, 615.0, 240.0], [0.0, 0.0, 1.0]])


def _synthetic_views(T_E_C: np.ndarray, seed: int, noise_px: float = 0.2) -> list[BoardView]:
    """The calibrator's view poses, flange poses from the NOMINAL camera offset (as the arm
    would move), corners projected with the TRUE one, plus pixel noise."""
    rng = np.random.default_rng(seed)
    board = charuco_board((7, 5), 0.03, 0.022, "DICT_5X5_100")
    pts = np.asarray(board.getChessboardCorners(), dtype=float)
    cal = HandEyeCalibrator(HandEyeConfig(), BuildContext(slot="calibration"))
    T_E_C_nom = ToolModel().T_E_C.matrix
    T_B_T = tf.make(np.diag([1.0, -1.0, -1.0]), [0.40, -0.33, 0.0])
    views = []
    for T_B_C in cal.view_poses():
        T_B_E = T_B_C @ tf.inverse(T_E_C_nom)
        T_C_T = tf.inverse(T_B_E @ T_E_C) @ T_B_T
        P = tf.apply(T_C_T, pts)
        px = np.column_stack([K[0, 0] * P[:, 0] / P[:, 2] + K[0, 2],
                              K[1, 1] * P[:, 1] / P[:, 2] + K[1, 2]])
        px += rng.normal(0.0, noise_px, px.shape)
        import cv2

        _, rvec, tvec = cv2.solvePnP(pts, px, K, None)
        T_pnp = tf.make(cv2.Rodrigues(rvec)[0], tvec.ravel())
        views.append(BoardView(T_B_E=T_B_E, pixels=px, points=pts, K=K, T_C_T=T_pnp))
    return views


@pytest.mark.parametrize("seed,sd", [(0, 0.0), (1, 1.0), (2, 1.0), (3, 2.0)])
def test_solver_recovers_injected_error(seed: int, sd: float):
    nominal = ToolModel().T_E_C.matrix
    true = perturb(nominal, Calibration(translation_sd_m=0.002 * sd,
                                        rotation_sd_rad=0.005 * sd),
                   np.random.default_rng(seed))
    T_E_C, _ = solve_hand_eye(_synthetic_views(true, seed))
    assert np.linalg.norm(T_E_C[:3, 3] - true[:3, 3]) < 1e-3
    assert rotation_deg(T_E_C, true) < 0.3


@pytest.mark.slow
def test_hand_eye_on_the_simulated_rig(tmp_path: Path):
    import autobiopsy.engine.rig as rig_module
    from autobiopsy.calibration import file as calfile
    from autobiopsy.calibration.run import calibrate
    from autobiopsy.profiles import load_profile

    built = []
    original = rig_module.build_rig

    def keep(*args, **kwargs):  # type: ignore[no-untyped-def]
        built.append(original(*args, **kwargs))
        return built[-1]

    profile = load_profile(PROFILES / "sim-calibration.yaml", overrides=[
        "stages.calibration=[{plugin: hand-eye, params: {views: 10}}]"])
    rig_module.build_rig = keep
    try:
        run = calibrate(profile, "hand-eye", tmp_path / "cal.yaml")
    finally:
        rig_module.build_rig = original
    true = built[0].world.tool_true.T_E_C.matrix
    nominal = built[0].world.tool.T_E_C.matrix
    est = run.result.T_E_C.matrix
    assert np.linalg.norm(nominal[:3, 3] - true[:3, 3]) > 5e-4  # an error was injected
    assert np.linalg.norm(est[:3, 3] - true[:3, 3]) < 1e-3
    assert rotation_deg(est, true) < 0.3
    r = run.result
    assert r.residual_after["reprojection_rms_px"] < 0.5 * r.residual_before["reprojection_rms_px"]
    assert r.views.used == 10
    assert calfile.read(tmp_path / "cal.yaml").get("hand-eye") is not None
