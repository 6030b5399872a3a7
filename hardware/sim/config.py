"""Parameters of the simulated rig's components (world, arm, camera, needle guide,
ultrasound), in a module of their own: ``autobiopsy validate`` imports these without PyBullet
or OpenCV. Units: metres, radians, seconds."""

from __future__ import annotations

from typing import Any

from pydantic import ConfigDict, Field, field_validator, model_validator

from autobiopsy.hardware.sim import robot_urdf
from autobiopsy.hardware.sim.calibration_targets import CalibrationTargets
from autobiopsy.hardware.sim.contact import ContactConfig
from autobiopsy.hardware.sim.error_model import ErrorModel, parse
from autobiopsy.hardware.sim.needle_forces import NeedleForceConfig
from autobiopsy.hardware.sim.phantom import PhantomConfig, random_layout
from autobiopsy.model import Config
from autobiopsy.tool import ToolModel


class BModeSettings(Config):
    """Imaging parameters of the simulated scanner (not error terms: those are in
    :class:`~autobiopsy.hardware.sim.error_model.UltrasoundNoise`).

    Attributes:
        frequency_mhz: centre frequency (C5-2: 2–5 MHz), used for attenuation.
        n_lines: scan lines across the sector.
        n_samples: samples per line over the probe's imaging depth.
        tissue_decimation: (lines, samples) step of the coarser grid on which tissue,
            attenuation and displacement are sampled (they vary slowly; speckle does not).
        elevation_samples: tissue sample levels across the slice thickness (partial volume).
        in_plane_supersampling: two tissue samples per level and coarse node, a quarter cell
            either side (anti-aliased boundaries; doubles the tissue queries).
        uniform_block: (lines, samples) of coarse nodes per block of the adaptive tissue
            sampling: the tissue is first queried at the block corners only, and blocks whose
            corners all agree (same label, echogenicity and attenuation at every elevation
            level) and that no target given to ``render`` reaches are filled without further
            queries. A structure that fits between the corners of a block (≈ 10 mm lateral
            × 3 mm axial at 10 cm depth by default) is seen only if it is given as a target.
            (1, 1) or (0, 0): query every node.
        axial_psf_sd_m: axial PSF standard deviation (resolution 0.4–0.7 mm at 3.5 MHz).
        lateral_psf_sd_m: lateral PSF standard deviation at ``focus_depth_m``; constant in
            angle, so it grows with depth like a diverging beam.
        focus_depth_m: depth at which the lateral PSF has ``lateral_psf_sd_m``.
        speckle_voxel_m: edge of the scatterer voxels (one complex scatterer per voxel).
        tgc_db_cm_mhz: attenuation the time-gain compensation undoes (0.3: between the
            agar block, 0.2, and the mannequin tissue, 0.5).
        dynamic_range_db: log-compression range mapped to 0–255.
        tissue_level_db: mean power of unit-echogenicity tissue relative to white, dB.
        gel_depth_m: on coupled lines, air this close to the face counts as coupling gel
            (half of it without a contact model; with one, beyond the face's recess).
        target_echogenicity: if set, replaces the echogenicity of lesion labels (≥ 10):
            above 1 hyperechoic (foam), below 1 hypoechoic. None: the tissue function's value.
        needle_echogenicity: amplitude of the needle's echo where the beam meets it at right
            angles (relative to tissue 1).
        needle_specular_width_rad: angular width (SD) of the needle's specular lobe: the
            echo falls off as the beam's angle to the needle's normal grows.
        needle_diffuse_fraction: share of the perpendicular echo the needle still returns far
            off the specular direction (surface roughness, reverberation in the shaft).
        elevation_aperture_m: the array's elevation aperture D (its lens focuses the slice).
        elevation_focus_m: depth of the elevation (lens) focus F. The slice's elevation
            beam is Gaussian: FWHM 1.02·λ·F/D at the focus, widening by √2 at
            ±3.54·λ·(F/D)² (half the depth of field); the needle's echo falls with its
            elevational offset over that width.
        needle_radius_m: apparent half-width of the needle echo in the plane.
        needle_shadow: share of the beam amplitude the needle blocks behind it (acoustic
            shadow; the needle is thinner than the slice, so less than 1).
        clutter_cell_m: cell size of the fixed echo-clutter field (bright blobs).
        clutter_probability: share of cells holding a bright blob.
    """

    model_config = ConfigDict(frozen=True)

    frequency_mhz: float = Field(default=3.5, gt=0)
    n_lines: int = Field(default=128, ge=8, le=1024)
    n_samples: int = Field(default=512, ge=16, le=4096)
    tissue_decimation: tuple[int, int] = (2, 4)
    elevation_samples: int = Field(default=2, ge=1, le=9)
    in_plane_supersampling: bool = True
    uniform_block: tuple[int, int] = (4, 4)
    axial_psf_sd_m: float = Field(default=0.00035, gt=0)
    lateral_psf_sd_m: float = Field(default=0.0010, gt=0)
    focus_depth_m: float = Field(default=0.050, ge=0)
    speckle_voxel_m: float = Field(default=0.0002, gt=0)
    tgc_db_cm_mhz: float = Field(default=0.3, ge=0)
    dynamic_range_db: float = Field(default=50.0, gt=0)
    tissue_level_db: float = Field(default=-25.0, le=0)
    gel_depth_m: float = Field(default=0.003, ge=0)
    target_echogenicity: float | None = Field(default=None, ge=0)
    needle_echogenicity: float = Field(default=16.0, ge=0)
    needle_specular_width_rad: float = Field(default=0.14, gt=0, le=3.2)
    needle_diffuse_fraction: float = Field(default=0.5, ge=0, le=1)
    elevation_aperture_m: float = Field(default=0.013, gt=0, le=0.05)
    elevation_focus_m: float = Field(default=0.065, gt=0, le=0.3)
    needle_radius_m: float = Field(default=0.0006, gt=0)
    needle_shadow: float = Field(default=0.5, ge=0, le=1)
    clutter_cell_m: float = Field(default=0.008, gt=0)
    clutter_probability: float = Field(default=0.08, ge=0, le=1)

    @model_validator(mode="after")
    def _grids(self) -> BModeSettings:
        dl, ds = self.tissue_decimation
        if dl < 1 or ds < 1 or self.n_lines % dl or self.n_samples % ds:
            raise ValueError(f"tissue_decimation {self.tissue_decimation} must divide "
                             f"(n_lines, n_samples) = ({self.n_lines}, {self.n_samples})")
        if min(self.uniform_block) < 0:
            raise ValueError(f"uniform_block {self.uniform_block} must not be negative")
        return self


