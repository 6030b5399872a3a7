"""``world: emulated-lab``: a rehearsal of the lab. The simulated rig (the same
:class:`~autobiopsy.hardware.sim.world.SimWorld` as ``world: pybullet``, same parameters)
with an emulator for each of the four real adapters, all backed by this one world:

- the KST server on a free loopback port (``arm: kst-iiwa``) and the Dynamixel bus on a
  pseudo-terminal (``needle_driver: dynamixel-ings``), on the lab's virtual clock
  (:mod:`~autobiopsy.hardware.emulated_lab.lab`): they move the PyBullet iiwa and needle;
- a PLUS-like OpenIGTLink server on a free loopback port (``ultrasound: plus-igtl``):
  :class:`~autobiopsy.hardware.igtl.emulator.IgtlImageServer` streaming the simulated probe,
  a frame rendered once the world stands still
  (:mod:`~autobiopsy.hardware.emulated_lab.probe`);
- the RealSense (``camera: realsense``): the simulated camera at the arm's current pose,
  rendered once the world stands still into a one-frameset ``.db3`` that the adapter opens
  afresh for each capture (:mod:`~autobiopsy.hardware.emulated_lab.camera_view`).

The addresses are published through :meth:`EmulatedLabWorld.device_params`; a profile asks
for them with ``host: world`` (arm, ultrasound), ``port: world`` (guide) and ``source: world``
(camera). With them the world also publishes what the emulated hardware fixes and the adapter
must agree with: the arm's set-point periods (the KST emulator's virtual clock charges each
set-point one of them), the guide's IDs, gear ratio, lead and the angle at its lower stop, the
IMAGE device name, and the camera's file opened afresh per capture.
"""

from __future__ import annotations

import contextlib
import logging
import shutil
import tempfile
from pathlib import Path
from typing import Any

from autobiopsy.hardware.dynamixel.emulator import DxlBusEmulator, ServoSpec
from autobiopsy.hardware.emulated_lab.camera_view import LabCameraFrames
from autobiopsy.hardware.emulated_lab.config import (
    EmulatedLabConfig,
    GuideConfig,
    KstEmulatorConfig,
    PlusEmulatorConfig,
    RealSenseRecordingConfig,
)
from autobiopsy.hardware.emulated_lab.lab import (
    EmulatedLab,
    GuideLabBackend,
    GuideMechanics,
    KstLabBackend,
)
from autobiopsy.hardware.emulated_lab.probe import LabProbeFrames
from autobiopsy.hardware.igtl.emulator import IgtlImageServer
from autobiopsy.hardware.kst.emulator import KstEmulator
from autobiopsy.hardware.sim.world import SimWorld

log = logging.getLogger("autobiopsy.hardware.emulated_lab")

__all__ = ["EmulatedLabConfig", "EmulatedLabWorld", "GuideConfig", "KstEmulatorConfig",
           "PlusEmulatorConfig", "RealSenseRecordingConfig"]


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
        self.camera_frames: LabCameraFrames | None = None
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
            self.lab = EmulatedLab(self, self.mechanics)
            rs = cfg.realsense
            self._tmp = Path(tempfile.mkdtemp(prefix="autobiopsy-emulated-lab-"))
            self.recording = self._tmp / "camera.db3"
            self.camera_frames = LabCameraFrames(self, self.lab.lock, self.recording,
                                                 rs.camera, rs.depth_scale_m,
                                                 still_s=rs.still_s)
            self.lab.on_change.append(self.camera_frames.changed)
            self.camera_frames.start()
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
        device for ``ultrasound: plus-igtl``; the camera's file (opened afresh for each
        capture, no warm-up) for ``camera: realsense``; nothing for other slots."""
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
            return {"source": f"file:{self.recording}", "reopen": True, "warmup_frames": 0}
        return {}

    def describe(self) -> dict[str, str]:
        """Where the emulators listen."""
        kst = f"{self.kst.address[0]}:{self.kst.address[1]}" if self.kst else ""
        plus = f"{self.plus.host}:{self.plus.port}" if self.plus else ""
        return {"kst": kst, "dynamixel": self.bus.port if self.bus else "", "plus": plus,
                "realsense": str(self.recording or "")}

    def _stop_emulators(self) -> None:
        if self.probe_frames is not None:
            log.info("emulated PLUS server: %d frames rendered, %d sent",
                     self.probe_frames.renders, self.probe_frames.sent)
        if self.camera_frames is not None:
            log.info("emulated RealSense: %d captures rendered", self.camera_frames.renders)
        if self.plus is not None:
            with contextlib.suppress(Exception):
                self.plus.stop()
        for emu in (self.kst, self.bus, self.probe_frames, self.camera_frames):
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
