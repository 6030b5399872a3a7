"""The INGS needle guide on two Dynamixel XC330-T288 (plugin ``needle_driver: dynamixel-ings``).

One servo turns the guide (through a gear of ``angle_gear_ratio`` motor turns per guide
turn), the other drives the needle through a lead screw (``insertion_lead_m`` of needle per
motor turn). Both sit on one Protocol 2.0 bus at 57 600 baud, driven with ``dynamixel_sdk``
(``PortHandler``, ``PacketHandler(2.0)``, ``GroupSyncWrite``, ``GroupSyncRead``); one lock
serialises every transaction (the SDK's ``is_using`` flag is not a lock).

Connect: open the port at the configured baud, ping both IDs (model number 1220, else
:class:`DeviceFault`), then with torque off write Operating Mode 5 (current-based position:
multi-turn, and the current bounds the force) and the Current and Velocity Limits; torque on,
holding where the motors are. (Max/Min Position Limit do not apply in mode 5: the driver
keeps the guide and depth limits itself.)

Home: the needle first, then the guide. Each motor is driven slowly toward its lower
mechanical stop with Goal Current at ``homing_current_a``; it has arrived when the Present
Current reaches ``homing_detect_fraction`` of that and the velocity reads 0 for
``homing_settle_polls`` polls in a row. That encoder count becomes the zero of the axis —
depth 0 (fully retracted) and the guide's ``angle_at_stop_rad`` — the goal is set to it (no
more pushing) and the Goal Current goes back to the Current Limit.

Moves: one ``GroupSyncWrite`` of Goal Position (116) for both motors, then polling with two
``GroupSyncRead``s: Moving..Present Position (122–135: velocity, current, position) and
Hardware Error Status (70) — the SDK's group read drops each status packet's error byte, so
the alert is read from the register itself. A move ends when both motors are within
tolerance and still; it raises :class:`DeviceTimeout` past its timeout (per call, else
:attr:`NeedleDriver.move_timeout_s`, else twice the expected time plus
``move_timeout_margin_s``) with the motors held. Positions are int32 (the SDK returns them
unsigned).

Errors: a hardware error bit (alert) → :class:`DeviceFault` naming the bits; a status
packet's error code → :class:`DeviceFault` naming it; no reply → :class:`DeviceTimeout`; a
corrupt reply → :class:`ProtocolError`; ``OSError``, ``termios.error`` or a serial error →
:class:`DeviceDisconnected`. Out-of-range commands, rotating with the needle in and use
before homing → :class:`NeedleError`. ``stop()`` holds both motors where they are.

Frames and units: guide angle in radians (from the probe axis towards +x of U, as in
:class:`~autobiopsy.tool.NeedleGuideGeometry`), depth in metres along the guide, seconds.
"""

from __future__ import annotations

import contextlib
import math
import termios
import threading
import time
from collections.abc import Callable
from typing import Any, Literal, TypeVar

from pydantic import Field, model_validator

from autobiopsy.context import BuildContext
from autobiopsy.devices import NeedleDriver, NeedleState
from autobiopsy.errors import (
    DeviceDisconnected,
    DeviceError,
    DeviceFault,
    DeviceTimeout,
    NeedleError,
    ProtocolError,
)
from autobiopsy.hardware.dynamixel import control_table as ct
from autobiopsy.hardware.dynamixel.control_table import Reg
from autobiopsy.hardware.dynamixel.guide_motion import GuideAxis, GuideAxisSetup, guide_state
from autobiopsy.model import Config
from autobiopsy.tool import NeedleGuideGeometry

__all__ = ["DxlNeedleConfig", "DxlNeedleDriver", "make_needle_driver"]

_GUIDE = NeedleGuideGeometry()
_ERROR_NAMES = {1: "result fail", 2: "instruction error", 3: "CRC error",
                4: "data range error", 5: "data length error", 6: "data limit error",
                7: "access error"}
_STATE_ADDR, _STATE_LEN = Reg.MOVING, Reg.PRESENT_POSITION + 4 - Reg.MOVING  # 122..135
_T = TypeVar("_T")
BAUD_RATES = (9600, 57600, 115200, 1000000, 2000000, 3000000, 4000000)


