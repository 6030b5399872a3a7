"""OpenIGTLink timing: frames per second and latency from :class:`IgtlImageServer` to
``plus-igtl``'s ``frame()``, and the live view's cost per frame on the engine thread.

- ``stream``: the emulator sends 512 × 512 uint8 IMAGE frames at ``--rate`` (default 60 Hz, a
  Telemed probe's upper rate through PLUS); each ``frame()`` waits for a frame newer than the
  call. ``fps`` is frames returned per second of wall time (at most the rate); ``latency_ms``
  is from the emulator packing a frame (its header timestamp, on
  the host's monotonic clock here) to ``frame()`` returning it, and ``receive_ms`` to the reader
  thread holding it (``host_time_s``).
- ``decode``: the reader's own cost per frame, in-process: header parse, CRC-64 and IMAGE
  checks, pyigtl unpack (``max_fps`` = its inverse: what one core could take).
- ``raw``: the baseline in the same process — the same message's bytes over a bare loopback
  socket (``sendall``/``recv_into``, no parsing), one way; ``latency_ratio_vs_raw`` holds
  across machines where absolute times drift.
- ``live_view``: ``Registry.notify("autobiopsy_frame_acquired", ...)`` as the engine calls it,
  with the :class:`LiveView` registered and no client, one reading pyigtl client, and one
  client that never reads; the baseline is the same call on a registry without it. Goal: the
  median under 1 ms per frame.

The exit status is 1 when a frame call fails (timeout, disconnect, corrupt data) or when the
live view's median cost per frame reaches 1 ms.

Run:  nice .venv/bin/python benchmarks/igtl.py [--frames 300] [--json out.json] [--tiny]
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
import pyigtl

from autobiopsy.components import Registry
from autobiopsy.context import BuildContext
from autobiopsy.hardware.igtl.emulator import IgtlImageServer, image_message_bytes
from autobiopsy.hardware.igtl.geometry import image_to_probe_mm
from autobiopsy.hardware.igtl.live_view import LatestMessageServer, LiveView
from autobiopsy.hardware.igtl.protocol import HEADER_SIZE, decode_message, parse_header
from autobiopsy.hardware.igtl.source import PlusIgtlConfig, PlusIgtlUltrasound
from autobiopsy.model import Pose, UltrasoundFrame

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import finish, stats_ms

SHAPE = (512, 512)
GOAL_MS = 1.0


def raw_baseline(message: bytes, n: int) -> dict[str, float]:
    """One-way transfer of ``message`` over a bare loopback TCP connection, ``n`` times."""
    listener = socket.create_server(("127.0.0.1", 0))
    done = threading.Event()
    times: list[float] = []

    def receive(conn: socket.socket) -> None:
        buf = bytearray(len(message))
        view = memoryview(buf)
        for _ in range(n):
            got = 0
            while got < len(buf):
                got += conn.recv_into(view[got:])
            times.append(time.perf_counter())
        done.set()

    client = socket.create_connection(("127.0.0.1", listener.getsockname()[1]))
    conn, _ = listener.accept()
    thread = threading.Thread(target=receive, args=(conn,), daemon=True)
    thread.start()
    sent = []
    for _ in range(n):
        sent.append(time.perf_counter())
        client.sendall(message)
        while len(times) < len(sent):  # one message in flight, like one frame per period
            time.sleep(0)
    done.wait(10)
    for s in (client, conn, listener):
        s.close()
    return stats_ms([t - s for s, t in zip(sent, times, strict=True)])


def stream(frames: int, rate_hz: float, failures: list[str]) -> dict[str, Any]:
    """``frames`` calls of ``frame()`` against the emulator."""
    image = np.random.default_rng(0).integers(0, 256, SHAPE, dtype=np.uint8)
    latency, receive = [], []
    with IgtlImageServer(lambda: image, rate_hz=rate_hz, clock=time.monotonic) as srv:
        us = PlusIgtlUltrasound(PlusIgtlConfig(port=srv.port, frame_timeout_s=2.0),
                                BuildContext(slot="ultrasound"))
        with us:
            us.frame()  # connected and streaming
            t0 = time.perf_counter()
            for _ in range(frames):
                try:
                    f = us.frame()
                except Exception as exc:  # a benchmark reports, it does not crash
                    failures.append(f"frame(): {type(exc).__name__}: {exc}")
                    continue
                now = time.monotonic()
                latency.append(now - f.timestamp)
                receive.append(float(f.host_time_s or 0.0) - f.timestamp)
            wall = time.perf_counter() - t0
            stats = dict(us.stats)
    got = len(latency)
    return {"frames": got, "rate_hz": rate_hz, "fps": round(got / wall, 2) if wall else 0.0,
            "latency": stats_ms(latency) if latency else {}, "receive": stats_ms(receive)
            if receive else {}, "reader": stats}


def decode_cost(message: bytes, n: int) -> dict[str, float]:
    """Header parse + CRC + IMAGE checks + pyigtl unpack of ``message``, ``n`` times."""
    times = []
    for _ in range(n):
        t = time.perf_counter()
        header = parse_header(message[:HEADER_SIZE])
        decode_message(header, message[HEADER_SIZE:])
        times.append(time.perf_counter() - t)
    out = stats_ms(times)
    out["max_fps"] = round(1000.0 / out["median_ms"], 1)
    return out


def _frame(k: int, image: np.ndarray) -> UltrasoundFrame:
    pose = Pose.from_rt(np.eye(3), [0.5 + 0.002 * (k % 50), 0.0, 0.2], child="U")
    return UltrasoundFrame(image=image, probe_pose=pose, index=k)


def live_view_cost(frames: int) -> dict[str, Any]:
    """Engine-thread cost of the frame hook, per client situation, vs a registry without the
    live view."""
    image = np.random.default_rng(1).integers(0, 256, SHAPE, dtype=np.uint8)
    batch = [_frame(k, image) for k in range(frames)]
    arm_state = None

    def timed(reg: Registry) -> list[float]:
        out = []
        for f in batch:
            t = time.perf_counter()
            reg.notify("autobiopsy_frame_acquired", frame=f, detections=[], arm_state=arm_state,
                       run_id="bench", run_dir="")
            out.append(time.perf_counter() - t)
            time.sleep(0.002)  # frames come at most at a few hundred Hz
        return out

    rows: dict[str, Any] = {"baseline": stats_ms(timed(Registry(autoload=False)))}
    for case in ("no_client", "reading_client", "stuck_client"):
        server = LatestMessageServer(port=0, client_buffer_bytes=4096).start()
        view = LiveView(server)
        reg = Registry(plugins=[view], autoload=False)
        peer: Any = None
        if case == "reading_client":
            peer = pyigtl.OpenIGTLinkClient("127.0.0.1", server.port)
        elif case == "stuck_client":
            peer = socket.socket()
            peer.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            peer.connect(("127.0.0.1", server.port))
        deadline = time.monotonic() + 5.0
        while case != "no_client" and server.client_count == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        try:
            rows[case] = stats_ms(timed(reg))
            rows[case]["sent_messages"] = server.sent_messages
        finally:
            if isinstance(peer, pyigtl.OpenIGTLinkClient):
                peer.stop()
            elif peer is not None:
                peer.close()
            view.close()
        rows[case]["ratio_vs_baseline"] = round(
            rows[case]["median_ms"] / max(rows["baseline"]["median_ms"], 1e-6), 2)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--rate", type=float, default=60.0, help="emulator frame rate, Hz")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--tiny", action="store_true", help="30 frames (CI smoke test)")
    args = ap.parse_args(argv)
    frames = 30 if args.tiny else args.frames
    failures: list[str] = []
    image = np.zeros(SHAPE, np.uint8)
    message = image_message_bytes(image, image_to_probe_mm((0.2, 0.2), (256.0, 0.0)),
                                  "Image_Reference", 0.0)
    data: dict[str, Any] = {
        "frames": frames, "shape": list(SHAPE), "message_bytes": len(message),
        "raw": raw_baseline(message, frames),
        "decode": decode_cost(message, frames),
        "stream": stream(frames, args.rate, failures),
        "live_view": live_view_cost(frames),
        "goal_ms": GOAL_MS, "python": platform.python_version(), "failures": failures,
    }
    s, raw = data["stream"], data["raw"]
    if s["latency"]:
        s["latency_ratio_vs_raw"] = round(s["latency"]["median_ms"] / raw["median_ms"], 2)
    worst = max(v["median_ms"] for k, v in data["live_view"].items() if k != "baseline")
    data["live_view_goal_met"] = worst < GOAL_MS
    if not data["live_view_goal_met"]:
        failures.append(f"live view median {worst:.3f} ms per frame >= {GOAL_MS} ms")

    print(f"IMAGE {SHAPE[0]}x{SHAPE[1]} uint8 ({len(message)} bytes), {frames} frames")
    print(f"raw loopback one-way       median {raw['median_ms']:.3f} ms")
    d = data["decode"]
    print(f"decode (CRC, checks, unpack) median {d['median_ms']:.3f} ms "
          f"(at most {d['max_fps']:.0f} frames/s on one core)")
    if s["latency"]:
        print(f"emulator -> frame()        {s['fps']:.1f} frames/s at {args.rate:.0f} Hz, "
              f"latency median {s['latency']['median_ms']:.3f} ms "
              f"(p95 {s['latency']['p95_ms']:.3f}, x{s['latency_ratio_vs_raw']} raw), "
              f"reader holds it after {s['receive']['median_ms']:.3f} ms")
    for case, row in data["live_view"].items():
        ratio = f" (x{row['ratio_vs_baseline']})" if "ratio_vs_baseline" in row else ""
        print(f"live view {case:<16} median {row['median_ms'] * 1000:.1f} us, p95 "
              f"{row['p95_ms'] * 1000:.1f} us per frame{ratio}")
    return finish(data, failures, args.json)


if __name__ == "__main__":
    sys.exit(main())
