"""Intel RealSense D435i through ``pyrealsense2`` (plugin ``camera: realsense``).

One ``rs.pipeline`` code path serves a live camera and a recording: ``source: live`` (the
first RealSense on USB), ``source: serial:NNNN`` (that one) or ``source: file:PATH.db3`` (a
recording, played back through ``rs.config.enable_device_from_file`` in non-real-time mode, so
no frame is dropped however slowly the run consumes them). Everything after
``rs.config`` — stream profiles, intrinsics, depth scale, warm-up, alignment, point cloud,
timeouts — is the same code for both. With ``reopen: true`` every capture starts the pipeline
afresh (a recording then plays from its start, as the file is at that moment: a service that
writes one recording per shot, such as the emulated lab's camera; a missing file is waited
for up to ``timeout_s``).

Connect: find the device (none, or not the serial asked for: :class:`DeviceDisconnected`
naming what was looked for and what was found; a missing recording: the same, naming the
path; a recording the SDK cannot read: :class:`ProtocolError` with the SDK's reason), start
the depth (z16) and colour (rgb8 live; rgb8/bgr8/rgba8/bgra8 from a file, else
:class:`ProtocolError`) streams, read the colour intrinsics and the depth scale
(``depth_units``) from the stream profile and the depth sensor, then drop ``warmup_frames``
framesets (the sensor's auto-exposure settles on a live camera).

Capture: wait for a frameset holding both streams taken at one instant (depth and colour
timestamps within half a frame period: the syncer pairs a looping recording's first depth
with its last colour, which is skipped; none within ``timeout_s``: :class:`DeviceTimeout`),
align depth to colour (``rs.align``; skipped when the stream profiles say the depth already
has the colour stream's size, intrinsics and an identity extrinsic, as in a recording of
aligned frames, where ``rs.align`` would only punch rounding holes into it), deproject the
aligned depth with ``rs.pointcloud``, keep the pixels with depth inside
``[min_depth_m, max_depth_m]``. A recording that has played to its end (``repeat: false``)
raises :class:`DeviceDisconnected` saying so.

Frames and units: the cloud is in the colour optical frame C (x right, y down, z forward),
metres, one point per valid depth pixel in row-major order with that pixel's colour; depth
(H, W) float32 metres along the optical axis, 0 where missing; K is the colour stream's
pinhole matrix (pixels, pixel centres at integer coordinates; the stream's distortion model
is reported by :meth:`RealSenseCamera.describe`); timestamps are the device's, seconds.
"""

from __future__ import annotations

import contextlib
import sqlite3
import time
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field, field_validator, model_validator

from autobiopsy.context import BuildContext
from autobiopsy.devices import DepthCamera
from autobiopsy.errors import DeviceDisconnected, DeviceError, DeviceTimeout, ProtocolError
from autobiopsy.model import Config, PointCloud, RGBDCapture

__all__ = ["RealSenseCamera", "RealSenseConfig", "make_camera", "recorded_frame_counts"]

_COLOR_CHANNELS = {"rgb8": (3, False), "bgr8": (3, True), "rgba8": (4, False),
                   "bgra8": (4, True)}
#: Longest single wait on the pipeline, seconds: the end of a recording is noticed this soon.
_POLL_S = 0.1
#: How long framesets may still come after the playback has stopped reading the file, s.
_END_GRACE_S = 0.5
#: Frames one stream of a recording may hold beyond the other at its ends (recording starts
#: and stops the streams a frame or two apart) before the shorter one counts as stopped.
_RUN_ON_FRAMES = 2