class WorldConfig(Config):
    """The simulated world (``world: {plugin: pybullet, params: ...}`` in a profile).

    Attributes:
        gui: open the PyBullet window (default headless DIRECT).
        time_step_s: physics and control period (1 kHz).
        gravity_m_s2: gravity along -z.
        phantom: the mannequin, agar block and targets.
        phantom_seed: draws a randomised phantom layout (targets, their echogenicity, the
            abdomen's unevenness, the liver's depth, the atlas's scale and offset) within the
            ranges of :class:`~autobiopsy.hardware.sim.phantom.PhantomRanges`, separately from
            the run's seed; None (default): ``phantom`` as given.
        contact: probe–skin contact and compression.
        errors: the error model: ``perfect``, ``default`` or a mapping of overrides.
        needle_forces: the needle–tissue force model (puncture, cutting, friction) acting on
            the tissue and, through the guide, on the probe; ``enabled: false`` turns it off
            (``sim-perfect``).
        calibration: calibration targets set out in the world (a ChArUco board on the
            table, a bead in the tissue; :mod:`~autobiopsy.hardware.sim.calibration_targets`);
            none by default.
        tool: the nominal tool (CAD ``T_E_U``, ``T_E_C``); default
            :func:`~autobiopsy.hardware.sim.robot_urdf.sim_tool`.
        base_position_m: robot base position in PyBullet's world frame.
        base_yaw_rad: robot base yaw in PyBullet's world frame.
        home_q: the arm's initial (and home) joint positions, rad.
        position_gain, velocity_gain: PyBullet POSITION_CONTROL gains of the arm's joint
            position servo (and of holding a position).
        solver_iterations: PyBullet constraint-solver iterations per step (the joint motors
            are constraints; fewer is faster, 20 keeps the position servo stiff).
    """

    model_config = ConfigDict(arbitrary_types_allowed=True)

    gui: bool = False
    time_step_s: float = Field(default=1e-3, gt=0, le=0.01)
    gravity_m_s2: float = Field(default=9.81, ge=0)
    phantom: PhantomConfig = Field(default_factory=PhantomConfig)
    phantom_seed: int | None = Field(default=None, ge=0, le=2**63 - 1)
    contact: ContactConfig = Field(default_factory=ContactConfig)
    errors: ErrorModel = Field(default_factory=ErrorModel)
    needle_forces: NeedleForceConfig = Field(default_factory=NeedleForceConfig)
    calibration: CalibrationTargets = Field(default_factory=CalibrationTargets)
    tool: ToolModel = Field(default_factory=robot_urdf.sim_tool)
    base_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    base_yaw_rad: float = 0.0
    home_q: tuple[float, float, float, float, float, float, float] = tuple(  # type: ignore[assignment]
        float(v) for v in robot_urdf.HOME_Q)
    position_gain: float = Field(default=0.3, gt=0, le=1)
    velocity_gain: float = Field(default=1.0, gt=0, le=2)
    solver_iterations: int = Field(default=20, ge=1, le=200)

    @field_validator("errors", mode="before")
    @classmethod
    def _parse_errors(cls, value: Any) -> ErrorModel:
        return parse(value)

    @model_validator(mode="after")
    def _draw_phantom(self) -> WorldConfig:
        if self.phantom_seed is not None:
            self.phantom = random_layout(self.phantom, self.phantom_seed)
        return self


