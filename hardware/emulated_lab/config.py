"""Parameters of the emulated lab (world and arm twin), in a module of their own:
``autobiopsy validate`` imports these without PyBullet or pinocchio."""

from __future__ import annotations

import math

from pydantic import Field, model_validator

from autobiopsy.hardware.sim.config import SimCameraConfig, SimUltrasoundConfig, WorldConfig
from autobiopsy.model import Config


class KstEmulatorConfig(Config):
    """The emulated KST server.

    Attributes:
        host: loopback address it listens on (a free port is picked).
        servo_period_s, impedance_period_s: virtual time one direct-servo / impedance
            set-point stands for, s (published to ``arm: kst-iiwa``).
        accept_timeout_s: how long it waits for the arm to connect after the world is built.
    """

    host: str = "127.0.0.1"
    servo_period_s: float = Field(default=0.005, ge=0.001, le=0.1)
    impedance_period_s: float = Field(default=0.030, ge=0.001, le=0.2)
    accept_timeout_s: float = Field(default=60.0, gt=0, le=600)


class GuideConfig(Config):
    """The emulated guide's servos and mechanics (published to ``dynamixel-ings``).

    Attributes:
        angle_id, insertion_id: servo IDs.
        angle_gear_ratio: motor turns per guide turn.
        insertion_lead_m: needle travel per insertion motor turn, m.
        angle_start_rad: the guide's angle when the lab starts (above its lower stop, which is
            at the tool's ``needle_guide.angle_min_rad``), rad.
    """

    angle_id: int = Field(default=1, ge=0, le=252)
    insertion_id: int = Field(default=2, ge=0, le=252)
    angle_gear_ratio: float = Field(default=1.0, gt=0, le=1000)
    insertion_lead_m: float = Field(default=0.008, gt=0, le=0.05)
    angle_start_rad: float = Field(default=math.radians(20.0), ge=0, le=math.pi)

    @model_validator(mode="after")
    def _ids(self) -> GuideConfig:
        if self.angle_id == self.insertion_id:
            raise ValueError("angle_id and insertion_id must differ")
        return self


class PlusEmulatorConfig(Config):
    """The emulated PLUS server (:class:`IgtlImageServer` on the simulated probe, frames from
    :class:`~autobiopsy.hardware.emulated_lab.probe.LabProbeFrames`).

    Attributes:
        host: loopback address it listens on (a free port is picked).
        device: the IMAGE device name (PLUS: ``Image_Reference``).
        tick_hz: how often the stream looks at the world (a still world is noticed this soon).
        still_s: wall time the world must stand still before its frame is rendered, s.
        resend_s: wall time between two sends of the same instant's frame, s.
        probe: the simulated scanner (image size, spacing, imaging), as ``ultrasound:
            pybullet`` takes it.
    """

    host: str = "127.0.0.1"
    device: str = Field(default="Image_Reference", min_length=1, max_length=20)
    tick_hz: float = Field(default=50.0, gt=0, le=1000)
    still_s: float = Field(default=0.15, ge=0, le=5)
    resend_s: float = Field(default=0.25, ge=0, le=5)
    probe: SimUltrasoundConfig = Field(default_factory=SimUltrasoundConfig)


class RealSenseRecordingConfig(Config):
    """The emulated RealSense: the simulated camera at the arm's current pose, rendered into
    the ``.db3`` that ``camera: realsense`` opens for each capture
    (:mod:`~autobiopsy.hardware.emulated_lab.camera_view`).

    Attributes:
        camera: the simulated camera (intrinsics, range, lighting).
        depth_scale_m: metres per z16 count (the D435i's ``depth_units``: 1 mm by default,
            settable down to 0.1 mm, which keeps the simulated depth's precision).
        still_s: wall time the world must stand still before it is rendered, s (longer than
            most of a scan's pauses between two frames, so a scan seldom renders the camera;
            a capture waits this long).
    """

    camera: SimCameraConfig = Field(default_factory=SimCameraConfig)
    depth_scale_m: float = Field(default=1e-4, gt=0, le=0.01)
    still_s: float = Field(default=1.0, ge=0, le=10)


