"""RealSense recording and playback cost: ``.db3`` files written through ``rs.software_device``
+ ``rs.recorder`` and played back through ``camera: realsense`` (``rs.pipeline``, non-real-time
playback), 640 × 480 depth z16 and colour rgb8.

- ``aligned``: depth recorded in the colour stream's geometry (as the simulated camera's
  captures are): no ``rs.align``, ``rs.pointcloud`` only.
- ``offset_imager``: depth from an imager 15 mm to the side with its own intrinsics (as a
  D435i's): ``rs.align`` to colour, then ``rs.pointcloud``.

Per case: the writer's time per frameset, the file's size per frameset, ``capture()`` wall
time (median, p95) and the playback rate it allows, and whether every written frameset came
back (count, and the largest depth difference on the aligned case, which is lossless).

Two facts about the SDK the adapter works around, measured with the raw SDK: the holes
``rs.align`` leaves when depth is already in the colour geometry, and how often a one-frameset
recording's frameset is lost for each way of starting a non-real-time playback.

The exit status is 1 when a frameset is lost or a capture fails.

Run:  nice .venv/bin/python benchmarks/realsense.py [--frames 120] [--starts 40]
      [--json out.json] [--tiny]
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from autobiopsy.context import BuildContext
from autobiopsy.errors import DeviceDisconnected
from autobiopsy.hardware.realsense.camera import RealSenseCamera, RealSenseConfig
from autobiopsy.hardware.realsense.recording import RecordingWriter, StreamGeometry

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import finish

SIZE = (480, 640)
K_COLOR = np.array([[612.25, 0.0, 318.5], [0.0, 611.75, 241.25], [0.0, 0.0, 1.0]])
K_DEPTH = np.array([[385.5, 0.0, 321.0], [0.0, 385.5, 238.5], [0.0, 0.0, 1.0]])
DEPTH_SCALE_M = 1e-4


def _frames(n: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` (rgb, depth m) pairs: a tilted plane 0.4–0.7 m with 1 mm noise, textured colour."""
    rng = np.random.default_rng(seed)
    u = np.mgrid[0 : SIZE[0], 0 : SIZE[1]][1].astype(float)
    out = []
    for _ in range(n):
        depth = 0.4 + 0.3 * u / SIZE[1] + rng.normal(0.0, 1e-3, SIZE)
        rgb = rng.integers(0, 256, (*SIZE, 3), dtype=np.uint8)
        out.append((rgb, depth))
    return out


def _case(name: str, frames: list[tuple[np.ndarray, np.ndarray]], folder: Path,
          failures: list[str]) -> dict[str, Any]:
    path = folder / f"{name}.db3"
    offset = name == "offset_imager"
    T = np.eye(4)
    if offset:
        T[:3, 3] = [-0.015, 0.0, 0.0]
    t0 = time.perf_counter()
    with RecordingWriter(path, color=StreamGeometry.of(K_COLOR, SIZE),
                         depth=StreamGeometry.of(K_DEPTH if offset else K_COLOR, SIZE),
                         T_color_depth=T, depth_scale_m=DEPTH_SCALE_M) as rec:
        for i, (rgb, depth) in enumerate(frames):
            rec.write(rgb=rgb, depth_m=depth, timestamp_s=i / 30)
    write_s = time.perf_counter() - t0
    cam = RealSenseCamera(RealSenseConfig(source=f"file:{path}", timeout_s=10.0),
                          BuildContext(slot="camera"))
    times: list[float] = []
    max_err_mm = 0.0
    with cam:
        for i in range(len(frames) + 1):
            t = time.perf_counter()
            try:
                cap = cam.capture()
            except DeviceDisconnected:  # the end of the recording
                break
            times.append(time.perf_counter() - t)
            if not offset:
                expected = np.rint(frames[i][1] / DEPTH_SCALE_M) * DEPTH_SCALE_M
                max_err_mm = max(max_err_mm, float(np.abs(cap.depth - expected).max()) * 1e3)
    if len(times) != len(frames):
        failures.append(f"{name}: {len(times)} of {len(frames)} framesets came back")
    a = np.asarray(times) * 1e3 if times else np.asarray([np.nan])
    median = float(np.median(a))
    row = {"case": name, "frames": len(frames), "played": len(times),
           "write_ms_per_frame": round(write_s * 1e3 / len(frames), 3),
           "file_kb_per_frame": round(path.stat().st_size / 1024 / len(frames), 1),
           "capture_median_ms": round(median, 3),
           "capture_p95_ms": round(float(np.percentile(a, 95)), 3),
           "playback_fps": round(1e3 / median, 1) if median > 0 else 0.0}
    if not offset:
        row["max_depth_error_mm"] = round(max_err_mm, 4)
    return row


