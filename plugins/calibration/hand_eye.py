"""Camera hand-eye calibration (``T_E^C``) with a ChArUco board fixed on the table.

The arm moves the camera through views of the board (``HandEyeConfig.views`` poses around
the board centre, tilted and rolled so that the flange rotations span more than one axis, as
the AX = XB problem needs); each view's ChArUco corners (``cv2.aruco.CharucoDetector``) give
the board pose in the camera (``cv2.solvePnP``, the device's intrinsics, no distortion);
``cv2.calibrateHandEye`` (Tsai) gives a first ``T_E^C`` from the flange poses the arm reports;
a non-linear least-squares refinement (``scipy.optimize.least_squares``) then adjusts
``T_E^C`` and the board pose in B together to minimise every view's corner reprojection
error, in pixels.

Residuals: ``reprojection_rms_px`` (with the nominal ``T_E^C``, the board pose fitted alone;
then with the calibrated one) and ``board_spread_mm`` (RMS distance of the per-view board
positions ``T_B^E · T_E^C · T_C^T`` from their mean: zero for a perfect ``T_E^C``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from autobiopsy import transforms as tf
from autobiopsy.calibration.apply import nominal_tool
from autobiopsy.calibration.model import CalibrationResult, Views
from autobiopsy.context import BuildContext
from autobiopsy.devices import Arm, DepthCamera
from autobiopsy.plugins.calibration.common import (
    FloatArray,
    from_vec,
    move_probe,
    need_views,
    rotation_deg,
    to_vec,
)
from autobiopsy.plugins.calibration.config import HandEyeConfig
from autobiopsy.stages import Calibrator, Controller

if TYPE_CHECKING:
    from autobiopsy.engine.rig import Rig

__all__ = ["BoardView", "HandEyeCalibrator", "detect_board", "solve_hand_eye"]


@dataclass(frozen=True)
class BoardView:
    """One usable view: the flange pose ``T_B_E`` (4, 4), the detected corners (N, 2) px,
    their board points (N, 3) m, the intrinsics K and the board pose ``T_C_T`` from PnP."""

    T_B_E: FloatArray
    pixels: FloatArray
    points: FloatArray
    K: FloatArray
    T_C_T: FloatArray


def _board(cfg: HandEyeConfig) -> Any:
    import cv2

    return cv2.aruco.CharucoBoard(tuple(cfg.squares), cfg.square_m, cfg.marker_m,
                                  cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco,
                                                                            cfg.dictionary)))


def detect_board(rgb: np.ndarray, K: FloatArray, board: Any, min_corners: int
                 ) -> tuple[FloatArray, FloatArray, FloatArray] | str:
    """ChArUco corners of ``board`` in the colour image ``rgb``: (pixels (N, 2), board
    points (N, 3) m, ``T_C_T`` (4, 4) from ``solvePnP``), or why the view is unusable."""
    import cv2

    grey = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(grey)
    n = 0 if ids is None else len(ids)
    if n < min_corners:
        return f"{n} ChArUco corners < {min_corners}"
    pixels = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    points = np.asarray(board.getChessboardCorners(), dtype=np.float64)[
        np.asarray(ids).ravel()]
    ok, rvec, tvec = cv2.solvePnP(points, pixels, np.asarray(K, dtype=np.float64), None,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return "solvePnP failed"
    R, _ = cv2.Rodrigues(rvec)
    return pixels, points, tf.make(R, np.asarray(tvec).ravel())


def _project(K: FloatArray, T_C_T: FloatArray, points: FloatArray) -> FloatArray:
    P = points @ T_C_T[:3, :3].T + T_C_T[:3, 3]
    z = np.maximum(P[:, 2], 1e-6)
    return np.column_stack([K[0, 0] * P[:, 0] / z + K[0, 2], K[1, 1] * P[:, 1] / z + K[1, 2]])


def _reprojection(views: list[BoardView], T_E_C: FloatArray, T_B_T: FloatArray) -> FloatArray:
    out = []
    for v in views:
        T_C_T = tf.inverse(v.T_B_E @ T_E_C) @ T_B_T
        out.append((_project(v.K, T_C_T, v.points) - v.pixels).ravel())
    return np.concatenate(out)


def _rms(r: FloatArray) -> float:
    return float(np.sqrt(np.mean(r.reshape(-1, 2) ** 2) * 2.0))


def _fit_board(views: list[BoardView], T_E_C: FloatArray) -> tuple[FloatArray, float]:
    """The board pose in B that best explains every view for a fixed ``T_E_C``, and the
    RMS reprojection error (px)."""
    from scipy.optimize import least_squares

    T0 = views[0].T_B_E @ T_E_C @ views[0].T_C_T
    sol = least_squares(lambda x: _reprojection(views, T_E_C, from_vec(x)), to_vec(T0),
                        method="lm")
    T_B_T = from_vec(sol.x)
    return T_B_T, _rms(_reprojection(views, T_E_C, T_B_T))


def _spread_mm(views: list[BoardView], T_E_C: FloatArray) -> float:
    origins = np.array([(v.T_B_E @ T_E_C @ v.T_C_T)[:3, 3] for v in views])
    return float(np.sqrt(np.mean(np.sum((origins - origins.mean(axis=0)) ** 2, axis=1))) * 1e3)


def solve_hand_eye(views: list[BoardView],
                   guess: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """``(T_E_C, T_B_T)``: Tsai's closed form (``cv2.calibrateHandEye``) refined by least
    squares over all views' reprojection errors (pixels); with ``guess`` (a ``T_E_C``, e.g.
    the CAD value) the refinement also starts from there and the solution with the smaller
    reprojection error is kept (with few views Tsai's start can lie in another basin)."""
    import cv2
    from scipy.optimize import least_squares

    R_g2b = [v.T_B_E[:3, :3] for v in views]
    t_g2b = [v.T_B_E[:3, 3] for v in views]
    R_t2c = [v.T_C_T[:3, :3] for v in views]
    t_t2c = [v.T_C_T[:3, 3] for v in views]
    R, t = cv2.calibrateHandEye(R_g2b, t_g2b, R_t2c, t_t2c, method=cv2.CALIB_HAND_EYE_TSAI)
    starts = [tf.make(tf.orthonormalize(R), np.asarray(t).ravel())]
    if guess is not None:
        starts.append(np.asarray(guess, dtype=float))

    def residual(x: FloatArray) -> FloatArray:
        return _reprojection(views, from_vec(x[:6]), from_vec(x[6:]))

    best = None
    for T_E_C0 in starts:
        T_B_T0, _ = _fit_board(views, T_E_C0)
        sol = least_squares(residual, np.concatenate([to_vec(T_E_C0), to_vec(T_B_T0)]),
                            method="lm")
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None
    return from_vec(best.x[:6]), from_vec(best.x[6:])


class HandEyeCalibrator(Calibrator):
    """``T_E^C`` from views of a ChArUco board (see the module docstring)."""

    measures = "hand-eye"

    def __init__(self, config: HandEyeConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self.config: HandEyeConfig = config

    def view_poses(self) -> list[FloatArray]:
        """The camera poses ``T_B_C`` (4, 4) to visit: one straight above the board centre,
        the others tilted by ``tilt_rad`` (alternately full and 60 %) at evenly spread
        azimuths, each rolled about its optical axis by ±0.35 rad in turn."""
        cfg = self.config
        c = np.asarray(cfg.board_center_m, dtype=float)
        out = []
        for k in range(cfg.views):
            if k == 0:
                theta, phi, roll = 0.0, 0.0, 0.0
            else:
                phi = 2 * np.pi * (k - 1) / max(cfg.views - 1, 1)
                theta = cfg.tilt_rad * (1.0 if k % 2 else 0.6)
                roll = 0.35 if k % 4 in (1, 2) else -0.35
            eye = c + cfg.distance_m * np.array([np.sin(theta) * np.cos(phi),
                                                 np.sin(theta) * np.sin(phi), np.cos(theta)])
            right = tf.rotz(roll) @ np.array([1.0, 0.0, 0.0])
            out.append(tf.look_at(eye, c, right))
        return out

    def collect(self, arm: Arm, camera: DepthCamera, controller: Controller,
                log: logging.Logger) -> tuple[list[BoardView], list[str]]:
        """Visit :meth:`view_poses` and keep the views whose board is found."""
        cfg = self.config
        board = _board(cfg)
        tool = arm.tool  # the model the controller moves with
        views: list[BoardView] = []
        reasons: list[str] = []
        for k, T_B_C in enumerate(self.view_poses()):
            T_B_U = T_B_C @ tf.inverse(tool.T_E_C.matrix) @ tool.T_E_U.matrix
            why = move_probe(controller, arm, T_B_U, False, log, f"view {k}")
            if why is not None:
                log.warning("hand-eye calibration: %s", why)
                reasons.append(why)
                continue
            T_B_E = np.asarray(arm.state().flange_pose.matrix, dtype=float)
            capture = camera.capture()
            K = np.asarray(capture.intrinsics, dtype=float)
            found = detect_board(capture.rgb, K, board, cfg.min_corners)
            if isinstance(found, str):
                log.warning("hand-eye calibration: view %d: %s", k, found)
                reasons.append(f"view {k}: {found}")
                continue
            pixels, points, T_C_T = found
            views.append(BoardView(T_B_E, pixels, points, K, T_C_T))
            log.info("hand-eye view %d: %d corners", k, len(pixels))
        return views, reasons

    def calibrate(self, rig: Rig, log: logging.Logger) -> CalibrationResult:
        """Collect the views, solve, and report (see the module docstring)."""
        arm: Arm = rig.one("arm")
        camera: DepthCamera = rig.one("camera")
        controller: Controller = rig.one("controller")
        views, reasons = self.collect(arm, camera, controller, log)
        need_views("hand-eye", len(views), self.config.min_views, reasons)
        T_E_C_nom = np.asarray(nominal_tool(arm).T_E_C.matrix, dtype=float)
        _, rms_before = _fit_board(views, T_E_C_nom)
        T_E_C, T_B_T = solve_hand_eye(views, guess=T_E_C_nom)
        rms_after = _rms(_reprojection(views, T_E_C, T_B_T))
        return CalibrationResult(
            kind="hand-eye", method="hand-eye", T_E_C=T_E_C,
            residual_before={"reprojection_rms_px": rms_before,
                             "board_spread_mm": _spread_mm(views, T_E_C_nom)},
            residual_after={"reprojection_rms_px": rms_after,
                            "board_spread_mm": _spread_mm(views, T_E_C)},
            views=Views(used=len(views), rejected=len(reasons), reasons=reasons),
            extra={"change_mm": float(np.linalg.norm(T_E_C[:3, 3] - T_E_C_nom[:3, 3]) * 1e3),
                   "change_deg": rotation_deg(T_E_C, T_E_C_nom),
                   "board_origin_b_m": [float(v) for v in T_B_T[:3, 3]]})
