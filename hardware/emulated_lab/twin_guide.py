"""``needle_driver: pybullet-xm``: the simulated guide driven as ``dynamixel-ings`` drives its
two XC330-T288 servos, without the wire — the like-for-like twin of the Dynamixel adapter
on ``world: emulated-lab``.

The twin keeps two :class:`~autobiopsy.hardware.dynamixel.emulator.EmulatedServo` (the
emulator's kinematic servo model: whole encoder counts, Profile Velocity in 0.229 rpm units,
mechanical stops, the current rise at a stop) with the mechanics the emulated lab gives its
bus (the stops at 0 and past the guide's range, the guide starting at ``angle_start_rad``),
and issues the adapter's transactions in the adapter's order: the pings and firmware reads,
the configuration writes, one ``SYNC_WRITE`` of both goals per move, polls of two
``SYNC_READ``s (motor state, hardware errors), homing on the stops (needle first, then
guide) with the same current, speed and settle rule, a move ended at the first poll that
sees both motors within tolerance and still, ``state()`` and ``stop()`` one poll each.

Each packet charges the bus time the emulator charges (an instruction's bytes, then each
status packet's bytes plus the Return Delay Time, 10 bits a byte at ``baud``); the shafts'
positions then move the simulated guide and that time passes on the lab clock with the
arm's controller running in its mode
(:class:`~autobiopsy.hardware.emulated_lab.lab.GuideLabBackend`), as on the emulated lab.
No ``wait`` keyword: the engine does not hold the arm through the move's calls, as it does
not for ``dynamixel-ings``. The lab (robot controller and clock) is the one ``arm:
pybullet-kst`` drives (``world.lab``), created here when the arm has not made it.

Frames and units: guide angle in radians, depth in metres along the guide, seconds.
"""

from __future__ import annotations

import math
from typing import ClassVar

from autobiopsy.context import BuildContext
from autobiopsy.devices import Capability, NeedleDriver, NeedleState
from autobiopsy.errors import DeviceDisconnected, DeviceFault, NeedleError
from autobiopsy.hardware.dynamixel import control_table as ct
from autobiopsy.hardware.dynamixel.control_table import Reg
from autobiopsy.hardware.dynamixel.emulator import EmulatedServo, ServoSpec
from autobiopsy.hardware.dynamixel.guide_motion import (
    GuideAxis,
    GuideAxisSetup,
    Poll,
    guide_state,
)
from autobiopsy.hardware.dynamixel.protocol import StatusPacket, encode_status
from autobiopsy.hardware.emulated_lab.config import XmTwinConfig
from autobiopsy.hardware.emulated_lab.lab import EmulatedLab, GuideLabBackend, GuideMechanics
from autobiopsy.hardware.sim.world import SimWorld, world_from_context

__all__ = ["XmTwinConfig", "XmTwinNeedleDriver", "make_needle_driver", "shared_lab"]

_STATE_ADDR, _STATE_LEN = Reg.MOVING, Reg.PRESENT_POSITION + 4 - Reg.MOVING  # 122..135


def shared_lab(world: SimWorld) -> EmulatedLab:
    """The world's :class:`EmulatedLab` (``world.lab``), made and attached when it has none."""
    lab = getattr(world, "lab", None)
    if not isinstance(lab, EmulatedLab):
        lab = EmulatedLab(world)
        world.lab = lab  # type: ignore[attr-defined]
    return lab


