"""Dynamixel needle-guide timing on a pseudo-terminal: sync read and sync write of the two
XC330-T288 servos against :class:`DxlBusEmulator`, and one driver poll.

- ``raw``: the baseline in the same process — a sync-read-sized exchange (16 bytes out,
  50 back) over a bare pty with an echo thread, through pyserial as the SDK uses it; ratios
  against it hold across machines where absolute times drift.
- ``sync_read``: ``GroupSyncRead`` of Moving..Present Position (122–135) for both IDs.
- ``sync_write``: ``GroupSyncWrite`` of Goal Position for both IDs (no reply on the bus).
- ``driver_poll``: ``DxlNeedleDriver.state()`` — both sync reads and the unit conversion.

A pty has no baud timing, so the wall times are the software's cost; ``bus_ms`` is what the
same bytes take on a 57 600-baud wire (the emulator's bus clock per call).

The exit status is 1 when a call fails (a communication result other than success, or an
exception).

Run:  nice .venv/bin/python benchmarks/dynamixel.py [--calls 2000] [--json out.json] [--tiny]
"""

from __future__ import annotations

import argparse
import os
import platform
import pty
import sys
import threading
import time
import tty
from pathlib import Path
from typing import Any

import serial
from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, GroupSyncWrite, PacketHandler, PortHandler

from autobiopsy.context import BuildContext
from autobiopsy.hardware.dynamixel.control_table import Reg
from autobiopsy.hardware.dynamixel.emulator import DxlBusEmulator, ServoSpec
from autobiopsy.hardware.dynamixel.needle_guide import DxlNeedleConfig, DxlNeedleDriver

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import finish, stats_ms

IDS = (1, 2)
#: Extra wait for a reply beyond the SDK's bound, ms: the emulator thread shares the GIL with
#: the SDK's busy-waiting reads, and on a loaded machine a reply can take longer than the
#: ~37 ms the SDK allows (a real bus answers in its wire time).
REPLY_MARGIN_MS = 500.0


class _Port(PortHandler):  # type: ignore[misc]
    def setPacketTimeout(self, packet_length: int) -> None:
        super().setPacketTimeout(packet_length)
        self.packet_timeout += REPLY_MARGIN_MS


def raw_exchange(calls: int) -> list[float]:
    """16 bytes out, 50 bytes back over a bare pty (echo thread answering 50 bytes)."""
    master, slave = pty.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    stop = threading.Event()

    def echo() -> None:
        while not stop.is_set():
            data = os.read(master, 64)
            if data == b"q" * 16:
                return
            os.write(master, b"\x55" * 50)

    thread = threading.Thread(target=echo, daemon=True)
    thread.start()
    ser = serial.Serial(os.ttyname(slave), 57600, timeout=1.0)
    out = []
    try:
        for _ in range(calls):
            t = time.perf_counter()
            ser.write(b"\x00" * 16)
            got = ser.read(50)
            out.append(time.perf_counter() - t)
            if len(got) != 50:
                raise RuntimeError("raw pty exchange lost bytes")
    finally:
        stop.set()
        ser.write(b"q" * 16)
        thread.join(timeout=2)
        ser.close()
        os.close(master)
        os.close(slave)
    return out


def sdk_calls(calls: int, failures: list[str]) -> dict[str, Any]:
    """Sync read and sync write through the SDK against the emulator."""
    specs = {i: ServoSpec() for i in IDS}
    with DxlBusEmulator(specs) as emu:
        port, ph = _Port(emu.port), PacketHandler(2.0)
        if not (port.openPort() and port.setBaudRate(57600)):
            failures.append("cannot open the emulator's pty")
            return {}
        read = GroupSyncRead(port, ph, Reg.MOVING, 14)
        write = GroupSyncWrite(port, ph, Reg.GOAL_POSITION, 4)
        for i in IDS:
            read.addParam(i)
            write.addParam(i, [0, 0, 0, 0])
        out: dict[str, Any] = {}
        bus0 = emu.now
        ph.ping(port, IDS[0])
        ping_bus = emu.now - bus0  # a ping after each loop waits until the bus is served
        for name, call in (("sync_read", read.txRxPacket), ("sync_write", write.txPacket)):
            times, bus0 = [], emu.now
            for _ in range(calls):
                t = time.perf_counter()
                result = call()
                times.append(time.perf_counter() - t)
                if result != COMM_SUCCESS:
                    failures.append(f"{name}: {ph.getTxRxResult(result)}")
                    break
            ph.ping(port, IDS[0])
            bus = (emu.now - bus0 - ping_bus) / max(len(times), 1)
            out[name] = {**stats_ms(times), "bus_ms": round(bus * 1e3, 3)}
        port.closePort()
    return out


def driver_poll(calls: int) -> dict[str, Any]:
    """``DxlNeedleDriver.state()`` against the emulator (two sync reads + conversion)."""
    specs = {i: ServoSpec() for i in IDS}
    with DxlBusEmulator(specs) as emu:
        cfg = DxlNeedleConfig(port=emu.port, angle_id=IDS[0], insertion_id=IDS[1],
                              reply_margin_s=REPLY_MARGIN_MS / 1e3)
        with DxlNeedleDriver(cfg, BuildContext(slot="needle_driver")) as drv:
            times, bus0 = [], emu.now
            for _ in range(calls):
                t = time.perf_counter()
                drv.state()
                times.append(time.perf_counter() - t)
            return {**stats_ms(times),
                    "bus_ms": round((emu.now - bus0) / max(len(times), 1) * 1e3, 3)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--tiny", action="store_true", help="50 calls of each")
    args = ap.parse_args(argv)
    calls = 50 if args.tiny else args.calls
    failures: list[str] = []
    cases: dict[str, Any] = {}
    try:
        cases["raw"] = stats_ms(raw_exchange(calls))
        cases.update(sdk_calls(calls, failures))
        cases["driver_poll"] = driver_poll(calls)
    except Exception as exc:  # a failed measurement is a failed benchmark
        failures.append(f"{type(exc).__name__}: {exc}")
    if "raw" in cases:
        for c in cases.values():
            c["ratio_vs_raw"] = round(c["median_ms"] / cases["raw"]["median_ms"], 2)
    data = {"benchmark": "dynamixel", "tiny": args.tiny, "python": platform.python_version(),
            "calls": calls, "cases": cases, "failures": failures}
    print(f"{'case':<14}{'median ms':>11}{'p95 ms':>9}{'× raw':>8}{'57600-baud bus ms':>19}")
    for name, c in cases.items():
        bus = f"{c['bus_ms']:.3f}" if "bus_ms" in c else "-"
        print(f"{name:<14}{c['median_ms']:>11.3f}{c['p95_ms']:>9.3f}"
              f"{c.get('ratio_vs_raw', 1.0):>8.2f}{bus:>19}")
    return finish(data, failures, args.json)


if __name__ == "__main__":
    sys.exit(main())