class EmulatedLabConfig(WorldConfig):
    """``world: emulated-lab``: the ``pybullet`` world's parameters plus the emulators'.

    Attributes:
        kst: the emulated KST server; guide: the emulated needle guide; plus: the emulated
        PLUS server; realsense: the recording of the simulated camera.
    """

    kst: KstEmulatorConfig = Field(default_factory=KstEmulatorConfig)
    guide: GuideConfig = Field(default_factory=GuideConfig)
    plus: PlusEmulatorConfig = Field(default_factory=PlusEmulatorConfig)
    realsense: RealSenseRecordingConfig = Field(default_factory=RealSenseRecordingConfig)


class KstTwinConfig(Config):
    """Parameters of ``arm: pybullet-kst``.

    Attributes:
        servo_period_s: period of one direct-servo set-point, s (KST arm default 5 ms).
        impedance_period_s: period of one impedance set-point, s (the server's 30 ms).
    """

    servo_period_s: float = Field(default=0.005, ge=0.001, le=0.1)
    impedance_period_s: float = Field(default=0.030, ge=0.001, le=0.2)


class D435iTwinConfig(SimCameraConfig):
    """Parameters of ``camera: pybullet-d435i``: the simulated camera's, plus the depth unit.

    Attributes:
        depth_unit_m: metres per z16 count (the D435i's ``depth_units``; the emulated lab's
            RealSense streams 0.1 mm: ``realsense.depth_scale_m``).
    """

    depth_unit_m: float = Field(default=1e-4, gt=0, le=0.01)


class XmTwinConfig(Config):
    """Parameters of ``needle_driver: pybullet-xm`` (the twin of ``dynamixel-ings`` on the
    emulated lab): the emulated bus's mechanics and rate, and the adapter's move and homing
    parameters (defaults: ``dynamixel-ings``'s, with the speeds of
    ``profiles/emulated-lab.yaml``).

    Attributes:
        guide: the servos' IDs and mechanics and the guide's start angle (as the emulated
            lab's ``guide``).
        baud: the bus rate the bus time is charged at, bit/s.
        angle_speed_rad_s, insertion_speed_m_s: move speeds (Profile Velocity), rad/s, m/s.
        homing_speed_fraction: fraction of the move speed used to seek the stops.
        current_limit_a, homing_current_a: Current Limit and the Goal Current while seeking a
            stop, A.
        homing_detect_fraction, homing_settle_polls: a stop is reached when the current is at
            least this fraction of the homing current, velocity 0, this many polls.
        homing_travel_m, homing_travel_rad: farthest a homing seek drives.
        angle_tolerance_rad, depth_tolerance_m: in-position tolerances.
        max_polls: polls after which a move or a homing seek fails (the twin has no wall
            clock to time out on).
    """

    guide: GuideConfig = Field(default_factory=GuideConfig)
    baud: int = Field(default=57600, gt=0)
    angle_speed_rad_s: float = Field(default=1.0, gt=0, le=10)
    insertion_speed_m_s: float = Field(default=0.01, gt=0, le=0.05)
    homing_speed_fraction: float = Field(default=0.5, gt=0, le=1)
    current_limit_a: float = Field(default=0.6, gt=0, le=0.91)
    homing_current_a: float = Field(default=0.15, gt=0, le=0.91)
    homing_detect_fraction: float = Field(default=0.8, gt=0, le=1)
    homing_settle_polls: int = Field(default=3, ge=1, le=100)
    homing_travel_m: float = Field(default=0.12, gt=0, le=0.5)
    homing_travel_rad: float = Field(default=math.radians(90), gt=0, le=2 * math.pi)
    angle_tolerance_rad: float = Field(default=math.radians(0.2), gt=0, le=0.1)
    depth_tolerance_m: float = Field(default=2e-4, gt=0, le=0.005)
    max_polls: int = Field(default=100_000, ge=10)
