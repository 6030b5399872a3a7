"""Registers the calibrations (entry point ``autobiopsy.plugins``): each a component of the
``calibration`` kind, named after what it measures (``autobiopsy calibrate hand-eye ...``).
Factories are references resolved on first use (OpenCV, SciPy are imported only then)."""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec

_CFG = "autobiopsy.plugins.calibration.config"


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """The calibrations."""
    return [
        ComponentSpec(kind="calibration", name="hand-eye", config=f"{_CFG}:HandEyeConfig",
                      factory="autobiopsy.plugins.calibration.hand_eye:HandEyeCalibrator",
                      summary="camera T_E^C: ChArUco board, cv2.calibrateHandEye + "
                              "reprojection refinement"),
        ComponentSpec(kind="calibration", name="probe", config=f"{_CFG}:ProbeConfig",
                      factory="autobiopsy.plugins.calibration.probe:ProbeCalibrator",
                      summary="probe T_E^U: a bead imaged from >= 10 poses, least squares"),
        ComponentSpec(kind="calibration", name="guide",
                      config="autobiopsy.plugins.calibration.guide:GuideConfig",
                      factory="autobiopsy.plugins.calibration.guide:make_guide_calibrator",
                      summary="needle guide: 30-40 deg sweep, entry pixel regression, offset"),
        ComponentSpec(kind="calibration", name="time-offset",
                      config="autobiopsy.plugins.calibration.time_offset:TimeOffsetConfig",
                      factory="autobiopsy.plugins.calibration.time_offset:"
                              "make_time_offset_calibrator",
                      summary="US frame latency: probe swayed over a target, lifted points "
                              "agree"),
    ]
