"""The simulated rig's error model: every error source the paper names, seeded and
configurable. ``errors: perfect`` in a profile sets every term to zero (see :func:`perfect`).

Each default is justified, with its source, in ``docs/simulation.md``. Units: metres, radians,
newtons; dB where stated.
"""

from __future__ import annotations

from typing import Any

from pydantic import ConfigDict, Field

from autobiopsy.model import Config


class _Section(Config):
    model_config = ConfigDict(frozen=True)


class DepthNoise(_Section):
    """RealSense D435i-like depth error: σ_z = ``k_per_m`` · z², dropout at grazing angles.

    Attributes:
        k_per_m: depth noise coefficient (σ = k z²), 1/m.
        grazing_angle_rad: surfaces seen more obliquely than this return no depth.
        dropout_fraction: random share of pixels with no depth.
    """

    k_per_m: float = Field(default=0.004, ge=0)
    grazing_angle_rad: float = Field(default=1.31, gt=0, le=1.5708)
    dropout_fraction: float = Field(default=0.01, ge=0, le=1)


class Calibration(_Section):
    """A rigid calibration error: true transform = nominal · exp(random twist).

    Attributes:
        translation_sd_m: per-axis SD of the translation error.
        rotation_sd_rad: per-axis SD of the rotation error.
    """

    translation_sd_m: float = Field(default=0.0, ge=0)
    rotation_sd_rad: float = Field(default=0.0, ge=0)


class NeedleErrors(_Section):
    """Needle-guide and needle errors.

    Attributes:
        tilt_sd_rad: out-of-plane tilt of the guide (mechanical misalignment), SD per run.
        angle_offset_sd_rad: systematic in-plane guide angle offset (true − commanded: the
            guide's zero after homing and the encoder-to-guide mounting), SD, drawn once per
            run; what the guide calibration measures and the planner corrects.
        angle_sd_rad: in-plane guide angle error, SD per insertion (the random part).
        deflection_per_m: lateral tip deflection = coefficient · depth² (1/m).
    """

    tilt_sd_rad: float = Field(default=0.0087, ge=0)
    angle_offset_sd_rad: float = Field(default=0.0087, ge=0)
    angle_sd_rad: float = Field(default=0.0035, ge=0)
    deflection_per_m: float = Field(default=0.3, ge=0)


class UltrasoundNoise(_Section):
    """Image formation noise.

    Attributes:
        speckle: fully developed speckle from the scatterer field (False: no speckle).
        electronic_noise_db: additive noise floor below the peak, dB (None: none).
        echo_clutter: strength of bright reverberation/echo blobs (0: none), relative.
        latency_s: how late a frame arrives: a frame stamped at time t shows the probe where
            it was at t − ``latency_s`` (what the time-offset calibration measures), seconds.
    """

    speckle: bool = True
    electronic_noise_db: float | None = Field(default=-45.0, le=0)
    echo_clutter: float = Field(default=1.0, ge=0)
    latency_s: float = Field(default=0.05, ge=0, le=1.0)


class ErrorModel(_Section):
    """Every error source of the simulated rig.

    Attributes:
        depth: depth-camera noise and dropout.
        keypoint_placement_sd_m: SD of each colour marker's offset from the true landmark.
        camera_calibration: true ``T_E^C`` vs the nominal CAD value.
        probe_calibration: true ``T_E^U`` vs the nominal CAD value.
        tissue_compression: scale of target displacement under probe pressure (1 = physical,
            0 = rigid targets).
        needle: guide tilt, angle error and deflection.
        ultrasound: speckle and echo noise.
        force_noise_sd_n: SD of the measured contact force.
    """

    depth: DepthNoise = Field(default_factory=DepthNoise)
    keypoint_placement_sd_m: float = Field(default=0.004, ge=0)
    camera_calibration: Calibration = Field(
        default_factory=lambda: Calibration(translation_sd_m=0.002, rotation_sd_rad=0.005))
    probe_calibration: Calibration = Field(
        default_factory=lambda: Calibration(translation_sd_m=0.001, rotation_sd_rad=0.003))
    tissue_compression: float = Field(default=1.0, ge=0)
    needle: NeedleErrors = Field(default_factory=NeedleErrors)
    ultrasound: UltrasoundNoise = Field(default_factory=UltrasoundNoise)
    force_noise_sd_n: float = Field(default=0.1, ge=0)


def perfect() -> ErrorModel:
    """The error model with every term zero: the pipeline must then be nearly exact."""
    return ErrorModel(
        depth=DepthNoise(k_per_m=0.0, grazing_angle_rad=1.5708, dropout_fraction=0.0),
        keypoint_placement_sd_m=0.0,
        camera_calibration=Calibration(),
        probe_calibration=Calibration(),
        tissue_compression=0.0,
        needle=NeedleErrors(tilt_sd_rad=0.0, angle_offset_sd_rad=0.0, angle_sd_rad=0.0,
                            deflection_per_m=0.0),
        ultrasound=UltrasoundNoise(speckle=False, electronic_noise_db=None, echo_clutter=0.0,
                                   latency_s=0.0),
        force_noise_sd_n=0.0,
    )


def parse(value: Any) -> ErrorModel:
    """An :class:`ErrorModel` from a profile value: ``"perfect"``, ``"default"``, or a mapping
    of overrides on the defaults."""
    if value is None or value == "default":
        return ErrorModel()
    if value == "perfect":
        return perfect()
    if isinstance(value, ErrorModel):
        return value
    if isinstance(value, dict):
        return ErrorModel.model_validate(value)
    raise ValueError("errors must be 'perfect', 'default' or a mapping of error terms")
