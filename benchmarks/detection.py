"""Detection quality and speed: ``hough`` (Circle Hough Transform alone) vs ``cht-cir``
(Hough + circular-intensity rejection) on B-mode frames with known lesions, from two sources:
the project's own simulator (``--set own``) and the shipped external set made by an independent
simulator (``--set external``: ``datasets/us_pymust``, see ``scripts/make_us_dataset.py``), plus
worst-case frames for the timing. OpenCV runs on one thread (``cv2.setNumThreads(1)``).

**External set.** PyMUST frames (C5-2v convex array, 512 x 512 at 0.2 mm) with 0–2 round
inclusions of 5–20 mm at ±6 / ±10 dB. Bright inclusions are scored with both detectors in
their default (hyperechoic) mode, dark ones with both in hypoechoic mode; per (size, contrast)
rows of lesions, true positives and centre error; a detection matching no inclusion of its
polarity within ``0.5·r + 1 mm`` is a false positive, one matching an inclusion smaller than
10 mm counts neither way in the ≥ 10 mm precision. Times per frame: median, 95th percentile
and maximum, wall and thread CPU time (the criteria use CPU time: the machine is shared).

**Held-out** (``--set heldout``, and in ``--set all`` when present): frames of the same
generator made after the detector's last change (``datasets/us_pymust_heldout``), scored the
same way, to show the changes were not fitted to the 25 shipped frames. The external part also
times ``cht-cir`` without its issue-13 parts (:data:`BEFORE_ISSUE13_PARTS`) in the same process
and prints the CPU median ratio.

**Worst case.** Synthetic frames that maximise the detector's work (dense bright discs, blob
texture, white noise, rings, a checkerboard): only their time is reported, with the others'.

**Own set** (below).

Frames are rendered by the simulated scanner (``BModeSimulator``) from the simulated phantom
(``Phantom``: mannequin, agar block, foam targets) with the probe pressed 6 mm into the skin,
along the local skin normal, at seeded positions over the agar block and yaws within ±10°.
The phantom holds four lesions of one diameter (5, 10, 15 or 20 mm) in two rows, so a frame
shows 0, 1 or 2 of them; poses are drawn until a third of the frames has each count. Tissue is
rigid here (no probe compression): the benchmark measures the image-side detection.

Ground truth (evaluation only) comes from the phantom's lesion list: a lesion is *present* in
a frame if the image plane passes within half a radius of its centre (cross-section ≥ 0.87 r)
and its cross-section circle lies inside the imaged sector; it is *partial* if the plane cuts
it otherwise (detections of partial lesions count neither way). A detection is a true
positive if its centre lies within ``0.5·rc + 1 mm`` of a present lesion's cross-section centre
(rc: cross-section radius; greedy nearest matching), else a false positive.

Noise levels (the error model's ultrasound terms): ``none`` (the perfect model: no speckle,
noise or clutter), ``default`` (speckle, −45 dB electronic noise, echo clutter 1) and ``high``
(speckle, −35 dB, clutter 2.5).

A second part scans one lesion per size with an elevational sweep of probe poses (0.5 mm
steps, true poses), detects with ``cht-cir``, lifts the target pixels to B and clusters them
with ``dbscan``, and reports the centroid error against the phantom's lesion centre
(``none`` noise is the perfect error model's ultrasound).

The exit status is 1 when a cell got fewer frames than ``--frames`` (the pose sampler could
not fill its 0/1/2-lesion quotas); any error raised by a detector also ends it with status 1.

The exit status is also 1 when the external set is asked for and not found.

Run:  .venv/bin/python benchmarks/detection.py [--set all|own|external|heldout] [--frames 60]
      [--json out.json] [--tiny]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

import autobiopsy
from autobiopsy import transforms as tf
from autobiopsy.hardware.sim.error_model import UltrasoundNoise
from autobiopsy.hardware.sim.phantom import Phantom, PhantomConfig
from autobiopsy.hardware.sim.ultrasound_model import BModeSimulator
from autobiopsy.imaging import detections_to_points
from autobiopsy.model import Pose, UltrasoundFrame

NOISE_LEVELS: dict[str, UltrasoundNoise] = {
    "none": UltrasoundNoise(speckle=False, electronic_noise_db=None, echo_clutter=0.0),
    "default": UltrasoundNoise(),
    "high": UltrasoundNoise(speckle=True, electronic_noise_db=-35.0, echo_clutter=2.5),
}
SIZES_MM = (5.0, 10.0, 15.0, 20.0)
ROOT = Path(__file__).resolve().parents[1]
EXTERNAL_DIR = ROOT / "datasets" / "us_pymust"
HELDOUT_DIR = ROOT / "datasets" / "us_pymust_heldout"
"""Frames of the same generator (same seed, indices the shipped set does not hold), made
after the detector's last change: the held-out check (``--set heldout``)."""
BEFORE_ISSUE13_PARTS = {"radius_search": None, "suppress_candidates": False,
                        "retest_alternatives": False}
"""``cht-cir`` without the best-radius pre-screen, the candidate suppression and the retest:
its time is measured next to the default's, in the same process, as the baseline."""
REFERENCE_REV = "945d86d"
"""The detector (``plugins/detection`` at this commit) the external part times in the same
process as the current one (``--reference``): the detector before the work-bounding pass of
issue 13. Its CPU median ratio is printed."""
CHT_CIR_PARAMS: dict[str, Any] = {}
"""Settings of the current ``cht-cir`` other than its defaults (``--params``), for measuring
a setting on every set with the same command."""
POLARITIES = ("hyperechoic", "hypoechoic")
BIG_MM = 10.0
DETECTORS = ("hough", "cht-cir")
INDENT_M = 0.006
# Two rows of two lesions: (dx, dy, depth) from the agar centre, metres.
LAYOUT = [(-0.020, -0.022, 0.040), (0.020, -0.022, 0.062),
          (-0.020, 0.022, 0.066), (0.020, 0.022, 0.046)]


