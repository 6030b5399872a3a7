"""Calibrations of the rig, plugins of the ``calibration`` kind (``autobiopsy calibrate``)."""