class SimArmConfig(Config):
    """Parameters of the simulated arm.

    Attributes:
        workspace_lower_m, workspace_upper_m: box (base frame) the flange and the probe must
            stay in.
        velocity_limit_scale: joint speeds above this share of the iiwa 7 limits stop the arm.
        limit_tolerance_rad: reached positions may overshoot a joint limit by this much.
        gravity_compensation: add PyBullet's g(q) to torque commands (default False: the
            controller compensates gravity itself).
    """

    workspace_lower_m: tuple[float, float, float] = (-0.9, -0.9, 0.05)
    workspace_upper_m: tuple[float, float, float] = (0.95, 0.9, 1.4)
    velocity_limit_scale: float = Field(default=1.0, gt=0, le=2)
    limit_tolerance_rad: float = Field(default=0.005, ge=0)
    gravity_compensation: bool = False


class SimCameraConfig(Config):
    """Parameters of the simulated depth camera (D435i colour-aligned stream defaults).

    Attributes:
        width, height: image size in pixels.
        fx, fy: focal lengths in pixels; cx, cy: principal point in pixels (pixel centres at
            integer coordinates).
        near_m, far_m: render clipping planes, metres.
        min_depth_m, max_depth_m: working range of the depth sensor; outside it depth is 0.
        light_direction: direction towards the light, base frame (for shading).
        ambient, diffuse, specular: TinyRenderer light coefficients.
    """

    width: int = Field(default=640, ge=16, le=1920)
    height: int = Field(default=480, ge=16, le=1080)
    fx: float = Field(default=615.0, gt=0)
    fy: float = Field(default=615.0, gt=0)
    cx: float = 320.0
    cy: float = 240.0
    near_m: float = Field(default=0.05, gt=0)
    far_m: float = Field(default=3.0, gt=0)
    min_depth_m: float = Field(default=0.28, ge=0)
    max_depth_m: float = Field(default=3.0, gt=0)
    light_direction: tuple[float, float, float] = (0.3, -0.2, 1.0)
    ambient: float = Field(default=0.75, ge=0, le=1)
    diffuse: float = Field(default=0.3, ge=0, le=1)
    specular: float = Field(default=0.0, ge=0, le=1)

    @model_validator(mode="after")
    def _ranges(self) -> SimCameraConfig:
        if self.far_m <= self.near_m:
            raise ValueError(f"far_m ({self.far_m}) must exceed near_m ({self.near_m})")
        if self.max_depth_m <= self.min_depth_m:
            raise ValueError(f"max_depth_m ({self.max_depth_m}) must exceed min_depth_m "
                             f"({self.min_depth_m})")
        return self


class SimNeedleConfig(Config):
    """Parameters of the simulated guide.

    Attributes:
        angle_speed_rad_s: guide rotation speed.
        insertion_speed_m_s: needle insertion/retraction speed.
        update_period_s: simulated time between needle pose updates during a move.
    """

    angle_speed_rad_s: float = Field(default=1.0, gt=0, le=20)
    insertion_speed_m_s: float = Field(default=0.01, gt=0, le=0.2)
    update_period_s: float = Field(default=0.01, gt=0, le=0.5)


class SimUltrasoundConfig(Config):
    """Parameters of the simulated scanner.

    Attributes:
        shape_px: image (height, width) in pixels (paper: 512 × 512).
        spacing_mm: pixel size (Sx lateral, Sy axial), millimetres (Telemed SDK: 0.2, 0.2).
        imaging: image formation parameters (frequency, PSF, TGC, dynamic range, target
            echogenicity override, ...); the error terms come from the world's error model.
    """

    shape_px: tuple[int, int] = (512, 512)
    spacing_mm: tuple[float, float] = (0.2, 0.2)
    imaging: BModeSettings = Field(default_factory=BModeSettings)
