"""Parameters of the built-in calibrations (a light module: pydantic and numpy only, so that
``autobiopsy validate`` and ``autobiopsy plugins`` import nothing heavy).

Positions are in the robot base frame B, metres; angles in radians.
"""

from __future__ import annotations

from pydantic import Field, model_validator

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
        beads_m: roughly where the beads are (B): the probe is aimed at each in turn and a
            bead is searched near its expected pixel; the solver finds their positions itself.
            Two or more at different depths: with one depth the probe's tilt about its
            lateral axis is not observable.
        depths_m: each bead's depth below the skin (the probe face is put that far above).
        lateral_m: the bead's lateral positions in the image (U x: -, 0, +).
        views: probe poses to image the bead from; min_views: fewest usable ones.
        tilt_rad: largest rocking/tilting of the probe about the bead (poses must vary in
            rotation: a point seen in a plane does not fix the transform from translations).
        sweep_m, sweep_steps: each view sweeps the probe across the bead along the elevation
            axis from -sweep_m to +sweep_m in this many frames (the bead's elevation is the
            midpoint of where it appears and disappears).
        dwell_s: the probe rests this long at each sweep position before its frame is taken
            (longer than the ultrasound stream's latency: the frame then shows the probe at
            rest where the arm reports it, whatever the time offset).
        window_px: half-size of the search window around the bead's expected pixel.
        min_contrast: a bead must be this many times brighter than the image median.
    """

    beads_m: list[_Vec3] = Field(default_factory=lambda: [(0.68, -0.16, 0.163),
                                                          (0.68, -0.13, 0.129)], min_length=1)
    depths_m: list[float] = Field(default_factory=lambda: [0.025, 0.060], min_length=1)
    lateral_m: float = Field(default=0.025, ge=0.0, le=0.04)
    views: int = Field(default=16, ge=1, le=100)
    min_views: int = Field(default=10, ge=3, le=100)
    tilt_rad: float = Field(default=0.30, ge=0.0, le=0.6)
    sweep_m: float = Field(default=0.004, gt=0.0, le=0.02)
    sweep_steps: int = Field(default=17, ge=5, le=81)
    dwell_s: float = Field(default=0.08, ge=0.0, le=2.0)
    window_px: int = Field(default=60, ge=5, le=512)
    min_contrast: float = Field(default=2.0, gt=1.0)

    @model_validator(mode="after")
    def _one_depth_per_bead(self) -> ProbeConfig:
        if len(self.depths_m) != len(self.beads_m):
            raise ValueError(f"depths_m has {len(self.depths_m)} values for "
                             f"{len(self.beads_m)} beads_m")
        return self
