"""Localisation speed and accuracy: markers, ATIR registration, organ ROI, scan plan, needle plan.

Per seed, the simulated camera captures the mannequin from 0.42 m above its markers (as the
profiles do); then, timed on that capture:

- ``keypoints/color-markers``: HSV markers, median depth, deprojection;
- ``registration/atir``: keypoint similarity + landmark-anchored point-to-plane ICP (default);
- ``registration/open3d``: the same with Open3D's plain point-to-plane ICP (``solver:
  open3d``, the paper's method) — the **baseline** every ratio is taken against;
- ``roi/skin_patch``, ``planner/multi-sweep``, ``needle/ings`` (one plan per true lesion).

Accuracy (ground truth read here only): the mapped liver centroid against the true liver,
split into the in-plane (x, y) error and the depth (z) error. The atlas body is 4 % thinner
than the mannequin, so a skin fit lifts the atlas liver by ~7 mm in depth whatever the solver.

Run:  .venv/bin/python benchmarks/registration.py [--seeds 5] [--repeats 5] [--json out.json]
      [--tiny]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.hardware.sim.camera import SimCameraConfig, SimDepthCamera
from autobiopsy.hardware.sim.world import SimWorld, WorldConfig
from autobiopsy.kinematics import RobotModel
from autobiopsy.model import Lesion, Pose, RGBDCapture
from autobiopsy.plugins.evaluation.ground_truth import liver_centroid_offset
from autobiopsy.plugins.needle.ings import IngsConfig, IngsPlanner
from autobiopsy.plugins.planning.multi_sweep import MultiSweepConfig, MultiSweepPlanner
from autobiopsy.plugins.registration.atir import AtirConfig, AtirRegistration
from autobiopsy.plugins.registration.keypoints import ColorMarkerConfig, ColorMarkerDetector

BASELINE = "registration/open3d"


def capture(world: SimWorld) -> RGBDCapture:
    """One capture from 0.42 m above the markers, stamped into B as the engine does."""
    centre = np.mean(list(world.phantom.markers.values()), axis=0)
    T_B_C = tf.make(np.diag([1.0, -1.0, -1.0]), centre + [0.0, -0.02, 0.42])
    q = RobotModel(world.description).ik(T_B_C @ tf.inverse(world.tool.T_E_C.matrix))
    world.reset_arm(q)
    cam = SimDepthCamera(SimCameraConfig(), BuildContext(world=world, slot="camera"))
    cam.connect()
    raw = cam.capture()
    pose = Pose(matrix=world.flange_pose_true() @ world.tool.T_E_C.matrix, parent="B",
                child="C")
    return raw.model_copy(update={"cloud": raw.cloud.transformed(pose), "camera_pose": pose})


def timed(fn: Callable[[], Any], n: int) -> tuple[list[float], Any]:
    """Wall times (ms) of ``n`` calls of ``fn`` after one warm-up call, and its last result."""
    out = fn()
    ms = []
    for _ in range(n):
        t0 = time.perf_counter()
        out = fn()
        ms.append((time.perf_counter() - t0) * 1e3)
    return ms, out


def run(errors: list[str], seeds: int, repeats: int) -> dict[str, Any]:
    times: dict[str, list[float]] = {}
    acc: dict[str, list[list[float]]] = {}
    ctx = BuildContext(seed=0)
    for err_name in errors:
        for seed in range(seeds):
            world = SimWorld(WorldConfig(errors=err_name), seed=seed)
            try:
                cap = capture(world)
                atlas = world.atlas()
                liver_true = world.phantom.liver_mesh_b()
                lesions = world.lesions_truth()
                tool = world.tool
            finally:
                world.close()
            det = ColorMarkerDetector(ColorMarkerConfig(), ctx)
            ms, kp = timed(lambda: det.detect(cap), repeats)  # noqa: B023
            times.setdefault("keypoints/color-markers", []).extend(ms)
            regs = {}
            for key, solver in (("registration/atir", "anchored"), (BASELINE, "open3d")):
                stage = AtirRegistration(AtirConfig(solver=solver), ctx)
                ms, reg = timed(lambda: stage.register(cap, kp, atlas), repeats)  # noqa: B023
                times.setdefault(key, []).extend(ms)
                regs[key] = (stage, reg)
                e = liver_centroid_offset(reg, atlas, liver_true)
                acc.setdefault(f"{err_name}/{key}", []).append(
                    [float(np.linalg.norm(e[:2])), float(e[2])])
            stage, reg = regs["registration/atir"]
            ms, patch = timed(lambda: stage.skin_patch(reg, atlas, cap, "liver"),  # noqa: B023
                              repeats)
            times.setdefault("roi/skin_patch", []).extend(ms)
            planner = MultiSweepPlanner(MultiSweepConfig(), ctx)
            ms, _ = timed(lambda: planner.plan(patch), repeats)  # noqa: B023
            times.setdefault("planner/multi-sweep", []).extend(ms)
            ings = IngsPlanner(IngsConfig(), ctx)
            for true in lesions:
                les = Lesion(label=true.label, centroid=true.center, extent=np.full(3, 0.016),
                             point_count=100, confidence=1.0)
                ms, _ = timed(lambda: ings.plan(les, patch, tool), repeats)  # noqa: B023
                times.setdefault("needle/ings", []).extend(ms)
    base = float(np.median(times[BASELINE]))
    res: dict[str, Any] = {}
    for key, ms in times.items():
        a = np.asarray(ms)
        res[key] = {"median_ms": float(np.median(a)), "p90_ms": float(np.percentile(a, 90)),
                    "n": len(a), "ratio_vs_open3d_icp": float(np.median(a)) / base}
    for key, rows in acc.items():
        arr = np.asarray(rows)
        res[f"accuracy/{key}"] = {
            "liver_xy_mm_median": 1e3 * float(np.median(arr[:, 0])),
            "liver_xy_mm_max": 1e3 * float(arr[:, 0].max()),
            "liver_z_mm_median": 1e3 * float(np.median(arr[:, 1])), "seeds": len(arr)}
    return res


def print_table(res: dict[str, Any]) -> None:
    print(f"{'item':<26} {'median ms':>10} {'p90 ms':>8} {'n':>5} {'x open3d ICP':>13}")
    for key, val in res.items():
        if "median_ms" in val:
            print(f"{key:<26} {val['median_ms']:>10.2f} {val['p90_ms']:>8.2f} {val['n']:>5} "
                  f"{val['ratio_vs_open3d_icp']:>13.3f}")
    print(f"\n{'liver centroid error':<40} {'xy med mm':>9} {'xy max mm':>9} {'z med mm':>9}")
    for key, val in res.items():
        if key.startswith("accuracy/"):
            print(f"{key[9:]:<40} {val['liver_xy_mm_median']:>9.2f} "
                  f"{val['liver_xy_mm_max']:>9.2f} {val['liver_z_mm_median']:>9.2f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="simulated patients per error model")
    ap.add_argument("--repeats", type=int, default=5, help="timed calls per item and seed")
    ap.add_argument("--json", type=Path, help="write the figures to this JSON file")
    ap.add_argument("--tiny", action="store_true", help="one perfect seed, one repeat (tests)")
    args = ap.parse_args(argv)
    if args.tiny:
        res = run(["perfect"], seeds=1, repeats=1)
    else:
        res = run(["perfect", "default"], seeds=args.seeds, repeats=args.repeats)
    print_table(res)
    if args.json:
        out = {"machine": platform.machine(), "python": platform.python_version(),
               "results": res}
        args.json.write_text(json.dumps(out, indent=2), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