def align_identity_holes(folder: Path) -> dict[str, int]:
    """Pixels ``rs.align`` leaves empty when depth already has the colour stream's geometry
    (same K, identity extrinsics): one tilted plane, 0.5–0.68 m, through the raw SDK."""
    import pyrealsense2 as rs

    v, u = np.mgrid[0 : SIZE[0], 0 : SIZE[1]].astype(float)
    depth = 0.5 + 2e-4 * u + 1e-4 * v
    path = folder / "identity.db3"
    with RecordingWriter(path, color=StreamGeometry.of(K_COLOR, SIZE),
                         depth_scale_m=DEPTH_SCALE_M) as rec:
        rec.write(rgb=np.zeros((*SIZE, 3), np.uint8), depth_m=depth, timestamp_s=0.0)
    pipe, cfg = rs.pipeline(), rs.config()
    cfg.enable_device_from_file(str(path), repeat_playback=False)
    pb = cfg.resolve(pipe).get_device().as_playback()
    pb.set_real_time(False)
    pb.pause()
    pipe.start(cfg)
    pb.resume()
    try:
        frames = rs.align(rs.stream.color).process(pipe.wait_for_frames(10000))
        aligned = np.asanyarray(frames.get_depth_frame().get_data())
    finally:
        pipe.stop()
    return {"valid_pixels": int(depth.size), "holes": int(np.count_nonzero(aligned == 0))}


def start_losses(folder: Path, starts: int) -> dict[str, dict[str, int]]:
    """One-frameset recordings opened ``starts`` times per way of starting the playback in
    non-real-time mode; how often the pipeline hands out no frameset at all: ``after_start``
    (``set_real_time(False)`` after ``pipeline.start``), ``before_start`` (on the resolved
    device before it) and ``paused`` (also paused before start, resumed after: the adapter's
    way)."""
    import pyrealsense2 as rs

    path = folder / "one.db3"
    with RecordingWriter(path, color=StreamGeometry.of(K_COLOR, SIZE),
                         depth_scale_m=DEPTH_SCALE_M) as rec:
        rec.write(rgb=np.zeros((*SIZE, 3), np.uint8), depth_m=np.full(SIZE, 0.5),
                  timestamp_s=0.0)
    out: dict[str, dict[str, int]] = {}
    for way in ("after_start", "before_start", "paused"):
        lost = 0
        for _ in range(starts):
            pipe, cfg = rs.pipeline(), rs.config()
            cfg.enable_device_from_file(str(path), repeat_playback=False)
            if way == "after_start":
                pipe.start(cfg).get_device().as_playback().set_real_time(False)
            else:
                pb = cfg.resolve(pipe).get_device().as_playback()
                pb.set_real_time(False)
                if way == "paused":
                    pb.pause()
                pipe.start(cfg)
                if way == "paused":
                    pb.resume()
            ok, _ = pipe.try_wait_for_frames(2000)
            lost += not ok
            pipe.stop()
        out[way] = {"starts": starts, "lost": lost}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--starts", type=int, default=40,
                    help="playback starts per way of starting it")
    ap.add_argument("--tiny", action="store_true", help="5 framesets per case, 5 starts")
    args = ap.parse_args(argv)
    n = 5 if args.tiny else args.frames
    starts = 5 if args.tiny else args.starts
    extra: dict[str, Any] = {}
    failures: list[str] = []
    rows: list[dict[str, Any]] = []
    frames = _frames(n)
    with tempfile.TemporaryDirectory(prefix="autobiopsy-bench-realsense-") as tmp:
        for name in ("aligned", "offset_imager"):
            try:
                rows.append(_case(name, frames, Path(tmp), failures))
            except Exception as exc:  # a failed measurement is a failed benchmark
                failures.append(f"{name}: {type(exc).__name__}: {exc}")
        try:
            extra["align_identity"] = align_identity_holes(Path(tmp))
            extra["start_losses"] = start_losses(Path(tmp), starts)
        except Exception as exc:
            failures.append(f"sdk checks: {type(exc).__name__}: {exc}")
    import pyrealsense2 as rs

    data = {"benchmark": "realsense", "tiny": args.tiny, "python": platform.python_version(),
            "pyrealsense2": getattr(rs, "__version__", ""), "frames": n, "rows": rows,
            **extra, "failures": failures}
    print(f"{'case':<15}{'played':>8}{'write ms':>10}{'kB/frame':>10}{'capture ms':>12}"
          f"{'p95 ms':>9}{'fps':>8}")
    for r in rows:
        print(f"{r['case']:<15}{r['played']:>4}/{r['frames']:<3}{r['write_ms_per_frame']:>10.2f}"
              f"{r['file_kb_per_frame']:>10.1f}{r['capture_median_ms']:>12.2f}"
              f"{r['capture_p95_ms']:>9.2f}{r['playback_fps']:>8.1f}")
    if "align_identity" in extra:
        a = extra["align_identity"]
        print(f"rs.align with identical geometry: {a['holes']} holes in {a['valid_pixels']} "
              "valid depth pixels")
    for way, c in extra.get("start_losses", {}).items():
        print(f"playback start {way:<13} frameset lost in {c['lost']} of {c['starts']}")
    return finish(data, failures, args.json)


if __name__ == "__main__":
    sys.exit(main())