@dataclass(frozen=True)
class Truth:
    """One lesion's cross-section in a frame, pixels."""

    x: float
    y: float
    r: float
    present: bool


@dataclass(frozen=True)
class Sample:
    frame: UltrasoundFrame
    truth: list[Truth]

    @property
    def present(self) -> int:
        return sum(t.present for t in self.truth)


def make_phantom(diameter_mm: float, seed: int) -> Phantom:
    """The default phantom with the benchmark's four lesions of one diameter."""
    cfg = PhantomConfig(lesion_offsets_m=LAYOUT,
                        lesion_diameters_m=[diameter_mm / 1000.0] * len(LAYOUT))
    return Phantom(cfg, seed=seed)


def probe_pose(phantom: Phantom, x: float, y: float, yaw: float) -> np.ndarray:
    """``T_B^U``: probe face pressed ``INDENT_M`` into the skin at (x, y), z along the inward
    normal, image plane yawed by ``yaw`` about it."""
    xy = np.array([[x, y]])
    h = float(phantom.skin_height(xy)[0])
    n = phantom.skin_normal(xy)[0]
    R = tf.look_rotation(-n) @ tf.rotz(yaw)
    return tf.make(R, np.array([x, y, h]) - INDENT_M * n)


def truths(phantom: Phantom, sim: BModeSimulator, T_B_U: np.ndarray) -> list[Truth]:
    """Cross-sections of the phantom's lesions in the frame at ``T_B_U`` (evaluation only)."""
    T_U_B = tf.inverse(T_B_U)
    half_slice = sim.probe.elevation_thickness_m / 2.0
    h, w = sim.shape
    out = []
    for les in phantom.lesions:
        c = tf.apply(T_U_B, les.center)
        R = les.radius_m
        if abs(c[1]) >= R + half_slice:
            continue
        rc = float(np.sqrt(max(R * R - c[1] ** 2, 0.0)))
        px = sim.pixel_of_u(c)[0]
        rpx = rc * 1000.0 / sim.spacing_mm[0]
        ang = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
        ring = np.column_stack([px[0] + rpx * np.cos(ang), px[1] + rpx * np.sin(ang)])
        ij = np.round(ring).astype(int)
        inside = bool(np.all((ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0)
                             & (ij[:, 1] < h)))
        if inside:
            inside = bool(np.all(sim.sector_mask[ij[:, 1], ij[:, 0]]))
        out.append(Truth(float(px[0]), float(px[1]), rpx,
                         present=inside and abs(c[1]) <= 0.5 * R))
    return out


