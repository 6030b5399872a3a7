"""``world: emulated-lab``: a rehearsal of the lab. The simulated rig (the same
:class:`~autobiopsy.hardware.sim.world.SimWorld` as ``world: pybullet``, same parameters)
with the KST server emulated on a free loopback port and the Dynamixel bus emulated on a
pseudo-terminal, both backed by the world (:mod:`~autobiopsy.hardware.emulated_lab.lab`), so
the real adapters (``arm: kst-iiwa``, ``needle_driver: dynamixel-ings``) move the PyBullet
iiwa and needle. Camera and ultrasound stay the simulated ones.

The addresses are published through :meth:`EmulatedLabWorld.device_params`; a profile asks
for them with ``host: world`` (arm) and ``port: world`` (guide). With them the world also
publishes what the emulated hardware fixes and the adapter must agree with: the arm's
set-point periods (the KST emulator's virtual clock charges each set-point one of them) and
the guide's IDs, gear ratio, lead and the angle at its lower stop.
"""

from __future__ import annotations

import contextlib
import math
import shutil
import tempfile
from pathlib import Path
from typing import Any

from pydantic import Field, model_validator

from autobiopsy.hardware.dynamixel.emulator import DxlBusEmulator, ServoSpec
from autobiopsy.hardware.emulated_lab.camera_view import record_camera_view
from autobiopsy.hardware.emulated_lab.lab import (
    EmulatedLab,
    GuideLabBackend,
    GuideMechanics,
    KstLabBackend,
)
from autobiopsy.hardware.emulated_lab.probe import LabProbeFrames
from autobiopsy.hardware.igtl.emulator import IgtlImageServer
from autobiopsy.hardware.kst.emulator import KstEmulator
from autobiopsy.hardware.sim.camera import SimCameraConfig
from autobiopsy.hardware.sim.ultrasound import SimUltrasoundConfig
from autobiopsy.hardware.sim.world import SimWorld, WorldConfig
from autobiopsy.model import Config
from autobiopsy.profiles.schema import CameraView

__all__ = ["EmulatedLabConfig", "EmulatedLabWorld", "GuideConfig", "KstEmulatorConfig",
           "PlusEmulatorConfig", "RealSenseRecordingConfig"]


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
    tick_hz: float = Field(default=100.0, gt=0, le=1000)
    still_s: float = Field(default=0.15, ge=0, le=5)
    resend_s: float = Field(default=0.05, ge=0, le=5)
    probe: SimUltrasoundConfig = Field(default_factory=SimUltrasoundConfig)


class RealSenseRecordingConfig(Config):
    """The ``.db3`` the world records of its simulated camera for ``camera: realsense``
    (:mod:`~autobiopsy.hardware.emulated_lab.camera_view`).

    Attributes:
        view: where the ``camera_pose`` step puts the camera (restate the profile's
            ``workflow.camera_view``); None: no recording (``camera: realsense`` cannot ask for
            ``source: world``).
        camera: the simulated camera (intrinsics, range, lighting).
        depth_scale_m: metres per z16 count in the recording (0.1 mm keeps the simulated
            depth's precision).
    """

    view: CameraView | None = None
    camera: SimCameraConfig = Field(default_factory=SimCameraConfig)
    depth_scale_m: float = Field(default=1e-4, gt=0, le=0.01)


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


