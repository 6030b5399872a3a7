"""The ``replay`` devices: ultrasound, camera, arm and needle driver over one recording.

- ``ultrasound: replay`` hands out the recorded frames in order (pixels, geometry, device and
  host timestamps, contact as recorded) and moves the session's cursor to each; after the last
  one it raises :class:`~autobiopsy.errors.DeviceTimeout`.
- ``camera: replay`` plays capture ``i`` back from ``camera_NNN.db3`` through the RealSense
  playback code (``camera: realsense`` with ``source: file:…``) and moves the cursor to it.
- ``arm: replay`` reports the arm state recorded with the event at the cursor: it accepts
  joint position set-points and "completes" every move by following the recording (the state
  does not follow the commands; each servo call moves the clock on by one period). Its tool
  model is the recorded one, its kinematics the iiwa 7 R800 URDF generated for that tool.
- ``needle_driver: replay`` moves its joints in memory only: a recording holds no tissue to
  insert into. The engine never gets that far in a replay: the needle planner's probe poses
  are never reached (the arm follows the recording), so every lesion ends "not reached".
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
from pydantic import BaseModel

from autobiopsy.context import BuildContext
from autobiopsy.devices import (
    Arm,
    ArmState,
    Capability,
    DepthCamera,
    NeedleDriver,
    NeedleState,
    RobotDescription,
    UltrasoundSource,
)
from autobiopsy.errors import DeviceFault, DeviceTimeout, ProtocolError
from autobiopsy.hardware.recording.formats import RecordingError
from autobiopsy.hardware.replay import session as sessions
from autobiopsy.hardware.replay.config import ReplayArmConfig, ReplayConfig
from autobiopsy.hardware.replay.world import ReplayWorld
from autobiopsy.model import RGBDCapture, UltrasoundFrame
from autobiopsy.tool import ToolModel

__all__ = ["ReplayArm", "ReplayCamera", "ReplayNeedleDriver", "ReplayUltrasound"]

#: The needle guide's travel, metres.
MAX_GUIDE_DEPTH_M = 0.1


class _SessionUser:
    """Opens the session on first use: the one at ``params.path``, or (path None) the one
    the rig's ``world: replay`` names (the ``replay`` ultrasound's path, which its factory
    stores there; the devices are built and connected in kind order, the arm first)."""

    config: BaseModel
    context: BuildContext
    name: str
    _session: sessions.ReplaySession | None = None

    @property
    def replay_path(self) -> str | None:
        """The recording this device plays: ``params.path``, else the replay world's."""
        own = cast(ReplayConfig, self.config).path
        if own is None and isinstance(self.context.world, ReplayWorld):
            return self.context.world.recording_path
        return own

    @property
    def session(self) -> sessions.ReplaySession:
        """The recording being played (opened on first use).

        Raises:
            RecordingError: no path (own or the replay world's), or no recording there.
        """
        if self._session is None:
            path = self.replay_path
            if path is None:
                raise RecordingError(f"{self.name}: no recording to replay: set "
                                     "devices.ultrasound.params.path to a --record run folder "
                                     "(with world: replay), or this device's params.path")
            self._session = sessions.open_session(path)
        return self._session

    def _drop_session(self) -> None:
        if self._session is not None:
            sessions.release(self._session)
            self._session = None