def sample_poses(phantom: Phantom, sim: BModeSimulator, n: int,
                 rng: np.random.Generator) -> list[np.ndarray]:
    """``n`` probe poses over the agar block, about a third showing 0, 1 and 2 lesions."""
    cfg = phantom.config
    centre = np.asarray(cfg.center_xy_m) + np.asarray(cfg.agar_center_m)
    quota = [n - 2 * (n // 3), n // 3, n // 3]  # frames with 0, 1, 2 present lesions
    poses: list[np.ndarray] = []
    for _ in range(200 * n):
        if len(poses) >= n:
            break
        x = centre[0] + rng.uniform(-0.03, 0.03)
        y = centre[1] + rng.uniform(-0.045, 0.045)
        T = probe_pose(phantom, x, y, rng.uniform(-np.deg2rad(10), np.deg2rad(10)))
        k = min(sum(t.present for t in truths(phantom, sim, T)), 2)
        if quota[k] > 0:
            quota[k] -= 1
            poses.append(T)
    return poses


def render(phantom: Phantom, sim: BModeSimulator, poses: list[np.ndarray]) -> list[Sample]:
    out = []
    for i, T in enumerate(poses):
        img = sim.render(phantom.tissue, T, targets=phantom.lesions)
        frame = UltrasoundFrame(image=img, spacing_mm=sim.spacing_mm, index=i,
                                probe_pose=Pose(matrix=T, parent="B", child="U"))
        out.append(Sample(frame, truths(phantom, sim, T)))
    return out


def score(detector: Any, samples: list[Sample], spacing_mm: float) -> dict[str, Any]:
    """Precision, recall, centre error (mm) and time per frame (ms) of ``detector``."""
    tp = fp = fn = 0
    errors: list[float] = []
    times: list[float] = []
    cpu: list[float] = []
    for s in samples:
        c0 = time.thread_time()
        t0 = time.perf_counter()
        dets = detector.detect(s.frame)
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        present = [t for t in s.truth if t.present]
        partial = [t for t in s.truth if not t.present]
        used: set[int] = set()
        for d in dets:
            cx, cy = float(d.center_px[0]), float(d.center_px[1])
            best, best_e = -1, np.inf
            for j, t in enumerate(present):
                e = float(np.hypot(cx - t.x, cy - t.y))
                if j not in used and e <= 0.5 * t.r + 1.0 / spacing_mm and e < best_e:
                    best, best_e = j, e
            if best >= 0:
                used.add(best)
                tp += 1
                errors.append(best_e * spacing_mm)
            elif not any(np.hypot(cx - t.x, cy - t.y) <= t.r + 1.0 / spacing_mm
                         for t in partial):
                fp += 1
        fn += len(present) - len(used)
    return {
        "frames": len(samples),
        "lesions": tp + fn,
        "tp": tp, "fp": fp, "fn": fn,
        "precision": tp / (tp + fp) if tp + fp else 1.0,
        "recall": tp / (tp + fn) if tp + fn else 1.0,
        "fp_per_frame": fp / max(len(samples), 1),
        "centre_error_mm_mean": float(np.mean(errors)) if errors else None,
        "centre_error_mm_median": float(np.median(errors)) if errors else None,
        "ms_median": float(np.median(times) * 1e3) if times else None,
        "cpu_ms_median": float(np.median(cpu) * 1e3) if cpu else None,
        "_times_ms": [t * 1e3 for t in times],
        "_cpu_ms": [t * 1e3 for t in cpu],
    }


def pooled(cells: list[dict[str, Any]]) -> dict[str, Any]:
    tp = sum(c["tp"] for c in cells)
    fp = sum(c["fp"] for c in cells)
    fn = sum(c["fn"] for c in cells)
    return {"frames": sum(c["frames"] for c in cells), "lesions": tp + fn,
            "tp": tp, "fp": fp, "fn": fn,
            "precision": tp / (tp + fp) if tp + fp else 1.0,
            "recall": tp / (tp + fn) if tp + fn else 1.0}


def run(sizes: tuple[float, ...] = SIZES_MM, noises: tuple[str, ...] = tuple(NOISE_LEVELS),
        frames: int = 60, seed: int = 0, params: dict[str, Any] | None = None
        ) -> dict[str, Any]:
    """The whole benchmark; returns the JSON-ready results. ``params``: settings of
    ``cht-cir`` other than its defaults (:data:`CHT_CIR_PARAMS` when None)."""
    cir = CHT_CIR_PARAMS if params is None else params
    detectors = {name: autobiopsy.create("detector", name, **(cir if name == "cht-cir" else {}))
                 for name in DETECTORS}
    cells: list[dict[str, Any]] = []
    for size in sizes:
        phantom = make_phantom(size, seed)
        geometry = BModeSimulator(seed=seed)
        poses = sample_poses(phantom, geometry, frames,
                             np.random.default_rng([seed, int(size * 10)]))
        for noise in noises:
            sim = BModeSimulator(noise=NOISE_LEVELS[noise], seed=seed + 1)
            samples = render(phantom, sim, poses)
            for name, det in detectors.items():
                det.detect(samples[0].frame)  # warm-up (OpenCV allocations)
                cell = score(det, samples, sim.spacing_mm[0])
                cells.append({"size_mm": size, "noise": noise, "detector": name, **cell})
    summary: dict[str, Any] = {}
    for noise in noises:
        for name in DETECTORS:
            big = [c for c in cells if c["noise"] == noise and c["detector"] == name
                   and c["size_mm"] >= 10.0]
            if big:
                summary[f"{noise}/{name}/>=10mm"] = pooled(big)
        times = {name: [t for c in cells if c["noise"] == noise and c["detector"] == name
                        for t in c["_times_ms"]] for name in DETECTORS}
        if all(times.values()):
            med = {name: float(np.median(v)) for name, v in times.items()}
            summary[f"{noise}/ms_median"] = med
            summary[f"{noise}/ms_ratio_cht-cir_vs_hough"] = med["cht-cir"] / med["hough"]
            cpu = {name: [t for c in cells if c["noise"] == noise and c["detector"] == name
                          for t in c["_cpu_ms"]] for name in DETECTORS}
            summary[f"{noise}/cpu_ms_median"] = {n: float(np.median(v)) for n, v in cpu.items()}
            summary[f"{noise}/cpu_ms_p95"] = {n: float(np.percentile(v, 95))
                                              for n, v in cpu.items()}
    key = "default/cht-cir/>=10mm"
    if key in summary and "default/ms_median" in summary:
        cir, hough = summary[key], summary["default/hough/>=10mm"]
        summary["criteria"] = {
            "cht-cir precision >= 0.95 (>= 10 mm, default noise)": cir["precision"] >= 0.95,
            "cht-cir recall >= 0.9 (>= 10 mm, default noise)": cir["recall"] >= 0.9,
            "hough precision far lower (< 0.5)": hough["precision"] < 0.5,
            "cht-cir median <= 4 ms CPU per frame (default noise)":
                summary["default/cpu_ms_median"]["cht-cir"] <= 4.0,
            "cht-cir p95 <= 8 ms CPU per frame (default noise)":
                summary["default/cpu_ms_p95"]["cht-cir"] <= 8.0,
        }
    for c in cells:
        del c["_times_ms"], c["_cpu_ms"]
    scan_noises = tuple(n for n in ("none", "default") if n in noises) or noises[:1]
    scans = scan_centroids(tuple(x for x in sizes if x >= 10.0) or sizes[-1:], scan_noises, seed)
    perfect_scans = [sc for sc in scans if sc["noise"] == "none"]
    if perfect_scans and "criteria" in summary:
        summary["criteria"]["perfect-model scan centroids within 1 mm"] = all(
            sc["centroid_error_mm"] is not None and sc["centroid_error_mm"] < 1.0
            for sc in perfect_scans)
    return {
        "benchmark": "detection",
        "settings": {"sizes_mm": list(sizes), "noise": list(noises), "frames_per_cell": frames,
                     "seed": seed, "detectors": list(DETECTORS),
                     "image": "512x512 at 0.2 mm", "python": platform.python_version()},
        "cells": cells,
        "scans": scans,
        "summary": summary,
    }


def scan_centroids(sizes: tuple[float, ...], noises: tuple[str, ...],
                   seed: int = 0) -> list[dict[str, Any]]:
    """Centroid error of one lesion per size from an elevational sweep (detect, lift, cluster)."""
    detector = autobiopsy.create("detector", "cht-cir", **CHT_CIR_PARAMS)
    clusterer = autobiopsy.create("clusterer", "dbscan")
    out = []
    for size in sizes:
        cfg = PhantomConfig(lesion_offsets_m=[(0.006, -0.005, 0.05)],
                            lesion_diameters_m=[size / 1000.0])
        phantom = Phantom(cfg, seed=seed)
        les = phantom.lesions[0]
        half = les.radius_m + 0.004
        ys = np.arange(les.center[1] - half, les.center[1] + half, 0.0005)
        for noise in noises:
            sim = BModeSimulator(noise=NOISE_LEVELS[noise], seed=seed + 2)
            points = []
            for k, y in enumerate(ys):
                T = probe_pose(phantom, les.center[0] - 0.003, float(y), 0.0)
                image = sim.render(phantom.tissue, T, targets=phantom.lesions)
                frame = UltrasoundFrame(image=image, index=k,
                                        probe_pose=Pose(matrix=T, parent="B", child="U"))
                points.append(detections_to_points(frame, detector.detect(frame)))
            cloud = np.concatenate(points)
            result = clusterer.cluster(cloud)
            err = None
            if result.lesions:
                best = min(result.lesions,
                           key=lambda c: float(np.linalg.norm(c.centroid - les.center)))
                err = (best.centroid - les.center) * 1000.0
            out.append({"size_mm": size, "noise": noise, "frames": len(ys),
                        "points": len(cloud), "lesions": len(result.lesions),
                        "centroid_error_mm": None if err is None else float(np.linalg.norm(err)),
                        "centroid_error_xyz_mm": None if err is None else err.tolist()})
    return out


@dataclass(frozen=True)
class ExternalFrame:
    """A shipped frame and its inclusions (dicts of ``truth.json``: ``center_px``,
    ``radius_px``, ``diameter_mm``, ``contrast_db``, ``polarity``)."""

    frame: UltrasoundFrame
    lesions: list[dict[str, Any]]


def load_external(root: Path = EXTERNAL_DIR, limit: int | None = None) -> list[ExternalFrame]:
    """The shipped external set (at most ``limit`` frames, in index order); [] if absent."""
    index = root / "truth.json"
    if not index.exists():
        return []
    doc = json.loads(index.read_text())
    spacing = tuple(float(v) for v in doc["settings"]["spacing_mm"])
    origin = tuple(float(v) for v in doc["settings"]["origin_px"])
    out = []
    for rec in doc["frames"][:limit]:
        image = cv2.imread(str(root / rec["image"]), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise FileNotFoundError(root / rec["image"])
        frame = UltrasoundFrame(image=image, spacing_mm=spacing, origin_px=origin,
                                index=int(rec["index"]))
        out.append(ExternalFrame(frame, list(rec["lesions"])))
    return out


def _rate(num: int, den: int) -> float | None:
    return num / den if den else None


def score_external(detector: Any, frames: list[ExternalFrame], polarity: str) -> dict[str, Any]:
    """Per-(size, contrast) rows, pooled ≥ 10 mm figures and times of ``detector`` on the
    inclusions of ``polarity`` in ``frames``."""
    spacing = frames[0].frame.spacing_mm[0] if frames else 0.2
    tol = 1.0 / spacing
    hits: dict[tuple[float, float], list[float | None]] = {}
    fp = fp_big = 0
    times: list[float] = []
    cpu: list[float] = []
    for ef in frames:
        c0, t0 = time.thread_time(), time.perf_counter()
        dets = detector.detect(ef.frame)
        times.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.thread_time() - c0) * 1e3)
        mine = [les for les in ef.lesions if les["polarity"] == polarity]
        found: list[float | None] = [None] * len(mine)
        for d in dets:
            cx, cy = float(d.center_px[0]), float(d.center_px[1])
            best, best_e = -1, np.inf
            for j, les in enumerate(mine):
                e = float(np.hypot(cx - les["center_px"][0], cy - les["center_px"][1]))
                if found[j] is None and e <= 0.5 * les["radius_px"] + tol and e < best_e:
                    best, best_e = j, e
            if best >= 0:
                found[best] = best_e * spacing
                continue
            fp += 1
            near_small = any(np.hypot(cx - les["center_px"][0], cy - les["center_px"][1])
                             <= les["radius_px"] + tol and les["diameter_mm"] < BIG_MM
                             for les in mine)
            fp_big += not near_small
        for les, f in zip(mine, found, strict=True):
            hits.setdefault((float(les["diameter_mm"]), float(les["contrast_db"])), []).append(f)
    rows: list[dict[str, Any]] = []
    for (size, contrast), found_mm in sorted(hits.items()):
        errs = [e for e in found_mm if e is not None]
        rows.append({"size_mm": size, "contrast_db": contrast, "lesions": len(found_mm),
                     "tp": len(errs), "recall": _rate(len(errs), len(found_mm)),
                     "centre_error_mm_mean": float(np.mean(errs)) if errs else None})
    big = [r for r in rows if r["size_mm"] >= BIG_MM]
    tp_big = sum(r["tp"] for r in big)
    n_big = sum(r["lesions"] for r in big)
    return {"polarity": polarity, "frames": len(frames), "rows": rows,
            "big": {"lesions": n_big, "tp": tp_big, "fp": fp_big, "fn": n_big - tp_big,
                    "precision": _rate(tp_big, tp_big + fp_big) if n_big else None,
                    "recall": _rate(tp_big, n_big)},
            "fp_per_frame": fp / max(len(frames), 1), "_times_ms": times, "_cpu_ms": cpu}


def reference_detector(rev: str, name: str, **params: Any) -> Any:
    """Detector ``name`` (``cht-cir`` or ``hough``) as ``plugins/detection`` was at git
    revision ``rev``, loaded beside the current one (its modules renamed into a package of
    their own, read with ``git show``), configured with ``params``."""
    import importlib
    import subprocess
    import tempfile

    from autobiopsy.context import BuildContext

    pkg = "_detection_" + "".join(c for c in rev if c.isalnum())
    if pkg not in sys.modules:
        files = subprocess.run(["git", "-C", str(ROOT), "ls-tree", "--name-only", rev,
                                "plugins/detection/"], check=True, capture_output=True,
                               text=True).stdout.split()
        root = Path(tempfile.mkdtemp(prefix="detection_ref_")) / pkg
        root.mkdir()
        for path in files:
            if path.endswith(".py"):
                text = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"],
                                      check=True, capture_output=True, text=True).stdout
                text = text.replace("autobiopsy.plugins.detection", pkg)
                (root / Path(path).name).write_text(text)
        sys.path.insert(0, str(root.parent))
    module, cls, conf = (("cht_cir", "ChtCirDetector", "ChtCirConfig") if name == "cht-cir"
                         else ("hough", "HoughDetector", "HoughConfig"))
    config = getattr(importlib.import_module(f"{pkg}.config"), conf)(**params)
    factory = getattr(importlib.import_module(f"{pkg}.{module}"), cls)
    return factory(config, BuildContext(slot="detector"))


