"""Parameters of the ``multi-sweep`` scan planner and its bounds, in a module of their own:
``autobiopsy validate`` imports them without SciPy."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from autobiopsy.model import Config

MAX_SWEEPS = 50  # sweeps n of one plan
MAX_POSES_PER_SWEEP = 500  # poses m of one sweep
MIN_SPACING_M = 0.001  # closest sweep lines
MIN_STEP_M = 0.0005  # closest poses along a sweep


class MultiSweepConfig(Config):
    """Parameters of ``multi-sweep`` (metres, radians).

    Attributes:
        sweeps: number of sweeps n; None: as many as ``sweep_spacing_m`` fits.
        sweep_spacing_m: distance between sweep lines when ``sweeps`` is None.
        poses_per_sweep: poses m per sweep; None: one every ``step_m`` along each sweep.
        step_m: distance between poses when ``poses_per_sweep`` is None.
        sweep_axis: sweep direction: the base ``y`` (default; with ``image_plane: across``
            this is the paper's orientation equation with ``y_global``) or ``x`` axis
            projected onto the patch plane, or the patch's ``principal`` in-plane axis (its
            sign and, on a roundish patch, its direction can change with noise).
        image_plane: ``across`` the sweep (probe moves along its elevation) or ``along`` it.
        edge_margin_m: keep poses this far inside the patch's extent (both directions).
        smoothing_radius_m: neighbourhood radius of the surface interpolation.
        max_tilt_rad: largest angle between a probe axis and the patch's mean inward normal.
        min_extent_m: shortest acceptable sweep length.
        serpentine: alternate the direction of consecutive sweeps (else all along +a1).
    """

    sweeps: int | None = Field(
        default=None, ge=1, le=MAX_SWEEPS,
        description=f"number of sweeps n (None: as many as sweep_spacing_m fits). At most "
                    f"{MAX_SWEEPS}: one every 3 mm across a 15 cm liver patch; more is a typo "
                    f"that would plan hours of scanning.")
    sweep_spacing_m: float = Field(
        default=0.03, ge=MIN_SPACING_M, le=0.2,
        description="distance between sweep lines, m. At least 1 mm (about the slice "
                    "thickness: closer sweeps image the same tissue) and at most 0.2 m (wider "
                    "than any abdominal patch).")
    poses_per_sweep: int | None = Field(
        default=None, ge=1, le=MAX_POSES_PER_SWEEP,
        description=f"poses m per sweep (None: one every step_m). At most "
                    f"{MAX_POSES_PER_SWEEP}: one every 0.5 mm along a 25 cm sweep.")
    step_m: float = Field(
        default=0.004, ge=MIN_STEP_M, le=0.2,
        description="distance between poses along a sweep, m. At least 0.5 mm (below the "
                    "1–3 mm slice thickness nothing new is imaged, and a tiny step would plan "
                    "millions of poses) and at most 0.2 m.")
    sweep_axis: Literal["principal", "x", "y"] = "y"
    image_plane: Literal["across", "along"] = "across"
    edge_margin_m: float = Field(default=0.0, ge=0.0)
    smoothing_radius_m: float = Field(default=0.012, gt=0.0)
    max_tilt_rad: float = Field(default=0.6, gt=0.0, lt=np.pi / 2)
    min_extent_m: float = Field(default=0.005, gt=0.0)
    serpentine: bool = True
