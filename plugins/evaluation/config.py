"""Parameters of the evaluators, in a module of their own: ``autobiopsy validate`` imports
these without SciPy or OpenCV."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from autobiopsy.model import Config


class GroundTruthConfig(Config):
    """Parameters of the ground-truth evaluator.

    Attributes:
        max_match_m: the largest distance from an estimated lesion's centroid to a true
            lesion's centre at which the two may be matched, metres; an estimate farther
            than this from every true lesion is a false lesion.
    """

    max_match_m: float = Field(default=0.015, gt=0, le=0.1)


class UsNeedleConfig(Config):
    """Parameters of the image-based needle evaluator (lengths in metres, angles in radians).

    Attributes:
        corridor_m: half-width of the band around the expected needle line that is searched.
        margin_m: the band starts this far before the skin entry point (along the line).
        overshoot_m: the band ends this far beyond the planned target.
        max_angle_rad: largest angle between the found and the expected needle direction.
        ridge_sigma_m: SD of the ridge filter across the line (about the needle echo's
            half-width when it is thinnest).
        ridge_scales: ridge filters at SD ``ridge_sigma_m`` × 1, 2, 4, … (this many): the
            needle's echo is broader where it is oblique to the beam.
        ridge_length_m: length the ridge filter averages along the line.
        threshold_mad: candidates respond this many robust SDs (1.4826 · MAD) above the
            corridor's median response.
        inlier_m: RANSAC inlier distance from the line.
        ransac_iterations: RANSAC trials per frame.
        max_gap_m: largest gap along the line inside one run of needle pixels.
        side_m: distance beside the line at which the local background is taken.
        min_length_m: shortest run of needle pixels that counts as the needle being visible.
        max_wiggle_m: largest RMS distance of the centreline from a straight line for it to
            count as the needle (the needle is straight to a tenth of a millimetre over a
            few centimetres; a chain of speckle grains is not).
    """

    corridor_m: float = Field(default=0.006, gt=0, le=0.05)
    margin_m: float = Field(default=0.005, ge=0, le=0.05)
    overshoot_m: float = Field(default=0.015, ge=0, le=0.05)
    max_angle_rad: float = Field(default=float(np.deg2rad(8.0)), gt=0, le=float(np.pi / 4))
    ridge_sigma_m: float = Field(default=0.0005, gt=0, le=0.005)
    ridge_scales: int = Field(default=2, ge=1, le=4)
    ridge_length_m: float = Field(default=0.004, gt=0, le=0.03)
    threshold_mad: float = Field(default=3.5, gt=0, le=50)
    inlier_m: float = Field(default=0.0006, gt=0, le=0.005)
    ransac_iterations: int = Field(default=300, ge=1, le=10000)
    max_gap_m: float = Field(default=0.003, gt=0, le=0.05)
    side_m: float = Field(default=0.003, gt=0, le=0.02)
    min_length_m: float = Field(default=0.010, gt=0, le=0.1)
    max_wiggle_m: float = Field(default=0.0003, gt=0, le=0.005)