def worst_case_frames(n: int, seed: int = 0) -> list[UltrasoundFrame]:
    """``n`` synthetic 512 x 512 frames that maximise the per-frame work: dense bright discs
    of every searched size on speckle, blob texture, white noise, concentric rings and a
    checkerboard (cycled)."""
    rng = np.random.default_rng(seed)
    ys, xs = np.mgrid[0:512, 0:512]
    out = []
    for k in range(n):
        kind = k % 5
        img: np.ndarray
        if kind == 0:
            img = rng.normal(100.0, 20.0, (512, 512))
            for _ in range(60):
                cx, cy, r = rng.uniform(0, 512), rng.uniform(0, 512), rng.uniform(10, 60)
                img[(xs - cx) ** 2 + (ys - cy) ** 2 < r * r] += 60.0
        elif kind == 1:
            img = cv2.GaussianBlur(rng.normal(0.0, 1.0, (512, 512)), (0, 0), 12.0)
            img = 128.0 + 120.0 * np.sign(img)
        elif kind == 2:
            img = rng.uniform(1.0, 255.0, (512, 512))
        elif kind == 3:
            img = 128.0 + 100.0 * np.sin(np.hypot(xs - 256, ys - 200) / 6.0)
        else:
            img = np.where(((xs // 40) + (ys // 40)) % 2 == 0, 60.0, 200.0)
        image = np.clip(img, 1, 255).astype(np.uint8)
        out.append(UltrasoundFrame(image=image, index=k))
    return out


def timing(times_ms: list[float]) -> dict[str, float | None]:
    """Median, 95th percentile and maximum of per-frame times, ms."""
    if not times_ms:
        return {"ms_median": None, "ms_p95": None, "ms_max": None}
    t = np.asarray(times_ms)
    return {"ms_median": float(np.median(t)), "ms_p95": float(np.percentile(t, 95)),
            "ms_max": float(t.max())}


class _Replay:
    """A detector that returns detections computed beforehand (by frame index), with the
    times they took: scoring and timing are then separated, so all detectors can be timed
    interleaved frame by frame (a change of the machine's load hits them alike)."""

    def __init__(self, outputs: dict[int, Any]) -> None:
        self.outputs = outputs

    def detect(self, frame: UltrasoundFrame) -> Any:
        return self.outputs[id(frame)]


def run_external(limit: int | None = None, worst: int = 10,
                 seed: int = 0, root: Path = EXTERNAL_DIR,
                 baseline: bool = True, reference: str | None = REFERENCE_REV,
                 repeats: int = 1) -> dict[str, Any]:
    """The external set in ``root`` and the worst-case frames; returns the JSON-ready
    results. ``baseline``: also time ``cht-cir`` with :data:`BEFORE_ISSUE13_PARTS` (bright
    mode) on the same frames, and the median ratio. ``reference``: also time ``cht-cir`` and
    ``hough`` as they were at that git revision (:func:`reference_detector`; None: not), and
    the ratios. Every detector runs on frame i before any runs on frame i + 1 (thread CPU
    and wall time per call); ``repeats`` passes over the frames."""
    frames = load_external(root, limit=limit)
    results: dict[str, Any] = {"set": str(root.relative_to(ROOT)),
                               "frames": len(frames), "scores": [], "timing": {},
                               "reference": reference}
    if not frames:
        return results
    worst_frames = worst_case_frames(worst, seed)
    runs: list[tuple[str, str, dict[str, Any], str]] = [
        (name, polarity, {}, "") for name in DETECTORS for polarity in POLARITIES]
    if baseline:
        runs.append(("cht-cir", "hyperechoic", BEFORE_ISSUE13_PARTS, "before"))
    if reference:
        runs += [(name, "hyperechoic", {}, "reference") for name in DETECTORS]
    dets = {}
    for name, polarity, extra, tag in runs:
        key = f"{name}/{polarity}" + (f"/{tag}" if tag else "")
        dets[key] = (reference_detector(reference, name, polarity=polarity, **extra)
                     if tag == "reference" and reference else
                     autobiopsy.create("detector", name, polarity=polarity,
                                       **(CHT_CIR_PARAMS if name == "cht-cir" and not tag
                                          else {}), **extra))
        dets[key].detect(frames[0].frame)  # warm-up
    all_frames = [ef.frame for ef in frames] + worst_frames
    outputs: dict[str, dict[int, Any]] = {k: {} for k in dets}
    wall: dict[str, list[list[float]]] = {k: [[], []] for k in dets}
    cpu: dict[str, list[list[float]]] = {k: [[], []] for k in dets}
    for _ in range(max(repeats, 1)):
        for i, f in enumerate(all_frames):
            part = 0 if i < len(frames) else 1
            for key, det in dets.items():
                c0, t0 = time.thread_time(), time.perf_counter()
                outputs[key][id(f)] = det.detect(f)
                wall[key][part].append((time.perf_counter() - t0) * 1e3)
                cpu[key][part].append((time.thread_time() - c0) * 1e3)
    for (name, polarity, extra, tag), key in zip(runs, dets, strict=True):
        sc = score_external(_Replay(outputs[key]), frames, polarity)
        (we, ww), (ce, cw) = wall[key], cpu[key]
        results["timing"][key] = {
            "external": timing(we), "worst_case": timing(ww), "all": timing(we + ww),
            "cpu_external": timing(ce), "cpu_worst_case": timing(cw),
            "cpu_all": timing(ce + cw)}
        del sc["_times_ms"], sc["_cpu_ms"]
        if tag == "before":
            results["before"] = {"detector": name, "settings": extra, **sc}
        elif tag == "reference":
            results.setdefault("reference_scores", []).append({"detector": name, **sc})
        else:
            results["scores"].append({"detector": name, **sc})
    now = results["timing"]["cht-cir/hyperechoic"]["cpu_all"]
    if baseline:
        then = results["timing"]["cht-cir/hyperechoic/before"]["cpu_all"]["ms_median"]
        results["cpu_ratio_vs_before"] = now["ms_median"] / then if then else None
    if reference:
        ratios = {}
        for name in DETECTORS:
            a = results["timing"][f"{name}/hyperechoic"]["cpu_all"]
            b = results["timing"][f"{name}/hyperechoic/reference"]["cpu_all"]
            ratios[name] = {"median": a["ms_median"] / b["ms_median"],
                            "p95": a["ms_p95"] / b["ms_p95"]}
        results["cpu_ratio_vs_reference"] = ratios
    cir = next(s for s in results["scores"]
               if s["detector"] == "cht-cir" and s["polarity"] == "hyperechoic")
    t = results["timing"]["cht-cir/hyperechoic"]["cpu_all"]
    big = cir["big"]
    # None (printed n/a): a set without bright lesions >= 10 mm and no detection of one (the
    # held-out frame has a dark lesion only) has no precision or recall to judge
    judged = big["tp"] + big["fp"] + big["fn"] > 0
    results["criteria"] = {
        "cht-cir precision >= 0.95 (bright, >= 10 mm)":
            (big["precision"] is not None and big["precision"] >= 0.95) if judged else None,
        "cht-cir recall >= 0.9 (bright, >= 10 mm)":
            (big["recall"] is not None and big["recall"] >= 0.9) if judged else None,
        "cht-cir median <= 4 ms CPU (external + worst case)": t["ms_median"] <= 4.0,
        "cht-cir p95 <= 8 ms CPU (external + worst case)": t["ms_p95"] <= 8.0,
    }
    return results


BREAKDOWN_STAGES: tuple[tuple[str, str, str, int], ...] = (
    # (label, module, function, depth): the functions of the shared front end and of the CIR
    # test, by the module attribute the pipeline calls them through; depth 1 runs inside the
    # depth-0 stage above it.
    ("prepare (valid region, speckle, fill, blur)", "circle_pipeline", "prepare", 0),
    ("speckle size", "circle_pipeline", "speckle_size_px", 1),
    ("valid region", "circle_pipeline", "valid_region", 1),
    ("Hough step", "cht_cir", "hough_circles", 0),
    ("vote budget (Canny)", "circle_pipeline", "vote_threshold", 1),
    ("best-radius profiles", "cht_cir", "best_radii", 0),
    ("edge refits", "cht_cir", "refine_circle", 0),
    ("sector profiles", "cht_cir", "make_candidate", 0),
    ("CIR test", "cht_cir", "passes_cir", 0),
    ("fine image (light blur)", "cht_cir", "fine_image", 0),
    ("", "circle_pipeline", "fine_image", 0),
    ("target pixels and I0", "circle_pipeline", "target_pixels", 0),
    ("", "circle_pipeline", "adaptive_threshold", 0),
)
"""The stages :func:`stage_breakdown` times (an empty label adds to the stage above)."""


def stage_breakdown(frames: list[UltrasoundFrame], repeats: int = 1) -> dict[str, Any]:
    """Thread CPU per frame of ``cht-cir``'s stages (bright mode, defaults) on ``frames``:
    each function of :data:`BREAKDOWN_STAGES` is wrapped, for this call only, to add up its
    thread CPU; "other" is the rest of ``detect``. Returns, per stage, the median and mean
    ms per frame and its share of the mean total."""
    import importlib

    det = autobiopsy.create("detector", "cht-cir")
    det.detect(frames[0])  # warm-up
    spent: dict[str, float] = {}
    saved: list[tuple[Any, str, Any]] = []
    label = ""
    for name, module, func, _depth in BREAKDOWN_STAGES:
        label = name or label
        mod = importlib.import_module(f"autobiopsy.plugins.detection.{module}")
        real = getattr(mod, func)

        def timed(*a: Any, _real: Any = real, _label: str = label, **k: Any) -> Any:
            c0 = time.thread_time()
            try:
                return _real(*a, **k)
            finally:
                spent[_label] = spent.get(_label, 0.0) + time.thread_time() - c0

        saved.append((mod, func, real))
        setattr(mod, func, timed)
    per: dict[str, list[float]] = {}
    try:
        for _ in range(max(repeats, 1)):
            for f in frames:
                spent.clear()
                c0 = time.thread_time()
                det.detect(f)
                total = time.thread_time() - c0
                top = sum(v for (n, _, _, d) in BREAKDOWN_STAGES if n and d == 0
                          for k, v in spent.items() if k == n)
                for name, _, _, _ in BREAKDOWN_STAGES:
                    if name:
                        per.setdefault(name, []).append(spent.get(name, 0.0) * 1e3)
                per.setdefault("other", []).append((total - top) * 1e3)
                per.setdefault("total", []).append(total * 1e3)
    finally:
        for mod, func, real in saved:
            setattr(mod, func, real)
    mean_total = float(np.mean(per["total"]))
    depth = {n: d for n, _, _, d in BREAKDOWN_STAGES if n}
    return {"frames": len(frames), "repeats": max(repeats, 1),
            "stages": [{"stage": k, "depth": depth.get(k, 0),
                        "ms_median": float(np.median(v)), "ms_mean": float(np.mean(v)),
                        "share_of_mean": float(np.mean(v)) / mean_total if mean_total else 0.0}
                       for k, v in per.items()]}


def print_breakdown(bd: dict[str, Any]) -> None:
    print(f"cht-cir thread CPU per stage ({bd['frames']} frames x {bd['repeats']}, bright "
          "mode; indented stages run inside the one above)")
    print(f"{'stage':<46} {'median ms':>9} {'mean ms':>8} {'share':>6}")
    for st in bd["stages"]:
        name = ("  " * st["depth"]) + st["stage"]
        print(f"{name:<46} {st['ms_median']:>9.3f} {st['ms_mean']:>8.3f} "
              f"{st['share_of_mean']:>6.1%}")


def print_external(results: dict[str, Any]) -> None:
    print(f"external set {results['set']}: {results['frames']} frames")
    print(f"{'detector':>8} {'polarity':>11} {'size':>5} {'dB':>5} {'lesions':>7} "
          f"{'recall':>6} {'err mm':>7}")
    for sc in results["scores"]:
        for r in sc["rows"]:
            print(f"{sc['detector']:>8} {sc['polarity']:>11} {r['size_mm']:>5.0f} "
                  f"{r['contrast_db']:>+5.0f} {r['lesions']:>7} {_fmt(r['recall'], '6.3f')} "
                  f"{_fmt(r['centre_error_mm_mean'], '7.2f')}")
        b = sc["big"]
        print(f"{sc['detector']:>8} {sc['polarity']:>11} >=10 mm pooled: precision "
              f"{_fmt(b['precision'], '.3f')} recall {_fmt(b['recall'], '.3f')} ({b['tp']} TP, "
              f"{b['fp']} FP, {b['fn']} FN); FP/frame {sc['fp_per_frame']:.2f}")
    if "before" in results:
        b = results["before"]["big"]
        print(f"{'cht-cir (before)':>20} hyperechoic >=10 mm pooled: precision "
              f"{_fmt(b['precision'], '.3f')} recall {_fmt(b['recall'], '.3f')} ({b['tp']} TP, "
              f"{b['fp']} FP, {b['fn']} FN); CPU median ratio now / before "
              f"{_fmt(results.get('cpu_ratio_vs_before'), '.2f')}")
    for sc in results.get("reference_scores", []):
        b = sc["big"]
        print(f"{sc['detector'] + ' (ref)':>20} hyperechoic >=10 mm pooled: precision "
              f"{_fmt(b['precision'], '.3f')} recall {_fmt(b['recall'], '.3f')} ({b['tp']} TP, "
              f"{b['fp']} FP, {b['fn']} FN) at {results['reference']}")
    for name, r in results.get("cpu_ratio_vs_reference", {}).items():
        print(f"{name:>20} CPU ratio now / reference {results['reference']} (external + "
              f"worst case, interleaved): median {r['median']:.3f}, p95 {r['p95']:.3f}")
    for key, t in results["timing"].items():
        print(f"{key:<22} " + "  ".join(
            f"{part} median {_fmt(v['ms_median'], '.2f')} p95 {_fmt(v['ms_p95'], '.2f')} "
            f"max {_fmt(v['ms_max'], '.2f')} ms" for part, v in t.items()))
    for name, ok in results.get("criteria", {}).items():
        verdict = "n/a " if ok is None else ("PASS" if ok else "FAIL")
        print(f"{'criterion':<22} {verdict}  {name}")


def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def print_table(results: dict[str, Any]) -> None:
    print(f"{'size':>5} {'noise':>8} {'detector':>8} {'frames':>6} {'lesions':>7} "
          f"{'prec':>6} {'recall':>6} {'FP/fr':>6} {'err mm':>7} {'ms':>6}")
    for c in results["cells"]:
        print(f"{c['size_mm']:>5.0f} {c['noise']:>8} {c['detector']:>8} {c['frames']:>6} "
              f"{c['lesions']:>7} {c['precision']:>6.3f} {c['recall']:>6.3f} "
              f"{c['fp_per_frame']:>6.2f} {_fmt(c['centre_error_mm_mean'], '7.2f')} "
              f"{_fmt(c['ms_median'], '6.2f')}")
    print()
    print(f"{'scan':>5} {'noise':>8} {'frames':>6} {'points':>7} {'lesions':>7} "
          f"{'centroid error mm':>18}")
    for sc in results["scans"]:
        xyz = sc["centroid_error_xyz_mm"]
        xyz_txt = "" if xyz is None else "(" + ", ".join(f"{v:+.2f}" for v in xyz) + ")"
        print(f"{sc['size_mm']:>5.0f} {sc['noise']:>8} {sc['frames']:>6} {sc['points']:>7} "
              f"{sc['lesions']:>7} {_fmt(sc['centroid_error_mm'], '8.2f')} {xyz_txt}")
    print()
    for key, val in results["summary"].items():
        if isinstance(val, dict) and "precision" in val:
            print(f"{key:<28} precision {val['precision']:.3f}  recall {val['recall']:.3f}  "
                  f"({val['tp']} TP, {val['fp']} FP, {val['fn']} FN over {val['frames']} "
                  "frames)")
        elif key == "criteria":
            for name, ok in val.items():
                print(f"{'criterion':<28} {'PASS' if ok else 'FAIL'}  {name}")
        elif isinstance(val, dict):
            print(f"{key:<28} " + "  ".join(f"{k} {v:.2f} ms" for k, v in val.items()))
        else:
            print(f"{key:<28} {val:.2f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", dest="which", choices=("all", "own", "external", "heldout"),
                    default="all",
                    help="own simulator, the shipped external set, or both")
    ap.add_argument("--frames", type=int, default=60, help="frames per (size, noise) cell")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sizes", type=float, nargs="+", default=list(SIZES_MM),
                    help="lesion diameters, mm")
    ap.add_argument("--noise", nargs="+", default=list(NOISE_LEVELS), choices=NOISE_LEVELS)
    ap.add_argument("--json", type=Path, help="write the figures as JSON here")
    ap.add_argument("--reference", default=REFERENCE_REV,
                    help="git revision of plugins/detection timed beside the current "
                         "detector on the external + worst-case frames ('none': not)")
    ap.add_argument("--params", type=json.loads, default={},
                    help="JSON object of cht-cir settings other than its defaults, e.g. "
                         "'{\"hough_spacing_mm\": 0.6}' (the reference and 'before' runs "
                         "keep theirs)")
    ap.add_argument("--repeats", type=int, default=1,
                    help="passes over the external + worst-case frames for the timing")
    ap.add_argument("--breakdown", action="store_true",
                    help="also print cht-cir's thread CPU per stage on the external + "
                         "worst-case frames (--repeats passes)")
    ap.add_argument("--tiny", action="store_true",
                    help="own: one size, default noise, 6 frames; external: 8 frames and "
                         "5 worst-case frames")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    load_start = list(os.getloadavg())
    CHT_CIR_PARAMS.update(args.params)
    if args.tiny:
        args.frames, args.sizes, args.noise = 6, [10.0], ["default"]
    results: dict[str, Any] = {"benchmark": "detection", "cells": [], "scans": [],
                               "summary": {}}
    status = 0
    if args.which in ("all", "own"):
        results = run(tuple(args.sizes), tuple(args.noise), args.frames, args.seed)
        results.setdefault("settings", {})["cht_cir_params"] = dict(CHT_CIR_PARAMS)
        print_table(results)
        short = [c for c in results["cells"] if c["frames"] < args.frames]
        for c in short:
            print(f"{c['size_mm']:g} mm / {c['noise']} / {c['detector']}: only {c['frames']} "
                  f"of {args.frames} frames could be posed", file=sys.stderr)
        status = 1 if short else 0
    if args.which in ("all", "external"):
        ext = run_external(limit=8 if args.tiny else None, worst=5 if args.tiny else 10,
                           seed=args.seed,
                           reference=None if args.reference == "none" else args.reference,
                           repeats=args.repeats)
        results["external"] = ext
        print()
        print_external(ext)
        if not ext["frames"]:
            print(f"no external set in {EXTERNAL_DIR}", file=sys.stderr)
            status = 1
    if args.which == "heldout" or (args.which == "all" and not args.tiny
                                   and (HELDOUT_DIR / "truth.json").exists()):
        held = run_external(worst=0, seed=args.seed, root=HELDOUT_DIR, baseline=False,
                            reference=None)
        results["heldout"] = held
        print()
        print_external(held)
        if not held["frames"]:
            print(f"no held-out set in {HELDOUT_DIR}", file=sys.stderr)
            status = 1
    if args.breakdown:
        frames = [ef.frame for ef in load_external(limit=8 if args.tiny else None)]
        bd = stage_breakdown(frames + worst_case_frames(5 if args.tiny else 10, args.seed),
                             repeats=args.repeats)
        results["breakdown"] = bd
        print()
        print_breakdown(bd)
    results["load_average"] = {"start": load_start, "end": list(os.getloadavg())}
    print(f"\nload average (1, 5, 15 min): start {load_start[0]:.2f} {load_start[1]:.2f} "
          f"{load_start[2]:.2f}, end " + " ".join(f"{v:.2f}" for v in os.getloadavg())
          + f" on {os.cpu_count()} cores")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2, allow_nan=False) + "\n")
    return status


if __name__ == "__main__":
    sys.exit(main())