class _Bus:
    """The two servos and the bus clock of the emulator, called in process (no bytes sent)."""

    def __init__(self, servos: dict[int, EmulatedServo], baud: int,
                 backend: GuideLabBackend) -> None:
        self.servos = servos
        self.baud = baud
        self.backend = backend

    def _advance(self, n_bytes: int, extra_s: float = 0.0) -> None:
        dt = n_bytes * 10.0 / self.baud + extra_s
        for servo in self.servos.values():
            servo.step(dt)
        self.backend.advance(dt, {i: s.shaft for i, s in self.servos.items()})

    def _replies(self, statuses: list[StatusPacket]) -> None:
        for status in statuses:
            servo = self.servos[status.id]
            self._advance(len(encode_status(status)),
                          2e-6 * servo.table[Reg.RETURN_DELAY_TIME])

    def ping(self, dxl_id: int) -> int:
        """PING: the model number."""
        self._advance(10)
        servo = self.servos[dxl_id]
        status = StatusPacket(dxl_id, 0, bytes(servo.table[0:2]) + bytes([servo.table[6]]))
        self._replies([status])
        return servo.get(Reg.MODEL_NUMBER, 2)

    def read(self, dxl_id: int, address: int, size: int) -> int:
        """READ of one register."""
        self._advance(10 + 4)
        servo = self.servos[dxl_id]
        status = StatusPacket(dxl_id, 0, bytes(servo.table[address : address + size]))
        self._replies([status])
        return int.from_bytes(status.params, "little")

    def write(self, dxl_id: int, address: int, size: int, value: int) -> int:
        """WRITE: the status packet's error code."""
        data = (value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")
        self._advance(10 + 2 + size)
        error = int(self.servos[dxl_id].write(address, data))
        self._replies([StatusPacket(dxl_id, error)])
        return error

    def sync_write(self, address: int, values: dict[int, int]) -> None:
        """SYNC_WRITE of a 4-byte register (no replies)."""
        self._advance(10 + 4 + 5 * len(values))
        for dxl_id, value in values.items():
            self.servos[dxl_id].write(address, (value & 0xFFFFFFFF).to_bytes(4, "little"))

    def sync_read(self, address: int, size: int, ids: list[int]) -> dict[int, bytes]:
        """SYNC_READ: each ID's bytes, read before any reply is on the wire."""
        self._advance(10 + 4 + len(ids))
        statuses = [StatusPacket(i, 0, bytes(self.servos[i].table[address : address + size]))
                    for i in ids]
        self._replies(statuses)
        return {s.id: s.params for s in statuses}


class XmTwinNeedleDriver(GuideAxisSetup, NeedleDriver):
    """The simulated guide on the twin of the Dynamixel bus (see the module docstring)."""

    capabilities: ClassVar[frozenset[Capability]] = frozenset({Capability.SIMULATED})
    config: XmTwinConfig

    def __init__(self, config: XmTwinConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self._bus: _Bus | None = None
        self._homed = False
        self._angle = GuideAxis(config.guide.angle_id, 0.0, 1, 0.0)
        self._depth = GuideAxis(config.guide.insertion_id, 0.0, 1, 0.0)

    @property
    def world(self) -> SimWorld:
        """The shared world."""
        return world_from_context(self.context, "needle_driver.pybullet-xm")

    # --- lifecycle ---------------------------------------------------------------------
    def _connect(self) -> None:
        world = self.world
        if world.closed:
            raise DeviceFault("the simulated world is closed", device=self.name)
        cfg, g, geom = self.config, self.config.guide, world.tool.needle_guide
        m = GuideMechanics(angle_id=g.angle_id, insertion_id=g.insertion_id,
                           angle_gear_ratio=g.angle_gear_ratio,
                           insertion_lead_m=g.insertion_lead_m,
                           angle_at_stop_rad=geom.angle_min_rad,
                           angle_start_rad=max(g.angle_start_rad, geom.angle_min_rad),
                           max_depth_m=geom.max_depth_m)
        self._mechanics = m
        lab = shared_lab(world)
        servos = {
            m.angle_id: EmulatedServo(m.angle_id, ServoSpec(
                shaft_pulses=m.angle_pulses(m.angle_start_rad), lower_stop_pulses=0.0,
                upper_stop_pulses=m.angle_pulses(geom.angle_max_rad) + 50.0)),
            m.insertion_id: EmulatedServo(m.insertion_id, ServoSpec(
                shaft_pulses=0.0, lower_stop_pulses=0.0,
                upper_stop_pulses=m.depth_pulses(m.max_depth_m))),
        }
        lab.move_guide(m.angle_start_rad, 0.0)
        self._angle = GuideAxis(m.angle_id, 2 * math.pi / ct.PULSES_PER_REV / m.angle_gear_ratio,
                                1, m.angle_at_stop_rad)
        self._depth = GuideAxis(m.insertion_id, m.insertion_lead_m / ct.PULSES_PER_REV, 1, 0.0)
        self._homed = False
        bus = self._bus = _Bus(servos, cfg.baud, GuideLabBackend(lab))
        for axis in (self._angle, self._depth):
            if bus.ping(axis.id) != ct.MODEL_NUMBER:
                raise DeviceFault(f"ID {axis.id} is not an XC330-T288", device=self.name)
            bus.read(axis.id, Reg.FIRMWARE_VERSION, 1)
        for axis in (self._angle, self._depth):
            self._configure(axis)

    def _close(self) -> None:
        self.stop()
        self._bus = None
        self._homed = False

    def describe(self) -> dict[str, str]:
        """What the twin stands for."""
        return {"model": "simulated 2 × XC330-T288 (twin of dynamixel-ings)", "serial": "",
                "firmware": "", "address": ""}

    @property
    def bus(self) -> _Bus:
        """The twin bus (from ``connect()`` on)."""
        if self._bus is None:
            raise DeviceDisconnected("the twin bus is not open", device=self.name)
        return self._bus

    # --- port API ----------------------------------------------------------------------
    def state(self) -> NeedleState:
        """Guide angle (rad), depth (m), homed, moving, currents (A), from one poll."""
        self._require_connected()
        return self._state(self._poll())

    def home(self) -> NeedleState:
        """Seek the needle's stop, then the guide's (their counts become depth 0 and the
        guide's lower angle), as ``dynamixel-ings`` does."""
        self._require_connected()
        cfg = self.config
        self._homed = False
        self._seek_stop(self._depth, cfg.homing_travel_m,
                        cfg.insertion_speed_m_s * cfg.homing_speed_fraction)
        self._seek_stop(self._angle, cfg.homing_travel_rad,
                        cfg.angle_speed_rad_s * cfg.homing_speed_fraction)
        self._homed = True
        return self._state(self._poll())

    def set_angle(self, angle_rad: float) -> NeedleState:
        """Turn the guide to ``angle_rad`` (needle retracted) and wait until it is there."""
        self._require_homed()
        geom = self.world.tool.needle_guide
        if not math.isfinite(angle_rad) or not (
                geom.angle_min_rad - 1e-9 <= angle_rad <= geom.angle_max_rad + 1e-9):
            raise NeedleError(f"guide angle {math.degrees(angle_rad):.2f}° outside "
                              f"{math.degrees(geom.angle_min_rad):.1f}..."
                              f"{math.degrees(geom.angle_max_rad):.1f}°")
        st = self._state(self._poll())
        if st.depth_m > self.config.depth_tolerance_m:
            raise NeedleError("cannot rotate the guide while the needle is inserted "
                              f"({st.depth_m * 1e3:.1f} mm)")
        return self._move(self._angle.pulses(angle_rad), self._depth.goal)

    def insert(self, depth_m: float) -> NeedleState:
        """Advance (or pull back) the needle to ``depth_m`` (m) along the guide and wait."""
        self._require_homed()
        limit = min(self.world.tool.needle_guide.max_depth_m,
                    self.context.safety.max_insertion_depth_m)
        if not math.isfinite(depth_m) or not 0.0 <= depth_m <= limit + 1e-9:
            raise NeedleError(f"insertion depth {depth_m * 1e3:.1f} mm outside "
                              f"0..{limit * 1e3:.1f} mm")
        return self._move(self._angle.goal, self._depth.pulses(min(depth_m, limit)))

    def retract(self) -> NeedleState:
        """Pull the needle fully back (before homing: seek the needle's stop)."""
        self._require_connected()
        if not self._homed:
            cfg = self.config
            self._seek_stop(self._depth, cfg.homing_travel_m,
                            cfg.insertion_speed_m_s * cfg.homing_speed_fraction)
            return self._state(self._poll())
        return self._move(self._angle.goal, self._depth.pulses(0.0))

    def stop(self) -> None:
        """Hold both motors where they are (one poll, then their positions as goals)."""
        if self._bus is None or self.world.closed:
            return
        poll = self._poll()
        self._sync_goals(poll[self._angle.id][2], poll[self._depth.id][2])

    # --- moves -------------------------------------------------------------------------
    def _require_homed(self) -> None:
        self._require_connected()
        if not self._homed:
            raise NeedleError("the needle guide must be homed first")

    def _move(self, angle_goal: int, depth_goal: int) -> NeedleState:
        cfg = self.config
        self._check_faults(self._poll())
        self._sync_goals(angle_goal, depth_goal)
        goals = {self._angle.id: angle_goal, self._depth.id: depth_goal}
        polls = 0
        while True:
            poll = self._poll()
            self._check_faults(poll)
            if self._arrived(poll, goals):
                return self._state(poll)
            polls += 1
            if polls > cfg.max_polls:
                raise DeviceFault(f"move not finished after {polls} polls", device=self.name)

    def _seek_stop(self, axis: GuideAxis, travel: float, speed: float) -> None:
        cfg = self.config
        target, threshold = self._start_seek(axis, travel, speed)
        settled = polls = 0
        while settled < cfg.homing_settle_polls:
            poll = self._poll()
            self._check_faults(poll)
            _, velocity, position, current = poll[axis.id]
            settled = settled + 1 if abs(current) >= threshold and velocity == 0 else 0
            polls += 1
            if (settled == 0 and abs(position - target) <= 1) or polls > cfg.max_polls:
                raise DeviceFault("homing: no mechanical stop reached", device=self.name)
        self._finish_seek(axis, position)

    # --- transactions ------------------------------------------------------------------
    def _write(self, dxl_id: int, address: int, size: int, value: int) -> None:
        error = self.bus.write(dxl_id, address, size, value)
        if error:
            raise DeviceFault(f"write {address} = {value} to ID {dxl_id}: error {error}",
                              device=self.name)

    def _sync_goals(self, angle_goal: int, depth_goal: int) -> None:
        self.bus.sync_write(Reg.GOAL_POSITION, {self._angle.id: int(angle_goal),
                                                self._depth.id: int(depth_goal)})
        self._angle.goal, self._depth.goal = int(angle_goal), int(depth_goal)

    def _poll(self) -> Poll:
        ids = [self._angle.id, self._depth.id]
        state = self.bus.sync_read(_STATE_ADDR, _STATE_LEN, ids)
        errors = self.bus.sync_read(Reg.HARDWARE_ERROR_STATUS, 1, ids)

        def field(data: bytes, address: int, size: int) -> int:
            off = address - _STATE_ADDR
            return int.from_bytes(data[off : off + size], "little", signed=True)

        return {i: (errors[i][0], field(state[i], Reg.PRESENT_VELOCITY, 4),
                    field(state[i], Reg.PRESENT_POSITION, 4),
                    field(state[i], Reg.PRESENT_CURRENT, 2)) for i in ids}

    def _check_faults(self, poll: Poll) -> None:
        for dxl_id, (hw, *_rest) in poll.items():
            if hw:
                raise DeviceFault(f"hardware error on ID {dxl_id}: "
                                  f"{', '.join(ct.hardware_error_names(hw))}",
                                  device=self.name)

    def _state(self, poll: Poll) -> NeedleState:
        return guide_state(self._angle, self._depth, poll, self._homed)


def make_needle_driver(config: XmTwinConfig, context: BuildContext) -> XmTwinNeedleDriver:
    """Factory of ``needle_driver: pybullet-xm`` (needs ``context.world``)."""
    if context.world is None:
        world_from_context(context, "needle_driver.pybullet-xm")  # raises the ConfigError
    return XmTwinNeedleDriver(config, context)
