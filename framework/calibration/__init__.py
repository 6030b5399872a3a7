"""Calibrating the rig: the records of a calibration, the calibration file a profile points
to (``calibration: FILE``), and applying it to the rig (:mod:`autobiopsy.calibration.apply`).

The calibrations themselves are plugins of the ``calibration`` kind
(:class:`autobiopsy.stages.Calibrator`); ``autobiopsy calibrate KIND PROFILE`` runs one.
This package imports only light modules at its top (the model); the file and apply modules
are imported where used.
"""

from autobiopsy.calibration.model import (
    KIND_NAMES,
    CalibrationFile,
    CalibrationKind,
    CalibrationResult,
    GuideFit,
    Views,
)

__all__ = ["KIND_NAMES", "CalibrationFile", "CalibrationKind", "CalibrationResult", "GuideFit",
           "Views"]