class DxlNeedleConfig(Config):
    """Parameters of the Dynamixel needle guide.

    Attributes:
        port: serial device of the U2D2 / USB adapter (or an emulator's pty).
        baud: bus rate, bit/s (the XC330-T288's default 57 600).
        angle_id, insertion_id: servo IDs of the guide and the insertion motors.
        angle_gear_ratio: motor turns per guide turn.
        angle_direction, insertion_direction: +1 when the angle / depth grows with the
            motor's encoder count, -1 otherwise.
        insertion_lead_m: needle travel per motor turn, metres.
        angle_at_stop_rad: guide angle at the lower mechanical stop (homing zero), rad.
        angle_min_rad, angle_max_rad: commanded guide range, rad.
        max_depth_m: deepest commanded insertion, metres (also capped by the safety limits).
        angle_speed_rad_s, insertion_speed_m_s: move speeds (Profile Velocity).
        homing_speed_fraction: fraction of the move speed used to seek the stops.
        current_limit_a: Current Limit (38), amperes (≤ 0.91 A on the XC330-T288).
        homing_current_a: Goal Current while seeking a stop, amperes.
        homing_detect_fraction, homing_settle_polls: a stop is reached when the current is
            at least this fraction of the homing current, velocity 0, this many polls.
        homing_travel_m, homing_travel_rad: farthest a homing seek drives before giving up.
        angle_tolerance_rad, depth_tolerance_m: in-position tolerances.
        move_timeout_s: default bound of one move, seconds (None: from the distance).
        move_timeout_margin_s: added to twice the expected duration of a move, seconds.
        poll_interval_s: sleep between polls (0: back to back; a real bus paces itself).
        reply_margin_s: extra wait for a status packet beyond the SDK's own bound (bytes at
            the baud rate + 2 × 16 ms USB latency + 2 ms), seconds. 0 on a real bus; an
            emulator in the same process under load needs more.
    """

    port: str = "/dev/ttyUSB0"
    baud: int = Field(default=57600, description=f"one of {BAUD_RATES}")
    angle_id: int = Field(default=1, ge=0, le=252)
    insertion_id: int = Field(default=2, ge=0, le=252)
    angle_gear_ratio: float = Field(default=1.0, gt=0, le=1000)
    angle_direction: Literal[1, -1] = 1
    insertion_direction: Literal[1, -1] = 1
    insertion_lead_m: float = Field(default=0.008, gt=0, le=0.05)
    angle_at_stop_rad: float = _GUIDE.angle_min_rad
    angle_min_rad: float = _GUIDE.angle_min_rad
    angle_max_rad: float = _GUIDE.angle_max_rad
    max_depth_m: float = Field(default=_GUIDE.max_depth_m, gt=0, le=0.1)
    angle_speed_rad_s: float = Field(default=0.5, gt=0, le=10)
    insertion_speed_m_s: float = Field(default=0.005, gt=0, le=0.05)
    homing_speed_fraction: float = Field(default=0.5, gt=0, le=1)
    current_limit_a: float = Field(default=0.6, gt=0, le=0.91)
    homing_current_a: float = Field(default=0.15, gt=0, le=0.91)
    homing_detect_fraction: float = Field(default=0.8, gt=0, le=1)
    homing_settle_polls: int = Field(default=3, ge=1, le=100)
    homing_travel_m: float = Field(default=0.12, gt=0, le=0.5)
    homing_travel_rad: float = Field(default=math.radians(90), gt=0, le=2 * math.pi)
    angle_tolerance_rad: float = Field(default=math.radians(0.2), gt=0, le=0.1)
    depth_tolerance_m: float = Field(default=2e-4, gt=0, le=0.005)
    move_timeout_s: float | None = Field(default=None, gt=0, le=600)
    move_timeout_margin_s: float = Field(default=2.0, ge=0, le=60)
    poll_interval_s: float = Field(default=0.0, ge=0, le=0.5)
    reply_margin_s: float = Field(default=0.0, ge=0, le=2.0)

    @model_validator(mode="after")
    def _check(self) -> DxlNeedleConfig:
        if self.baud not in BAUD_RATES:
            raise ValueError(f"baud {self.baud} is not one of {BAUD_RATES}")
        if self.angle_id == self.insertion_id:
            raise ValueError("angle_id and insertion_id must differ")
        if not self.angle_at_stop_rad <= self.angle_min_rad < self.angle_max_rad:
            raise ValueError("need angle_at_stop_rad <= angle_min_rad < angle_max_rad")
        if self.homing_current_a > self.current_limit_a:
            raise ValueError("homing_current_a must not exceed current_limit_a")
        return self