class RealSenseConfig(Config):
    """Parameters of the RealSense camera.

    Attributes:
        source: ``live`` (the first RealSense found), ``serial:NNNN`` (that device) or
            ``file:PATH`` (a ``.db3`` recording, or a ``.bag`` from an older SDK; a relative
            path is relative to the working directory); ``world``: the recording the
            profile's world publishes (``world: emulated-lab``), filled in when the rig is
            built.
        width, height, fps: stream mode requested from a live camera (both streams); a
            recording plays the streams it holds.
        warmup_frames: framesets dropped after start (None: 30 live — about 1 s at 30 fps
            for auto-exposure — and 0 from a recording).
        timeout_s: longest wait for one frameset holding depth and colour, seconds.
        repeat: loop a recording (otherwise the capture after its last frameset raises).
        reopen: start the pipeline afresh for every capture (after ``close()`` and
            ``connect()`` semantics: warm-up again); a ``file:`` recording is then read as it
            is at each capture, and one that does not exist yet is waited for up to
            ``timeout_s``.
        min_depth_m, max_depth_m: depth outside this range counts as missing, metres
            (D435i: about 0.28 m minimum at 640 × 480).
    """

    source: str = "live"
    width: int = Field(default=640, ge=16, le=1920)
    height: int = Field(default=480, ge=16, le=1080)
    fps: int = Field(default=30, ge=1, le=90)
    warmup_frames: int | None = Field(default=None, ge=0, le=300)
    timeout_s: float = Field(default=5.0, gt=0, le=60)
    repeat: bool = False
    reopen: bool = False
    min_depth_m: float = Field(default=0.0, ge=0, le=10)
    max_depth_m: float = Field(default=10.0, gt=0, le=65)

    @field_validator("source")
    @classmethod
    def _source(cls, value: str) -> str:
        if value in ("live", "world"):  # world: an emulated world's recording (rig build)
            return value
        kind, _, rest = value.partition(":")
        if kind == "serial" and rest.strip():
            return value
        if kind == "file":
            if Path(rest).suffix not in (".db3", ".bag"):
                raise ValueError(f"file: needs a .db3 (or .bag) recording, got {rest!r}")
            return value
        raise ValueError(f"source must be 'live', 'serial:NNNN' or 'file:PATH.db3', got "
                         f"{value!r}")

    @model_validator(mode="after")
    def _range(self) -> RealSenseConfig:
        if self.max_depth_m <= self.min_depth_m:
            raise ValueError(f"max_depth_m ({self.max_depth_m}) must exceed min_depth_m "
                             f"({self.min_depth_m})")
        return self

    @property
    def recording(self) -> Path | None:
        """The recording's path for a ``file:`` source, else None."""
        kind, _, rest = self.source.partition(":")
        return Path(rest) if kind == "file" else None

    @property
    def serial(self) -> str | None:
        """The serial number asked for by a ``serial:`` source, else None."""
        kind, _, rest = self.source.partition(":")
        return rest.strip() if kind == "serial" else None


def _import_rs(device: str) -> Any:
    try:
        import pyrealsense2 as rs
    except ImportError as exc:  # the [hardware] extra, or libusb-1.0, is missing
        raise DeviceError(f"pyrealsense2 cannot be imported ({exc}); install the [hardware] "
                          "extra and the system library libusb-1.0", device=device) from exc
    return rs