class ReplayUltrasound(_SessionUser, UltrasoundSource):
    """The recorded ultrasound frames, in order."""

    capabilities = frozenset()

    def __init__(self, config: ReplayConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self.next_frame = 0

    def _connect(self) -> None:
        if self.replay_path is None:
            raise ProtocolError("params.path is not set: the replay ultrasound needs a "
                                "--record run folder", device=self.name)
        try:
            frames = self.session.frames  # read now: a damaged file fails the connect step
            if not len(frames):
                raise ProtocolError(f"{self.session.folder}: the recording holds no "
                                    "ultrasound frame", device=self.name)
        except BaseException:
            self._drop_session()
            raise
        self.next_frame = 0

    def _close(self) -> None:
        if self._session is not None and self._session.frames_loaded:
            total = len(self._session.frames)
            if 0 < self.next_frame < total:
                self.context.log.warning(
                    "replayed %d of the %d recorded frames: the replay's scan plan has fewer "
                    "poses than the recorded run's", self.next_frame, total)
        self._drop_session()

    def frame(self) -> UltrasoundFrame:
        """The next recorded frame (its index, timestamps and contact as recorded).

        Raises:
            DeviceTimeout: every recorded frame has been handed out.
        """
        self._require_connected()
        frames = self.session.frames
        k = self.next_frame
        if k >= len(frames):
            raise DeviceTimeout(f"{self.session.folder}: the recording ended after "
                                f"{len(frames)} frames (the replay's scan plan has more poses "
                                "than the recorded run's: give the replay that run's stage "
                                "settings, see its profile.yaml)", device=self.name)
        self.session.state_of("frame", k, self.name)
        self.next_frame += 1
        return frames.frame(k)

    def describe(self) -> dict[str, str]:
        """The replayed recording."""
        folder = "" if self._session is None else str(self._session.folder)
        return {"model": "replay (recorded ultrasound frames)", "serial": "", "firmware": "",
                "address": folder}


class ReplayCamera(_SessionUser, DepthCamera):
    """The recorded RGB-D captures, each played back from its ``.db3`` through the RealSense
    playback path."""

    capabilities = frozenset()

    def __init__(self, config: ReplayConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self.next_capture = 0

    def _connect(self) -> None:
        self.next_capture = 0

    def _close(self) -> None:
        self._drop_session()

    def capture(self) -> RGBDCapture:
        """Capture ``i`` (the ``i``-th call) as the RealSense playback reads it.

        Raises:
            DeviceTimeout: every recorded capture has been handed out.
            ProtocolError: a missing or damaged ``.db3`` (the playback's error).
        """
        self._require_connected()
        from autobiopsy.hardware.realsense.camera import RealSenseCamera, RealSenseConfig

        files = self.session.captures
        i = self.next_capture
        if i >= len(files):
            raise DeviceTimeout(f"{self.session.folder}: the recording holds {len(files)} "
                                "captures", device=self.name)
        if not files[i].is_file():
            raise ProtocolError(f"{files[i]}: missing", device=self.name)
        camera = RealSenseCamera(RealSenseConfig(source=f"file:{files[i]}", warmup_frames=0,
                                                 repeat=True),
                                 self.context)
        with camera:
            capture = camera.capture()
        self.session.state_of("capture", i, self.name)
        self.next_capture += 1
        return capture


class ReplayArm(_SessionUser, Arm):
    """The recorded arm: reports the state recorded with the event at the session's cursor;
    takes joint position set-points and follows the recording instead of them."""

    capabilities = frozenset({Capability.JOINT_POSITION, Capability.FORCE_SENSING,
                              Capability.CONTACT_SENSING})

    def __init__(self, config: ReplayArmConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self._description: RobotDescription | None = None
        self._base: ArmState | None = None
        self._ticks = 0

    def _connect(self) -> None:
        self._base, self._ticks = None, 0

    def _close(self) -> None:
        self._drop_session()

    @property
    def tool(self) -> ToolModel:
        """The recorded nominal tool.

        Raises:
            RecordingError: the recording holds none (a run without a capture); a default
                tool would stamp every frame with another probe pose.
        """
        tool = self.session.tool
        if tool is None:
            raise RecordingError(f"{self.session.folder / 'recording.json'}: no tool model "
                                 "(the recorded run took no capture)")
        return tool

    @property
    def description(self) -> RobotDescription:
        """The iiwa 7 R800 with the recorded tool (URDF generated for it)."""
        if self._description is None:
            from autobiopsy.hardware.sim import robot_urdf

            tool = self.tool
            self._description = robot_urdf.description(tool, robot_urdf.write_urdf(tool))
        return self._description

    @property
    def control_period_s(self) -> float:
        """One servo call, seconds (``params.control_period_s``)."""
        return float(cast(ReplayArmConfig, self.config).control_period_s)

    def state(self) -> ArmState:
        """The state recorded with the event at the cursor, exactly; after servo calls since
        the cursor moved, the same state with its clock moved on by one period per call."""
        self._require_connected()
        recorded = self.session.current
        if recorded is not self._base:
            self._base, self._ticks = recorded, 0
        if not self._ticks:
            return recorded
        return recorded.model_copy(update={
            "time_s": recorded.time_s + self._ticks * self.control_period_s,
            "dq": np.zeros_like(recorded.dq)})

    def servo_joint_positions(self, q: np.ndarray) -> ArmState:
        """Accept the set-point ``q`` (rad) and follow the recording for one period."""
        self._require_connected()
        self.state()
        self._ticks += 1
        return self.state()

    def stop(self) -> None:
        """Nothing moves in a replay."""

    def stats(self) -> dict[str, Any]:
        """The replayed recording."""
        return {"replay": str(self._session.folder) if self._session else ""}


class ReplayNeedleDriver(_SessionUser, NeedleDriver):
    """A guide whose joints move in memory only: nothing is inserted into anything offline."""

    capabilities = frozenset()

    def __init__(self, config: ReplayConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self._state = NeedleState(angle_rad=0.0, depth_m=0.0, homed=False)

    def _connect(self) -> None:
        self._state = NeedleState(angle_rad=0.0, depth_m=0.0, homed=False)

    def _close(self) -> None:
        self._drop_session()

    def home(self) -> NeedleState:
        """Zero both joints (in memory)."""
        self._require_connected()
        self._state = NeedleState(angle_rad=0.0, depth_m=0.0, homed=True)
        return self._state

    def set_angle(self, angle_rad: float) -> NeedleState:
        """Set the guide angle (in memory), rad."""
        self._require_connected()
        self._state = self._state.model_copy(update={"angle_rad": float(angle_rad)})
        return self._state

    def insert(self, depth_m: float) -> NeedleState:
        """Set the insertion depth (in memory), metres.

        Raises:
            DeviceFault: a depth outside the guide's 0–0.1 m travel.
        """
        self._require_connected()
        if not 0.0 <= depth_m <= MAX_GUIDE_DEPTH_M:
            raise DeviceFault(f"insertion depth {depth_m} m outside the guide's 0-"
                              f"{MAX_GUIDE_DEPTH_M} m travel", device=self.name)
        self._state = self._state.model_copy(update={"depth_m": float(depth_m)})
        return self._state

    def retract(self) -> NeedleState:
        """Depth 0 (in memory)."""
        self._require_connected()
        self._state = self._state.model_copy(update={"depth_m": 0.0})
        return self._state

    def state(self) -> NeedleState:
        """The in-memory joint state."""
        self._require_connected()
        return self._state

    def stop(self) -> None:
        """Nothing moves in a replay."""


def make_ultrasound(config: ReplayConfig, context: BuildContext) -> ReplayUltrasound:
    """Factory of ``ultrasound: replay``; its path becomes the recording of the rig's
    ``world: replay`` when the world names none, so the other replay devices follow it."""
    world = context.world
    if isinstance(world, ReplayWorld) and world.recording_path is None:
        world.recording_path = config.path
    return ReplayUltrasound(config, context)


def make_camera(config: ReplayConfig, context: BuildContext) -> ReplayCamera:
    """Factory of ``camera: replay``."""
    return ReplayCamera(config, context)


def make_arm(config: ReplayArmConfig, context: BuildContext) -> ReplayArm:
    """Factory of ``arm: replay``."""
    return ReplayArm(config, context)


def make_needle_driver(config: ReplayConfig, context: BuildContext) -> ReplayNeedleDriver:
    """Factory of ``needle_driver: replay``."""
    return ReplayNeedleDriver(config, context)
