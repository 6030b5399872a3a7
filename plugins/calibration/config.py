"""Parameters of the built-in calibrations (a light module: pydantic and numpy only, so that
``autobiopsy validate`` and ``autobiopsy plugins`` import nothing heavy).

Positions are in the robot base frame B, metres; angles in radians.
"""

from __future__ import annotations

from pydantic import Field

from autobiopsy.model import Config

__all__ = ["HandEyeConfig", "ProbeConfig"]

_Vec3 = tuple[float, float, float]


class HandEyeConfig(Config):
    """Camera hand-eye calibration (``T_E^C``) with a ChArUco board on the table.

    Attributes:
        board_center_m: where the board lies (its centre, B); in simulation the world's board.
        views: camera poses to visit (at least ``min_views`` must be usable).
        min_views: fewest usable views for a result (``CalibrationError`` below).
        distance_m: camera-to-board distance of the views.
        tilt_rad: how far the views tilt away from straight above the board.
        min_corners: fewest ChArUco corners for a view to be used.
        squares, square_m, marker_m, dictionary: the board (must match the printed one).
    """

    board_center_m: _Vec3 = (0.50, -0.40, 0.0)
    views: int = Field(default=12, ge=1, le=100)
    min_views: int = Field(default=10, ge=3, le=100)
    distance_m: float = Field(default=0.32, gt=0.05, le=1.5)
    tilt_rad: float = Field(default=0.30, ge=0.0, le=0.8)
    min_corners: int = Field(default=8, ge=4)
    squares: tuple[int, int] = (7, 5)
    square_m: float = Field(default=0.030, gt=0)
    marker_m: float = Field(default=0.022, gt=0)
    dictionary: str = "DICT_5X5_100"


class ProbeConfig(Config):
    """Probe calibration (``T_E^U``) with a point target (a bead) imaged from several poses.

    Attributes:
        bead_guess_m: roughly where the bead is (B): the probe is aimed there; the solver
            finds the bead's true position itself (it is not taken from here).
        search_m: half-width of the elevation search that centres the bead in the slice.
        views: probe poses to image the bead from; min_views: fewest usable ones.
        tilt_rad: largest rocking/tilting of the probe about the bead (poses must vary in
            rotation: a point seen in a plane does not fix the transform from translations).
        min_contrast: a bead pixel must be this many times brighter than the image median.
    """

    bead_guess_m: _Vec3 = (0.60, 0.02, 0.0)
    search_m: float = Field(default=0.004, ge=0.0, le=0.02)
    views: int = Field(default=12, ge=1, le=100)
    min_views: int = Field(default=10, ge=3, le=100)
    tilt_rad: float = Field(default=0.25, ge=0.0, le=0.6)
    min_contrast: float = Field(default=3.0, gt=1.0)