class RealSenseCamera(DepthCamera):
    """A RealSense depth camera, live or played back from a recording (module docstring)."""

    config: RealSenseConfig

    def __init__(self, config: RealSenseConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self._rs: Any = None
        self._pipeline: Any = None
        self._device: Any = None
        self._align: Any = None
        self._pc: Any = None
        self._K = np.eye(3)
        self._depth_scale = 0.0
        self._bgr = False
        self._needs_align = True
        self._channels = 3
        self._info: dict[str, str] = {}
        self.captures = 0
        self._framesets = 0  # framesets taken from the pipeline (warm-up included)
        self._position_ns = 0.0  # furthest playback position seen with a frameset
        self._period_ns = 1e9 / 30
        self._counts: dict[str, int] | None = None  # frames per stream in a .db3

    # --- lifecycle -----------------------------------------------------------------------
    def _connect(self) -> None:
        rs = self._rs = _import_rs(self.name)
        cfg = self.config
        self.captures = self._framesets = 0
        self._position_ns, self._counts, self._info = 0.0, None, {}
        rs_config = rs.config()
        recording = cfg.recording
        if recording is not None:
            deadline = time.monotonic() + cfg.timeout_s
            while cfg.reopen and not recording.is_file() and time.monotonic() < deadline:
                time.sleep(0.01)  # being written: see RealSenseConfig.reopen
            if not recording.is_file():
                raise DeviceDisconnected(f"no recording at {recording.resolve()} (source "
                                         f"{cfg.source!r})", device=self.name)
            self._counts = recorded_frame_counts(recording)
            rs_config.enable_device_from_file(str(recording), repeat_playback=cfg.repeat)
            rs_config.enable_stream(rs.stream.depth)
            rs_config.enable_stream(rs.stream.color)
        else:
            self._find_live(rs, rs_config)
            rs_config.enable_stream(rs.stream.depth, cfg.width, cfg.height, rs.format.z16,
                                    cfg.fps)
            rs_config.enable_stream(rs.stream.color, cfg.width, cfg.height, rs.format.rgb8,
                                    cfg.fps)
        pipeline = rs.pipeline()
        try:
            resolved = rs_config.resolve(pipeline)
        except RuntimeError as exc:
            if recording is not None:
                raise ProtocolError(f"{recording} is not a readable RealSense recording: "
                                    f"{exc}", device=self.name) from exc
            raise DeviceError(f"the camera cannot stream {cfg.width}x{cfg.height} at "
                              f"{cfg.fps} fps: {exc}", device=self.name) from exc
        device = resolved.get_device()
        if device.is_playback():
            # Before start, so that not one frame is played (and dropped) in real time; and
            # paused until the pipeline is started: a playback that starts reading while the
            # pipeline attaches its syncer loses its first frameset now and then
            # (benchmarks/realsense.py: "start_losses"; docs/hardware.md). The pause does not
            # always hold across start, so this narrows the race; it does not close it.
            device.as_playback().set_real_time(False)
            device.as_playback().pause()
        try:
            profile = pipeline.start(rs_config)
        except RuntimeError as exc:
            raise DeviceDisconnected(f"the pipeline did not start: {exc}",
                                     device=self.name) from exc
        self._pipeline, self._device = pipeline, profile.get_device()
        try:
            if self._device.is_playback():
                self._resume_playback()
            self._read_profile(rs, profile)
            self._align = rs.align(rs.stream.color)
            self._pc = rs.pointcloud()
            warmup = cfg.warmup_frames
            if warmup is None:
                warmup = 0 if recording is not None else 30
            for _ in range(warmup):
                self._frameset()
        except BaseException:
            self._stop_pipeline()
            raise

    def _resume_playback(self) -> None:
        """Let the playback (paused while the pipeline started) read the file."""
        self._device.as_playback().resume()

    def _find_live(self, rs: Any, rs_config: Any) -> None:
        wanted = self.config.serial
        looked_for = f"serial {wanted}" if wanted else "any RealSense device"
        try:
            devices = list(rs.context().query_devices())
        except RuntimeError as exc:
            raise DeviceDisconnected(f"cannot list USB devices looking for {looked_for}: "
                                     f"{exc}", device=self.name) from exc
        serials = [d.get_info(rs.camera_info.serial_number) for d in devices
                   if d.supports(rs.camera_info.serial_number)]
        if not devices:
            raise DeviceDisconnected(f"no RealSense device connected (looked for "
                                     f"{looked_for} over USB; is it plugged into a USB 3 "
                                     f"port?)", device=self.name)
        if wanted and wanted not in serials:
            raise DeviceDisconnected(f"no RealSense with serial {wanted} (found "
                                     f"{', '.join(serials) or 'none with a serial'})",
                                     device=self.name)
        if wanted:
            rs_config.enable_device(wanted)

    def _read_profile(self, rs: Any, profile: Any) -> None:
        depth_vp = profile.get_stream(rs.stream.depth).as_video_stream_profile()
        color_vp = profile.get_stream(rs.stream.color).as_video_stream_profile()
        if depth_vp.format() != rs.format.z16:
            raise ProtocolError(f"the depth stream is {depth_vp.format()}, expected z16",
                                device=self.name)
        fmt = str(color_vp.format()).rsplit(".", 1)[-1]
        if fmt not in _COLOR_CHANNELS:
            raise ProtocolError(f"the colour stream is {fmt}, expected one of "
                                f"{', '.join(_COLOR_CHANNELS)}", device=self.name)
        self._channels, self._bgr = _COLOR_CHANNELS[fmt]
        intr = color_vp.get_intrinsics()
        self._needs_align = not _same_geometry(depth_vp, color_vp)
        self._period_ns = 1e9 / max(1, color_vp.fps())
        self._K = np.array([[intr.fx, 0.0, intr.ppx], [0.0, intr.fy, intr.ppy],
                            [0.0, 0.0, 1.0]])
        device = profile.get_device()
        self._depth_scale = float(device.first_depth_sensor().get_depth_scale())
        if not 0 < self._depth_scale < 1:
            raise ProtocolError(f"depth scale {self._depth_scale} m per count is not "
                                "plausible", device=self.name)

        def info(field: Any) -> str:
            return str(device.get_info(field)) if device.supports(field) else ""

        address = (f"file:{self.config.recording}" if device.is_playback()
                   else info(rs.camera_info.physical_port))
        self._info = {
            "model": info(rs.camera_info.name), "serial": info(rs.camera_info.serial_number),
            "firmware": info(rs.camera_info.firmware_version), "address": address,
            "product_line": info(rs.camera_info.product_line),
            "usb": info(rs.camera_info.usb_type_descriptor),
            "depth_scale_m": f"{self._depth_scale:.6g}",
            "depth": self._mode(depth_vp), "color": self._mode(color_vp),
            "intrinsics": (f"fx={intr.fx:.2f} fy={intr.fy:.2f} cx={intr.ppx:.2f} "
                           f"cy={intr.ppy:.2f} px, distortion "
                           f"{str(intr.model).rsplit('.', 1)[-1]}"),
            "alignment": ("rs.align to colour" if self._needs_align
                          else "none (depth already in the colour stream's geometry)"),
        }

    @staticmethod
    def _mode(vp: Any) -> str:
        return (f"{vp.width()}x{vp.height()} {str(vp.format()).rsplit('.', 1)[-1]} "
                f"{vp.fps()} fps")

    def _stop_pipeline(self) -> None:
        pipeline, self._pipeline, self._device = self._pipeline, None, None
        if pipeline is not None:
            with contextlib.suppress(RuntimeError):  # already stopped (device gone)
                pipeline.stop()

    def _close(self) -> None:
        self._stop_pipeline()
        self._align = self._pc = None

    # --- properties ------------------------------------------------------------------------
    @property
    def intrinsics(self) -> np.ndarray:
        """K of the colour stream (3 × 3, pixels); the identity before ``connect()``."""
        return self._K.copy()

    @property
    def depth_scale_m(self) -> float:
        """Metres per z16 depth count (0 before ``connect()``)."""
        return self._depth_scale

    @property
    def device(self) -> Any:
        """The SDK's ``rs.device`` (a playback device for a recording); None when closed."""
        return self._device

    def describe(self) -> dict[str, str]:
        """Model, serial and firmware as the device (or the recording) reports them, its
        address (USB port, or ``file:PATH``), product line, USB type, depth scale, stream
        modes and intrinsics; before ``connect()`` only the source."""
        if self._info:
            return dict(self._info)
        return {"model": "Intel RealSense", "serial": self.config.serial or "",
                "firmware": "", "address": self.config.source}

    # --- capture --------------------------------------------------------------------------
    def _frameset(self) -> Any:
        """The next frameset holding depth and colour (not yet aligned)."""
        rs = self._rs
        playback = self._device.as_playback() if self._device.is_playback() else None
        deadline = time.monotonic() + self.config.timeout_s
        stopped_since: float | None = None
        while True:
            remaining = deadline - time.monotonic()
            wait_ms = max(1, int(min(remaining, _POLL_S) * 1e3))
            try:
                ok, frames = self._pipeline.try_wait_for_frames(wait_ms)
            except RuntimeError as exc:
                raise DeviceDisconnected(f"the stream ended: {exc}", device=self.name) from exc
            if ok:
                # The pipeline's syncer hands out only framesets holding every enabled
                # stream; check anyway (a frameset is the SDK's, not ours).
                depth = frames.first_or_default(rs.stream.depth)
                color = frames.first_or_default(rs.stream.color)
                # Not one instant: a looping playback pairs its first depth with its last
                # colour. Skipped, within the same timeout.
                if depth and color and (abs(depth.get_timestamp() - color.get_timestamp())
                                        * 1e6 <= 0.5 * self._period_ns):
                    self._framesets += 1
                    if playback is not None:
                        self._position_ns = max(self._position_ns, playback.get_position())
                    return frames
                if remaining <= 0:
                    raise DeviceTimeout(f"no frameset with depth and colour taken at one "
                                        f"instant in {self.config.timeout_s:g} s",
                                        device=self.name)
                continue
            if playback is not None and playback.current_status() == rs.playback_status.stopped:
                # The reader stops at the end of the file before the syncer has handed out
                # the last framesets: give them a moment before calling it the end (up to
                # the timeout while the file says framesets are still to come).
                now = time.monotonic()
                stopped_since = now if stopped_since is None else stopped_since
                if self.config.repeat:
                    # A looping playback should never stop, but the SDK's loop of a short
                    # recording (one frameset) sometimes does: start it again from its
                    # beginning, as a reconnect does, until the timeout.
                    if now - stopped_since >= _END_GRACE_S and remaining > 0:
                        captures = self.captures
                        self._close()
                        self._connect()
                        self.captures = captures
                        playback = self._device.as_playback()
                        stopped_since = None
                    elif remaining <= 0:
                        raise DeviceTimeout(f"the looping playback of "
                                            f"{self.config.recording} stopped and did not "
                                            f"restart in {self.config.timeout_s:g} s",
                                            device=self.name)
                    continue
                counts = self._counts
                due = counts is not None and self._framesets < min(counts.values())
                done = counts is not None and self._framesets >= max(counts.values())
                if done or (not due and now - stopped_since >= _END_GRACE_S) or remaining <= 0:
                    raise self._end_of_recording(playback)
                continue
            if remaining <= 0:
                raise DeviceTimeout(f"no frameset with depth and colour in "
                                    f"{self.config.timeout_s:g} s (the stream stopped)",
                                    device=self.name)

    def _end_of_recording(self, playback: Any) -> DeviceError:
        """The error for a recording whose playback has stopped (``repeat: false``).

        One stream holds more than ``_RUN_ON_FRAMES`` fewer frames than the other and every
        frameset up to its end was played: it stopped while the other ran on →
        :class:`DeviceTimeout` naming it (what a live stream that stops gives). It played to
        its end (all but at most ``_RUN_ON_FRAMES`` of the framesets its shorter stream holds
        in the ``.db3``; for a ``.bag``, the last frameset within 1.5 frame periods of its
        duration): :class:`DeviceDisconnected`. Otherwise a frame could not be read →
        :class:`ProtocolError`. (So a damaged frame among the last ``_RUN_ON_FRAMES`` looks
        like the end of the recording.)
        """
        path = self.config.recording
        duration_ns = playback.get_duration().total_seconds() * 1e9
        counts = self._counts
        where = (f"after {self._framesets} framesets, at {self._position_ns * 1e-9:.3f} s of "
                 f"its {duration_ns * 1e-9:.3f} s")
        if counts is not None:
            short = min(counts, key=lambda k: counts[k])
            other = "color" if short == "depth" else "depth"
            if (counts[other] - counts[short] > _RUN_ON_FRAMES
                    and self._framesets >= counts[short] - _RUN_ON_FRAMES):
                return DeviceTimeout(f"the {short} stream of {path} stops after "
                                     f"{counts[short]} frames while {other} runs on to "
                                     f"{counts[other]}: no frameset with both {where}",
                                     device=self.name)
        if counts is not None:
            played_all = self._framesets >= min(counts.values()) - _RUN_ON_FRAMES
        else:  # a .bag: only the SDK's position (host time of recording) to go by
            played_all = self._position_ns >= duration_ns - 1.5 * self._period_ns
        if self._framesets and played_all:
            return DeviceDisconnected(f"the recording {path} has ended after "
                                      f"{self._framesets} framesets ({self.captures} "
                                      "captures; set repeat: true to loop it)",
                                      device=self.name)
        return ProtocolError(f"the playback of {path} stopped {where}: a frame could not be "
                             "read (corrupt or truncated recording)", device=self.name)

    def capture(self) -> RGBDCapture:
        """One capture: depth aligned to colour, the cloud in C (metres) with colours."""
        self._require_connected()
        if self.config.reopen:
            captures = self.captures
            self._close()
            self._connect()
            self.captures = captures
        frames = self._frameset()
        if self._needs_align:
            frames = self._align.process(frames)
        depth_frame = frames.get_depth_frame()
        color_frame = frames.get_color_frame()
        if not depth_frame or not color_frame:
            raise ProtocolError("alignment lost a stream", device=self.name)
        raw = np.asanyarray(depth_frame.get_data())
        color = np.asanyarray(color_frame.get_data())
        h, w = color.shape[:2]
        if raw.dtype != np.uint16 or raw.shape != (h, w) or color.ndim != 3 \
                or color.shape[2] != self._channels or color.dtype != np.uint8:
            raise ProtocolError(f"frame of unexpected layout: depth {raw.shape} {raw.dtype}, "
                                f"colour {color.shape} {color.dtype}", device=self.name)
        rgb = color[:, :, 2::-1] if self._bgr else color[:, :, :3]
        rgb = np.ascontiguousarray(rgb)
        depth = raw.astype(np.float32) * np.float32(self._depth_scale)
        cfg = self.config
        depth[(depth < cfg.min_depth_m) | (depth > cfg.max_depth_m)] = 0.0
        vertices = np.asanyarray(self._pc.calculate(depth_frame).get_vertices())
        xyz = vertices.view(np.float32).reshape(-1, 3)
        valid = np.flatnonzero(depth.ravel() > 0)
        cloud = PointCloud(points=xyz[valid].astype(np.float64),
                           colors=rgb.reshape(-1, 3)[valid], frame="C")
        self.captures += 1
        return RGBDCapture(rgb=rgb, depth=depth, intrinsics=self._K.copy(), cloud=cloud,
                           timestamp=float(color_frame.get_timestamp()) * 1e-3)


def recorded_frame_counts(path: Path) -> dict[str, int] | None:
    """Image frames per stream (``depth``, ``color``) in a ``.db3`` recording, read from its
    ROS 2 bag tables (SQLite: ``topics`` named ``/device_0/sensor_N/<Stream>_0/image/data…``
    and their ``messages``); None when the file cannot be read that way (a ``.bag``, or
    damaged)."""
    if path.suffix != ".db3":
        return None
    try:
        with contextlib.closing(sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro",
                                                uri=True)) as db:
            # A damaged file may hold text that is not UTF-8 (sqlite3 would raise
            # UnicodeDecodeError): names are only matched, so undecodable bytes are replaced.
            db.text_factory = lambda raw: raw.decode("utf-8", "replace")
            rows = db.execute(
                "SELECT topics.name, COUNT(*) FROM messages JOIN topics "
                "ON messages.topic_id = topics.id WHERE topics.name LIKE '%/image/data%' "
                "GROUP BY topics.name").fetchall()
    except (sqlite3.Error, ValueError):
        return None
    counts = {"depth": 0, "color": 0}
    for name, n in rows:
        stream = str(name).split("/")[3].rsplit("_", 1)[0].lower() if name.count("/") > 3 \
            else ""
        if stream in counts:
            counts[stream] += int(n)
    return counts


def _same_geometry(depth_vp: Any, color_vp: Any) -> bool:
    """Whether the depth stream already is in the colour stream's geometry (same size and
    intrinsics, identity extrinsics): then ``rs.align`` would only add rounding holes (it maps
    each depth pixel's rounded footprint, which leaves gaps even for an identity mapping)."""
    di, ci = depth_vp.get_intrinsics(), color_vp.get_intrinsics()
    same_intr = ((di.width, di.height, di.model) == (ci.width, ci.height, ci.model)
                 and np.allclose([di.fx, di.fy, di.ppx, di.ppy, *di.coeffs],
                                 [ci.fx, ci.fy, ci.ppx, ci.ppy, *ci.coeffs], rtol=0,
                                 atol=1e-9))
    if not same_intr:
        return False
    ext = depth_vp.get_extrinsics_to(color_vp)
    return bool(np.allclose(ext.rotation, np.eye(3).ravel(), atol=1e-9)
                and np.allclose(ext.translation, 0.0, atol=1e-9))


def make_camera(config: RealSenseConfig, context: BuildContext) -> RealSenseCamera:
    """Factory for ``camera: realsense`` (opens nothing: ``connect()`` does)."""
    return RealSenseCamera(config, context)
