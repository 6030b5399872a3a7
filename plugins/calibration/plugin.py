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
    ]