class EmulatedLabWorld(SimWorld):
    """The simulated rig with the KST and Dynamixel emulators running on it (see the module
    docstring). Built by the world's factory: starts both emulators; :meth:`close` stops
    them, then the physics.

    Attributes:
        lab: the :class:`EmulatedLab` (robot controller, clock, guide) the emulators drive.
        kst: the running :class:`KstEmulator`; bus: the running :class:`DxlBusEmulator`.
    """

    config: EmulatedLabConfig

    def __init__(self, config: EmulatedLabConfig | None = None, seed: int = 0) -> None:
        cfg = config if config is not None else EmulatedLabConfig()
        super().__init__(cfg, seed=seed)
        self.kst: KstEmulator | None = None
        self.bus: DxlBusEmulator | None = None
        self.plus: IgtlImageServer | None = None
        self.probe_frames: LabProbeFrames | None = None
        self.recording: Path | None = None
        self._tmp: Path | None = None
        g = cfg.guide
        guide_geom = self.tool.needle_guide
        self.mechanics = GuideMechanics(
            angle_id=g.angle_id, insertion_id=g.insertion_id,
            angle_gear_ratio=g.angle_gear_ratio, insertion_lead_m=g.insertion_lead_m,
            angle_at_stop_rad=guide_geom.angle_min_rad,
            angle_start_rad=max(g.angle_start_rad, guide_geom.angle_min_rad),
            max_depth_m=guide_geom.max_depth_m)
        try:
            rs = cfg.realsense
            if rs.view is not None:  # rendered ahead, with the arm put at the view and back
                self._tmp = Path(tempfile.mkdtemp(prefix="autobiopsy-emulated-lab-"))
                self.recording = record_camera_view(self, rs.view, self._tmp / "camera.db3",
                                                    rs.camera, rs.depth_scale_m)
            self.lab = EmulatedLab(self, self.mechanics)
            self.kst = KstEmulator(
                cfg.kst.host, 0, command_period_s=cfg.kst.servo_period_s,
                impedance_command_period_s=cfg.kst.impedance_period_s,
                tool_mass_kg=self.tool_true.mass_kg, accept_timeout_s=cfg.kst.accept_timeout_s,
                backend=KstLabBackend(self.lab)).start()
            m = self.mechanics
            self.guide_backend = GuideLabBackend(self.lab)
            self.bus = DxlBusEmulator({
                m.angle_id: ServoSpec(shaft_pulses=m.angle_pulses(m.angle_start_rad),
                                      lower_stop_pulses=0.0,
                                      upper_stop_pulses=m.angle_pulses(guide_geom.angle_max_rad)
                                      + 50.0),
                m.insertion_id: ServoSpec(shaft_pulses=0.0, lower_stop_pulses=0.0,
                                          upper_stop_pulses=m.depth_pulses(m.max_depth_m)),
            }, backend=self.guide_backend).start()
            self.lab.move_guide(m.angle_start_rad, 0.0)
            pc = cfg.plus
            self.probe_frames = LabProbeFrames(self, self.lab.lock, pc.probe,
                                               still_s=pc.still_s, resend_s=pc.resend_s)
            self.plus = IgtlImageServer(
                self.probe_frames, rate_hz=pc.tick_hz, host=pc.host, device=pc.device,
                spacing_mm=self.probe_frames.spacing_mm,
                origin_px=self.probe_frames.origin_px,
                clock=self.probe_frames.timestamp_s).start()
        except BaseException:
            self._stop_emulators()
            super().close()
            raise

    def device_params(self, kind: str, plugin: str) -> dict[str, Any]:
        """The KST server's address and periods for ``arm: kst-iiwa``; the bus's pty, IDs
        and mechanics for ``needle_driver: dynamixel-ings``; the PLUS server's address and
        device for ``ultrasound: plus-igtl``; the recording (played in a loop, no warm-up)
        for ``camera: realsense``; nothing for other slots."""
        cfg = self.config
        if kind == "arm" and plugin == "kst-iiwa" and self.kst is not None:
            host, port = self.kst.address
            return {"host": host, "port": port, "servo_period_s": cfg.kst.servo_period_s,
                    "impedance_period_s": cfg.kst.impedance_period_s}
        if kind == "needle_driver" and plugin == "dynamixel-ings" and self.bus is not None:
            m = self.mechanics
            return {"port": self.bus.port, "angle_id": m.angle_id,
                    "insertion_id": m.insertion_id, "angle_gear_ratio": m.angle_gear_ratio,
                    "insertion_lead_m": m.insertion_lead_m,
                    "angle_at_stop_rad": m.angle_at_stop_rad}
        if kind == "ultrasound" and plugin == "plus-igtl" and self.plus is not None:
            return {"host": cfg.plus.host, "port": self.plus.port, "device": cfg.plus.device}
        if kind == "camera" and plugin == "realsense" and self.recording is not None:
            return {"source": f"file:{self.recording}", "repeat": True, "warmup_frames": 0}
        return {}

    def describe(self) -> dict[str, str]:
        """Where the emulators listen."""
        kst = f"{self.kst.address[0]}:{self.kst.address[1]}" if self.kst else ""
        plus = f"{self.plus.host}:{self.plus.port}" if self.plus else ""
        return {"kst": kst, "dynamixel": self.bus.port if self.bus else "", "plus": plus,
                "realsense": str(self.recording or "")}

    def _stop_emulators(self) -> None:
        if self.plus is not None:
            with contextlib.suppress(Exception):
                self.plus.stop()
        for emu in (self.kst, self.bus, self.probe_frames):
            if emu is not None:
                with contextlib.suppress(Exception):
                    emu.close()
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)

    def close(self) -> None:
        """Stop the emulators, delete the recording, then disconnect the physics.
        Idempotent."""
        self._stop_emulators()
        super().close()
