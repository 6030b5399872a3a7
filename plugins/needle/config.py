"""Parameters of the ``ings`` needle planner, in a module of their own: ``autobiopsy validate``
imports them without SciPy."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from autobiopsy.model import Config


class IngsConfig(Config):
    """Parameters of ``ings`` (metres, radians).

    Attributes:
        yaw: how the probe is turned about its axis: ``reference`` (the paper's scan equation
            with ``reference_y``) or ``lesion`` (x towards the lesion's off-axis offset).
        reference_y: the base-frame reference axis of the orientation equation.
        flip: turn the probe 180° about its axis, putting the guide on the other side.
        min_offset_m: with ``yaw: lesion``, offsets below this fall back to ``reference``.
        smoothing_radius_m: neighbourhood radius of the skin-surface interpolation.
        max_patch_distance_m: the chosen probe point must be this close to a patch point (the
            lesion must lie under the scanned patch).
        require_in_image: the target must lie inside the probe's imaged sector, so the needle
            can be seen reaching it.
        alternatives: when the paper's probe pose cannot reach the lesion, try others (turned
            about the probe axis, moved along the skin) before giving up.
        max_shift_m, shift_step_m: how far and in what steps the probe may move along the skin
            (along its image's lateral axis) for another pose.
        yaw_steps_deg: turns about the probe axis tried for another pose (each both ways).
    """

    yaw: Literal["reference", "lesion"] = "reference"
    reference_y: tuple[float, float, float] = (0.0, 1.0, 0.0)
    flip: bool = False
    min_offset_m: float = Field(default=0.002, ge=0.0)
    smoothing_radius_m: float = Field(default=0.012, gt=0.0)
    max_patch_distance_m: float = Field(default=0.02, gt=0.0)
    require_in_image: bool = True
    alternatives: bool = True
    max_shift_m: float = Field(default=0.03, ge=0.0, le=0.1)
    shift_step_m: float = Field(default=0.005, gt=0.0, le=0.05)
    yaw_steps_deg: tuple[float, ...] = Field(default=(30.0, 60.0, 90.0), max_length=12)

    @model_validator(mode="after")
    def _reference(self) -> IngsConfig:
        if float(np.linalg.norm(self.reference_y)) < 1e-9:
            raise ValueError("reference_y must not be zero")
        return self