class DxlNeedleDriver(GuideAxisSetup, NeedleDriver):
    """The Dynamixel needle guide (see the module docstring)."""

    config: DxlNeedleConfig

    def __init__(self, config: DxlNeedleConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self._lock = threading.RLock()  # the bus: one transaction (or one poll) at a time
        self._motion = threading.Lock()  # one blocking move at a time
        self._stopping = threading.Event()  # set by stop(): a running move ends
        self._port: Any = None
        self._ph: Any = None
        self._write_goal: Any = None
        self._read_state: Any = None
        self._read_error: Any = None
        self._firmware: dict[int, int] = {}
        cfg = config
        per_rad = 2 * math.pi / ct.PULSES_PER_REV / cfg.angle_gear_ratio
        self._angle = GuideAxis(cfg.angle_id, per_rad, cfg.angle_direction, cfg.angle_at_stop_rad)
        self._depth = GuideAxis(cfg.insertion_id, cfg.insertion_lead_m / ct.PULSES_PER_REV,
                                cfg.insertion_direction, 0.0)
        self._homed = False

    # --- lifecycle ---------------------------------------------------------------------
    def _connect(self) -> None:
        from dynamixel_sdk import GroupSyncRead, GroupSyncWrite, PacketHandler, PortHandler

        cfg = self.config
        margin_ms = cfg.reply_margin_s * 1e3

        class _Port(PortHandler):
            def setPacketTimeout(self, packet_length: int) -> None:
                super().setPacketTimeout(packet_length)
                self.packet_timeout += margin_ms

        with self._lock:
            self._port = _Port(cfg.port)
            self._ph = PacketHandler(2.0)
            try:
                opened = self._wire(self._port.openPort) and self._wire(
                    lambda: self._port.setBaudRate(cfg.baud))
            except DeviceError:
                self._port = None
                raise
            if not opened:
                self._port = None
                raise DeviceDisconnected(f"cannot open {cfg.port} at {cfg.baud} baud",
                                         device=self.name)
            try:
                self._write_goal = GroupSyncWrite(self._port, self._ph, Reg.GOAL_POSITION, 4)
                self._read_state = GroupSyncRead(self._port, self._ph, _STATE_ADDR, _STATE_LEN)
                self._read_error = GroupSyncRead(self._port, self._ph,
                                                 Reg.HARDWARE_ERROR_STATUS, 1)
                for axis in (self._angle, self._depth):
                    self._read_state.addParam(axis.id)
                    self._read_error.addParam(axis.id)
                    self._ping(axis.id)
                for axis in (self._angle, self._depth):
                    self._configure(axis)
            except BaseException:
                self._close_port()
                raise

    def _close(self) -> None:
        with self._lock:
            try:
                self.stop()
            finally:
                self._close_port()
                self._homed = False

    def _close_port(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(OSError, termios.error, AttributeError):
                port.closePort()

    def describe(self) -> dict[str, str]:
        """Model, firmware (per ID), serial (not reported by the servos) and bus address."""
        cfg = self.config
        fw = ", ".join(f"ID {i}: v{v}" for i, v in sorted(self._firmware.items()))
        return {"model": f"2 × XC330-T288 (model {ct.MODEL_NUMBER}; IDs {cfg.angle_id} "
                         f"guide, {cfg.insertion_id} insertion)",
                "serial": "", "firmware": fw, "address": f"{cfg.port} @ {cfg.baud} baud"}

    # --- port API ----------------------------------------------------------------------
    def state(self) -> NeedleState:
        """Guide angle (rad), depth (m), homed, moving, motor currents (A) and fault flags,
        from one poll of both motors."""
        self._require_connected()
        with self._lock:
            return self._state(self._poll())

    def home(self, timeout_s: float | None = None) -> NeedleState:
        """Retract onto the needle's stop, then turn the guide onto its lower stop; those
        encoder counts become depth 0 and ``angle_at_stop_rad``. Then the guide goes to
        ``angle_min_rad``."""
        self._require_connected()
        cfg = self.config
        with self._motion:
            self._stopping.clear()
            self._homed = False
            self._seek_stop(self._depth, cfg.homing_travel_m,
                            cfg.insertion_speed_m_s * cfg.homing_speed_fraction, timeout_s)
            self._seek_stop(self._angle, cfg.homing_travel_rad,
                            cfg.angle_speed_rad_s * cfg.homing_speed_fraction, timeout_s)
            self._homed = True
            if cfg.angle_min_rad > cfg.angle_at_stop_rad:
                return self._move(self._angle.pulses(cfg.angle_min_rad), self._depth.ref or 0,
                                  timeout_s)
            return self._state(self._poll())

    def set_angle(self, angle_rad: float, timeout_s: float | None = None) -> NeedleState:
        """Turn the guide to ``angle_rad`` (needle retracted) and wait until it is there."""
        self._require_homed()
        cfg = self.config
        if not math.isfinite(angle_rad) or not (
                cfg.angle_min_rad - 1e-9 <= angle_rad <= cfg.angle_max_rad + 1e-9):
            raise NeedleError(f"guide angle {math.degrees(angle_rad):.2f}° outside "
                              f"{math.degrees(cfg.angle_min_rad):.1f}..."
                              f"{math.degrees(cfg.angle_max_rad):.1f}°")
        with self._motion:
            self._stopping.clear()
            st = self._state(self._poll())
            if st.depth_m > cfg.depth_tolerance_m:
                raise NeedleError("cannot rotate the guide while the needle is inserted "
                                  f"({st.depth_m * 1e3:.1f} mm)")
            return self._move(self._angle.pulses(angle_rad), self._depth.goal, timeout_s)

    def insert(self, depth_m: float, timeout_s: float | None = None) -> NeedleState:
        """Advance (or pull back) the needle to ``depth_m`` along the guide and wait."""
        self._require_homed()
        limit = min(self.config.max_depth_m, self.context.safety.max_insertion_depth_m)
        if not math.isfinite(depth_m) or not 0.0 <= depth_m <= limit + 1e-9:
            raise NeedleError(f"insertion depth {depth_m * 1e3:.1f} mm outside "
                              f"0..{limit * 1e3:.1f} mm")
        with self._motion:
            self._stopping.clear()
            return self._move(self._angle.goal, self._depth.pulses(min(depth_m, limit)),
                              timeout_s)

    def retract(self, timeout_s: float | None = None) -> NeedleState:
        """Pull the needle fully back (depth 0) and wait. Before homing, retracts onto the
        needle's stop (a homing seek of the insertion axis alone)."""
        self._require_connected()
        with self._motion:
            self._stopping.clear()
            if not self._homed:
                cfg = self.config
                self._seek_stop(self._depth, cfg.homing_travel_m,
                                cfg.insertion_speed_m_s * cfg.homing_speed_fraction, timeout_s)
                return self._state(self._poll())
            return self._move(self._angle.goal, self._depth.pulses(0.0), timeout_s)

    def stop(self) -> None:
        """Hold both motors where they are now (goal = present position); a move running in
        another thread ends with :class:`NeedleError`. Never raises: a bus that no longer
        answers is left as it is."""
        self._stopping.set()
        if self._port is None:
            return
        try:
            with self._lock:
                self._hold()
        except DeviceError as exc:
            self.context.log.warning("%s: stop() could not hold the guide: %s", self.name, exc)

    # --- moves -------------------------------------------------------------------------
    def _require_homed(self) -> None:
        self._require_connected()
        if not self._homed:
            raise NeedleError("the needle guide must be homed first")

    def _timeout(self, timeout_s: float | None, expected_s: float) -> float:
        if timeout_s is not None:
            return timeout_s
        if self.move_timeout_s is not None:
            return self.move_timeout_s
        if self.config.move_timeout_s is not None:
            return self.config.move_timeout_s
        return 2.0 * expected_s + self.config.move_timeout_margin_s

    def _move(self, angle_goal: int, depth_goal: int, timeout_s: float | None) -> NeedleState:
        cfg = self.config
        poll = self._poll()
        self._check_faults(poll)
        expected = max(abs(angle_goal - poll[self._angle.id][2]) * abs(self._angle.per_pulse)
                       / cfg.angle_speed_rad_s,
                       abs(depth_goal - poll[self._depth.id][2]) * abs(self._depth.per_pulse)
                       / cfg.insertion_speed_m_s)
        self._sync_goals(angle_goal, depth_goal)
        goals = {self._angle.id: angle_goal, self._depth.id: depth_goal}
        deadline = time.monotonic() + self._timeout(timeout_s, expected)
        while True:
            poll = self._poll()
            self._check_faults(poll)
            if self._arrived(poll, goals):
                return self._state(poll)
            if time.monotonic() > deadline:
                self._hold_quietly()
                st = self._state(poll)
                raise DeviceTimeout(
                    f"move did not finish in {self._timeout(timeout_s, expected):.2f} s "
                    f"(guide {math.degrees(st.angle_rad):.2f}°, depth "
                    f"{st.depth_m * 1e3:.2f} mm; goals "
                    f"{math.degrees(self._angle.value(angle_goal)):.2f}°, "
                    f"{self._depth.value(depth_goal) * 1e3:.2f} mm); motors held",
                    device=self.name)
            if cfg.poll_interval_s:
                time.sleep(cfg.poll_interval_s)

    def _seek_stop(self, axis: GuideAxis, travel: float, speed: float,
                   timeout_s: float | None) -> None:
        """Drive ``axis`` toward its lower stop at ``speed`` with the homing current until
        the current rise and zero velocity show it is there; that count is its zero."""
        cfg = self.config
        target, threshold = self._start_seek(axis, travel, speed)
        limit = self._timeout(timeout_s, travel / speed)
        deadline = time.monotonic() + limit
        settled = 0
        what = "needle" if axis is self._depth else "guide"
        while settled < cfg.homing_settle_polls:
            poll = self._poll()
            self._check_faults(poll)
            _, velocity, position, current = poll[axis.id]
            settled = settled + 1 if abs(current) >= threshold and velocity == 0 else 0
            if settled == 0 and abs(position - target) <= 1:
                self._hold_quietly()
                raise DeviceFault(f"homing the {what}: no mechanical stop within "
                                  f"{travel:.3g} of travel", device=self.name)
            if time.monotonic() > deadline:
                self._hold_quietly()
                raise DeviceTimeout(f"homing the {what}: no stop reached in {limit:.2f} s",
                                    device=self.name)
            if cfg.poll_interval_s:
                time.sleep(cfg.poll_interval_s)
        self._finish_seek(axis, position)

    def _hold(self) -> None:
        poll = self._poll()
        self._sync_goals(poll[self._angle.id][2], poll[self._depth.id][2])

    def _hold_quietly(self) -> None:
        try:
            self._hold()
        except DeviceError as exc:
            self.context.log.warning("%s: could not hold the guide: %s", self.name, exc)

    # --- bus transactions --------------------------------------------------------------
    def _wire(self, fn: Callable[[], _T]) -> _T:
        """Run one SDK call under the bus lock, turning a dead port into
        DeviceDisconnected."""
        if self._port is None:
            raise DeviceDisconnected("the bus is closed", device=self.name)
        try:
            with self._lock:
                return fn()
        except (OSError, termios.error) as exc:  # serial errors are OSErrors
            raise DeviceDisconnected(f"serial port {self.config.port}: {exc}",
                                     device=self.name) from exc

    def _result(self, result: int, what: str) -> None:
        from dynamixel_sdk import (
            COMM_PORT_BUSY,
            COMM_RX_CORRUPT,
            COMM_RX_TIMEOUT,
            COMM_SUCCESS,
            COMM_TX_FAIL,
        )

        if result == COMM_SUCCESS:
            return
        if result == COMM_RX_TIMEOUT:
            raise DeviceTimeout(f"{what}: no reply", device=self.name)
        if result == COMM_RX_CORRUPT:
            raise ProtocolError(f"{what}: corrupt reply (bad CRC or truncated)",
                                device=self.name)
        if result in (COMM_TX_FAIL, COMM_PORT_BUSY):
            raise DeviceDisconnected(f"{what}: cannot write to {self.config.port}",
                                     device=self.name)
        raise ProtocolError(f"{what}: {self._ph.getTxRxResult(result)}", device=self.name)

    def _status_error(self, dxl_id: int, error: int, what: str) -> None:
        if error & 0x80:
            raise self._fault(dxl_id, self._read1(dxl_id, Reg.HARDWARE_ERROR_STATUS), what)
        if error & 0x7F:
            code = error & 0x7F
            raise DeviceFault(f"{what}: ID {dxl_id} answered "
                              f"{_ERROR_NAMES.get(code, f'error {code}')}", device=self.name)

    def _fault(self, dxl_id: int, hw_status: int, what: str) -> DeviceFault:
        names = ct.hardware_error_names(hw_status) or ("alert without error bits",)
        motor = "guide" if dxl_id == self._angle.id else "insertion"
        return DeviceFault(f"{what}: hardware error on ID {dxl_id} ({motor} motor): "
                           f"{', '.join(names)} (status 0x{hw_status:02X}); the servo has "
                           "shut down until rebooted", device=self.name)

    def _ping(self, dxl_id: int) -> None:
        model, result, error = self._wire(lambda: self._ph.ping(self._port, dxl_id))
        self._result(result, f"ping ID {dxl_id}")
        if model != ct.MODEL_NUMBER:
            raise DeviceFault(f"ID {dxl_id} is model {model}, expected XC330-T288 "
                              f"({ct.MODEL_NUMBER})", device=self.name)
        self._status_error(dxl_id, error, f"ping ID {dxl_id}")
        self._firmware[dxl_id] = self._read1(dxl_id, Reg.FIRMWARE_VERSION)

    def _read1(self, dxl_id: int, address: int) -> int:
        value, result, _ = self._wire(lambda: self._ph.read1ByteTxRx(self._port, dxl_id,
                                                                     address))
        self._result(result, f"read {address} of ID {dxl_id}")
        return int(value)

    def _write(self, dxl_id: int, address: int, size: int, value: int) -> None:
        fn = {1: self._ph.write1ByteTxRx, 2: self._ph.write2ByteTxRx,
              4: self._ph.write4ByteTxRx}[size]
        raw = value & ((1 << (8 * size)) - 1)
        result, error = self._wire(lambda: fn(self._port, dxl_id, address, raw))
        what = f"write {address} = {value} to ID {dxl_id}"
        self._result(result, what)
        self._status_error(dxl_id, error, what)

    def _sync_goals(self, angle_goal: int, depth_goal: int) -> None:
        w = self._write_goal
        w.clearParam()
        for axis, goal in ((self._angle, angle_goal), (self._depth, depth_goal)):
            w.addParam(axis.id, list((int(goal) & 0xFFFFFFFF).to_bytes(4, "little")))
            axis.goal = int(goal)
        self._result(self._wire(w.txPacket), "sync write of goal positions")

    def _poll(self) -> dict[int, tuple[int, int, int, int]]:
        """One poll: ID → (hardware error status, velocity units, position pulses, current
        mA), signed."""
        with self._lock:
            self._result(self._wire(self._read_state.txRxPacket), "sync read of motor state")
            self._result(self._wire(self._read_error.txRxPacket),
                         "sync read of hardware errors")
        out = {}
        state, errors = self._read_state, self._read_error
        for axis in (self._angle, self._depth):
            i = axis.id
            out[i] = (int(errors.getData(i, Reg.HARDWARE_ERROR_STATUS, 1)),
                      ct.to_signed(state.getData(i, Reg.PRESENT_VELOCITY, 4), 4),
                      ct.to_signed(state.getData(i, Reg.PRESENT_POSITION, 4), 4),
                      ct.to_signed(state.getData(i, Reg.PRESENT_CURRENT, 2), 2))
        return out

    def _check_faults(self, poll: dict[int, tuple[int, int, int, int]]) -> None:
        if self._stopping.is_set():
            raise NeedleError("needle guide move ended by stop(); motors held")
        for dxl_id, (hw, *_rest) in poll.items():
            if hw:
                self._hold_quietly()
                raise self._fault(dxl_id, hw, "needle guide")

    def _state(self, poll: dict[int, tuple[int, int, int, int]]) -> NeedleState:
        return guide_state(self._angle, self._depth, poll, self._homed)


def make_needle_driver(config: DxlNeedleConfig, context: BuildContext) -> DxlNeedleDriver:
    """Factory of ``needle_driver: dynamixel-ings`` (opens nothing until ``connect()``)."""
    return DxlNeedleDriver(config, context)
