"""KST adapter timing against the emulator on loopback: command round trip, and the servo
loop's achieved period and jitter with pacing on.

- ``rtt/raw``: a one-line request and reply over a bare loopback TCP socket pair (an echo
  thread), the baseline in the same process; ratios against it hold across machines where
  absolute times drift.
- ``rtt/getJointsPositions``, ``rtt/jpEEfFrelEEF``: :class:`KstClient` round trips to the
  emulator (framing, parsing, Java number formatting, the emulator's kinematics).
- ``servo/direct`` and ``servo/impedance``: :class:`KstArm` with pacing on, one set-point per
  period (the set-point command and a joint read); achieved period (median of successive
  host-clock differences), jitter (standard deviation and the 95th percentile of
  |period − nominal|), the longest call and the overruns.

The exit status is 1 when a measurement raises, when a servo loop's median period is more
than 20 % off its nominal period, or when it overran in more than 10 % of its periods.

Run:  nice .venv/bin/python benchmarks/kst.py [--calls 2000] [--periods 1000] [--json out.json]
      [--tiny]
"""

from __future__ import annotations

import argparse
import platform
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from autobiopsy.context import BuildContext
from autobiopsy.devices import ImpedanceSettings
from autobiopsy.hardware.kst.arm import KstArm, KstArmConfig
from autobiopsy.hardware.kst.client import KstClient
from autobiopsy.hardware.kst.emulator import KstEmulator

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import finish, stats_ms


def raw_rtt(calls: int) -> list[float]:
    """Round trips of one short line over a bare loopback TCP connection (echo thread)."""
    lst = socket.socket()
    lst.bind(("127.0.0.1", 0))
    lst.listen(1)

    def echo() -> None:
        conn, _ = lst.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        with conn:
            while data := conn.recv(4096):
                conn.sendall(data)

    t = threading.Thread(target=echo, daemon=True)
    t.start()
    c = socket.create_connection(lst.getsockname()[:2])
    c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    out = []
    msg = b"getJointsPositions\n"
    for _ in range(calls):
        t0 = time.perf_counter()
        c.sendall(msg)
        got = b""
        while not got.endswith(b"\n"):
            got += c.recv(4096)
        out.append(time.perf_counter() - t0)
    c.close()
    t.join(timeout=2)
    lst.close()
    return out


def client_rtt(calls: int) -> dict[str, list[float]]:
    with KstEmulator() as emu:
        cl = KstClient(*emu.address, timeout_s=2.0)
        cl.connect()
        q = cl.joints()
        joints, force = [], []
        for _ in range(calls):
            t0 = time.perf_counter()
            cl.joints()
            joints.append(time.perf_counter() - t0)
        cl.start_direct_servo()
        for _ in range(calls):
            t0 = time.perf_counter()
            cl.servo_joints_force(q)
            force.append(time.perf_counter() - t0)
        cl.stop_servo()
        cl.end()
    return {"getJointsPositions": joints, "jpEEfFrelEEF": force}


def servo_loop(periods: int, impedance: bool) -> dict[str, Any]:
    with KstEmulator() as emu:
        host, port = emu.address
        arm = KstArm(KstArmConfig(host=host, port=port, timeout_s=2.0), BuildContext(slot="arm"))
        arm.connect()
        try:
            q = arm.state().q
            if impedance:
                arm.start_impedance(ImpedanceSettings())
                call = arm.servo_impedance_setpoint
            else:
                call = arm.servo_joint_positions
            nominal = arm.control_period_s
            stamps = []
            for k in range(periods + 1):
                st = call(q + 1e-4 * np.sin(0.05 * k))
                assert st.host_time_s is not None
                stamps.append(st.host_time_s)
            stats = arm.stats()
        finally:
            arm.close()
    d = np.diff(stamps)
    dev = np.abs(d - nominal)
    return {"nominal_period_ms": nominal * 1000, "periods": periods,
            "achieved_period_median_ms": round(float(np.median(d)) * 1000, 4),
            "jitter_std_ms": round(float(np.std(d)) * 1000, 4),
            "jitter_p95_ms": round(float(np.percentile(dev, 95)) * 1000, 4),
            "max_call_ms": round(stats["max_call_s"] * 1000, 4),
            "overruns": stats["overruns"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--periods", type=int, default=1000)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--tiny", action="store_true", help="50 calls, 40 servo periods")
    args = ap.parse_args(argv)
    calls, periods = (50, 40) if args.tiny else (args.calls, args.periods)
    failures: list[str] = []
    raw = stats_ms(raw_rtt(calls))
    rtt = {name: stats_ms(v) for name, v in client_rtt(calls).items()}
    for r in rtt.values():
        r["ratio_vs_raw"] = round(r["median_ms"] / raw["median_ms"], 2)
    servo = {"direct": servo_loop(periods, impedance=False),
             "impedance": servo_loop(max(5, periods // 6), impedance=True)}
    for name, s in servo.items():
        if abs(s["achieved_period_median_ms"] / s["nominal_period_ms"] - 1.0) > 0.2:
            failures.append(f"servo/{name}: median period {s['achieved_period_median_ms']} ms vs "
                            f"{s['nominal_period_ms']} ms nominal")
        if s["overruns"] > 0.1 * s["periods"]:
            failures.append(f"servo/{name}: {s['overruns']} overruns in {s['periods']} periods")
    data = {"benchmark": "kst", "tiny": args.tiny, "python": platform.python_version(),
            "rtt": {"raw": raw, **rtt}, "servo": servo, "failures": failures}
    print(f"{'case':<28}{'median ms':>11}{'p95 ms':>9}{'× raw':>8}")
    print(f"{'rtt/raw socket':<28}{raw['median_ms']:>11.3f}{raw['p95_ms']:>9.3f}{1.0:>8.2f}")
    for name, r in rtt.items():
        print(f"{'rtt/' + name:<28}{r['median_ms']:>11.3f}{r['p95_ms']:>9.3f}"
              f"{r['ratio_vs_raw']:>8.2f}")
    for name, s in servo.items():
        print(f"servo/{name:<22} period {s['achieved_period_median_ms']:.3f} ms "
              f"(nominal {s['nominal_period_ms']:.1f}), jitter sd {s['jitter_std_ms']:.3f} ms, "
              f"p95 {s['jitter_p95_ms']:.3f} ms, overruns {s['overruns']}/{s['periods']}")
    return finish(data, failures, args.json)


if __name__ == "__main__":
    sys.exit(main())
