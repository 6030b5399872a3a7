"""``report.html``: one self-contained page per run, drawn from the run folder alone.

Read: ``report.json`` (required), ``profile.yaml``, ``scan.jsonl`` and ``frames/`` (sample
ultrasound frames with their detections), ``report_data.npz`` (cloud, registered atlas, ROI,
scan path, per-motion force, clusters: :mod:`autobiopsy.reporting.run_data`) and, without
clusters in it, ``target_points.npy``. A file that is missing or a figure that cannot be drawn
becomes a note in the page (and a log warning); only a folder without ``report.json`` is an
error.

The page is bounded: at most 7 figures at 80 dpi, point layers subsampled (≤ 20 000 points),
at most 6 ultrasound frames; a typical simulated run gives a page of 0.5–1 MB drawn in 1–3 s.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from autobiopsy.errors import ConfigError
from autobiopsy.reporting import run_data
from autobiopsy.reporting.page import Page
from autobiopsy.reporting.text import brief_summary

log = logging.getLogger(__name__)

REPORT_FILE = "report.html"
MAX_US_FRAMES = 6


def _read_json_lines(path: Path) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    if not path.is_file():
        return rows
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            continue  # a line cut by a crash
    return rows


def _mm(v: float | None) -> float | None:
    return None if v is None else v * 1e3


def _profile(run_dir: Path) -> dict[str, Any]:
    path = run_dir / "profile.yaml"
    if not path.is_file():
        return {}
    try:
        import yaml

        data = yaml.safe_load(path.read_text(encoding="utf-8"))
        return data if isinstance(data, dict) else {}
    except Exception as exc:  # a damaged profile only loses the desired force line
        log.warning("%s unreadable: %s", path, exc)
        return {}


def _summary(page: Page, rep: Mapping[str, Any]) -> None:
    s = page.section("Outcome")
    if rep.get("failed_step"):
        s.note(f"{rep.get('status')} in step {rep['failed_step']}: {rep.get('error_type')}: "
               f"{rep.get('error')}")
    if rep.get("safe_actions"):
        s.paragraph("Safe actions: " + "; ".join(map(str, rep["safe_actions"])))
    truth = rep.get("truth") or {}
    facts: list[list[object]] = [
        ["status", rep.get("status")], ["wall time (s)", rep.get("wall_s")],
        ["frames (in contact)", f"{rep.get('frames', 0)} ({rep.get('frames_in_contact', 0)})"],
        ["detections", rep.get("detections")], ["lesions found", len(rep.get("lesions", []))],
        ["needles inserted", len(rep.get("insertions", []))],
    ]
    if truth:
        facts.append(["successes (ground truth)",
                      f"{truth.get('successes')} of {len(truth.get('targets', []))} targets"])
    s.table(["", "value"], facts)
    results = rep.get("results", [])
    if results:
        s.table(["lesion", "evaluator", "error (mm)", "tip error (mm)", "hit", "match", "note"],
                [[r.get("lesion_label"), r.get("evaluator"), _mm(r.get("error_m")),
                  _mm(r.get("tip_error_m")), r.get("hit"), r.get("match"), r.get("note")]
                 for r in results], caption="Targeting (minimum distance target–needle line)")
    contact = rep.get("contact")
    if contact:
        s.table(["force mean (N)", "force SD (N)", "force max (N)", "frames out of contact",
                 "path out of contact", "scan time (s)"],
                [[contact.get("force_mean_n"), contact.get("force_sd_n"),
                  contact.get("force_max_n"), contact.get("frames_out_of_contact"),
                  contact.get("path_out_of_contact"), contact.get("scan_time_s")]],
                caption="Probe–skin contact over the scan")
    reg = rep.get("registration")
    if reg:
        s.table(["fitness", "inlier RMSE (mm)", "ICP iterations", "scale",
                 "keypoint RMSE (mm)"],
                [[reg.get("fitness"), _mm(reg.get("inlier_rmse_m")), reg.get("iterations"),
                  reg.get("scale"), _mm(reg.get("keypoint_rmse_m"))]],
                caption="Atlas-to-patient registration")


def _steps(page: Page, rep: Mapping[str, Any]) -> None:
    s = page.section("Steps")
    s.table(["step", "status", "wall s", "robot s", "summary"],
            [[r.get("step"), r.get("status"), r.get("wall_s"), r.get("device_s"),
              r.get("error") or brief_summary(r.get("summary") or {}, limit=160)]
             for r in rep.get("steps", [])])


def _centroids(rep: Mapping[str, Any]) -> dict[int, np.ndarray]:
    return {int(les["label"]): np.asarray(les["centroid"], dtype=float)
            for les in rep.get("lesions", [])}


def _scene(page: Page, data: Mapping[str, np.ndarray], rep: Mapping[str, Any]) -> None:
    from autobiopsy.reporting import figures

    s = page.section("Point cloud, atlas and ROI")
    layers = {k: data[k] for k in figures.LAYER_STYLE if k in data}
    if not layers:
        s.note("No point cloud or registered atlas in this run folder (the run stopped "
               "before the capture, or report_data.npz is missing).")
        return
    missing = [k for k in figures.LAYER_STYLE if k not in data]
    if missing:
        s.paragraph("Not in this run: " + ", ".join(
            str(figures.LAYER_STYLE[k]["label"]) for k in missing) + ".")
    s.figure(lambda: figures.scene(layers, list(_centroids(rep).values())),
             "Camera cloud (grey), registered atlas skin (blue) and organ (red), the ROI "
             "(green); lesion centroids (x)")


def _path(page: Page, data: Mapping[str, np.ndarray]) -> None:
    from autobiopsy.reporting import figures

    s = page.section("Scan path")
    if "path" not in data:
        s.note("No scan path in this run folder.")
        return
    s.figure(lambda: figures.scan_path(data["path"], data["path_sweep"], data.get("reached"),
                                       data.get("roi")),
             "Planned probe positions per sweep (in order) and those reached at the frames")


def _contact(page: Page, data: Mapping[str, np.ndarray], profile: Mapping[str, Any]) -> None:
    from autobiopsy.reporting import figures

    s = page.section("Force and contact")
    if "motion_end_s" not in data:
        s.note("No scan motions in this run folder.")
        return
    ctl = ((profile.get("stages") or {}).get("controller") or {}).get("params") or {}
    desired = ctl.get("desired_force_n")
    s.figure(lambda: figures.contact(
        data["motion_end_s"], data["motion_force_n"], data["motion_force_mean_n"],
        data["motion_force_sd_n"], data["motion_in_contact"], data["motion_skipped"],
        float(desired) if isinstance(desired, int | float) else None),
        "Axial contact force per scan motion (pushing into the skin > 0)")


def pick_frames(rows: list[dict[str, Any]], limit: int = MAX_US_FRAMES) -> list[dict[str, Any]]:
    """Up to ``limit`` scan-log rows with a saved PNG, evenly spread over the scan, those
    with detections first."""
    saved = [r for r in rows if r.get("png")]
    with_dets = [r for r in saved if r.get("detections")]
    pool = with_dets if len(with_dets) >= limit else saved
    if len(pool) <= limit:
        chosen = list(pool)
        if len(chosen) < limit:
            chosen += [r for r in saved if r not in chosen][: limit - len(chosen)]
        return sorted(chosen, key=lambda r: int(r.get("index", 0)))
    idx = np.linspace(0, len(pool) - 1, limit).round().astype(int)
    return [pool[i] for i in idx]


def _us(page: Page, run_dir: Path, profile: Mapping[str, Any]) -> None:
    from autobiopsy.reporting import figures

    s = page.section("Ultrasound frames")
    rows = _read_json_lines(run_dir / "scan.jsonl")
    if not rows:
        s.note("No scan frames in this run folder (scan.jsonl missing or empty).")
        return
    n_det = sum(1 for r in rows if r.get("detections"))
    s.paragraph(f"{len(rows)} frames, {n_det} with detections; frames saved as PNG: "
                f"{sum(1 for r in rows if r.get('png'))} "
                f"(workflow.save_frames: {(profile.get('workflow') or {}).get('save_frames')}).")
    chosen = pick_frames(rows)
    if not chosen:
        s.note("No frame images saved (workflow.save_frames: none, or no detections).")
        return

    def draw() -> Any:
        import cv2

        frames = []
        for r in chosen:
            img = cv2.imread(str(run_dir / r["png"]), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise ValueError(f"{r['png']} does not decode")
            touch = r.get("in_contact")
            contact = "?" if touch is None else ("contact" if touch else "no contact")
            frames.append((f"frame {r.get('index')} ({contact}, "
                           f"{len(r.get('detections', []))} det.)", img, r.get("detections", [])))
        return figures.us_frames(frames)

    s.figure(draw, "Sample frames; detections circled (centre and radius from the detector)")


def _clusters(page: Page, run_dir: Path, data: Mapping[str, np.ndarray],
              rep: Mapping[str, Any]) -> None:
    from autobiopsy.reporting import figures

    s = page.section("Lesion clusters")
    lesions = rep.get("lesions", [])
    if lesions:
        s.table(["label", "centroid x, y, z (mm)", "extent (mm)", "points", "confidence",
                 "frames", "sweeps"],
                [[les["label"], ", ".join(f"{v * 1e3:.1f}" for v in les["centroid"]),
                  ", ".join(f"{v * 1e3:.1f}" for v in les["extent"]), les["point_count"],
                  les["confidence"], les.get("support_frames"), les.get("support_sweeps")]
                 for les in lesions])
    points, labels = data.get("cluster_points"), data.get("cluster_labels")
    if points is None:
        tp = run_dir / "target_points.npy"
        if tp.is_file():
            try:
                raw = np.load(tp, allow_pickle=False)
                points = raw[run_data.subsample(raw, run_data.MAX_CLOUD)]
            except (OSError, ValueError) as exc:
                s.note(f"target_points.npy unreadable: {exc}")
    if points is None or not len(points):
        s.note("No target points in this run folder.")
        return
    pts = points
    s.figure(lambda: figures.clusters(pts, labels, _centroids(rep)),
             "Target points lifted from the detections, coloured by cluster (grey: noise"
             + ("" if labels is not None else "; no labels kept, all grey") + "), centroids (+)")


def needle_rows(rep: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per insertion for :func:`autobiopsy.reporting.figures.needles`: the needle line
    of the first evaluator that measured it (the ground truth, in simulation), the target it
    was measured to, the plan's target and entry, and the lesion's radius (the true one when
    the truth block has it, else half the cluster's mean extent)."""
    truth = rep.get("truth") or {}
    true_radius = {m.get("true_label"): m.get("true_radius_m")
                   for m in truth.get("matches", []) if m.get("true_label") is not None}
    extent = {les["label"]: float(np.mean(les["extent"])) / 2.0 for les in rep.get("lesions", [])}
    rows: list[dict[str, Any]] = []
    for ins in rep.get("insertions", []):
        plan = ins.get("plan") or {}
        label = plan.get("lesion_label")
        res = next((r for r in rep.get("results", []) if r.get("lesion_label") == label
                    and r.get("needle_axis") is not None and r.get("needle_point") is not None
                    and r.get("target_true") is not None), None)
        if res is None:
            continue
        axis = np.asarray(res["needle_axis"], dtype=float)
        point = np.asarray(res["needle_point"], dtype=float)
        entry = np.asarray(plan.get("insertion_point", point), dtype=float)
        entry_on_line = point + axis * float((entry - point) @ axis)
        radius = true_radius.get(res.get("true_label")) or extent.get(label)
        rows.append({"title": f"lesion {label} [{res.get('evaluator')}]",
                     "target": res["target_true"], "planned": plan.get("target"),
                     "entry": entry_on_line, "axis": axis, "point": point,
                     "depth_m": ins.get("achieved_depth_m"), "radius_m": radius,
                     "error_mm": _mm(res.get("error_m"))})
    return rows


def _needles(page: Page, rep: Mapping[str, Any]) -> None:
    from autobiopsy.reporting import figures

    s = page.section("Needles")
    ins = rep.get("insertions", [])
    if not ins:
        s.note("No needle was inserted in this run.")
        return
    s.table(["lesion", "status", "angle (deg)", "depth (mm)", "time (s)"],
            [[(i.get("plan") or {}).get("lesion_label"), i.get("status"),
              np.degrees(i["achieved_angle_rad"]) if i.get("achieved_angle_rad") is not None
              else None, _mm(i.get("achieved_depth_m")), i.get("duration_s")] for i in ins])
    rows = needle_rows(rep)
    if not rows:
        s.note("No insertion has a measured needle line.")
        return
    s.figure(lambda: figures.needles(rows),
             "Each needle (grey, tip ▼) against its target (red, with the lesion's radius) and "
             "the planned target (blue x), in the needle's plane")


def build_run_report(run_dir: str | Path) -> Page:
    """The page of the run in ``run_dir`` (see the module for what is read).

    Raises:
        ConfigError: ``run_dir`` holds no readable ``report.json``.
    """
    run_dir = Path(run_dir)
    rep_path = run_dir / "report.json"
    if not rep_path.is_file():
        raise ConfigError([f"{run_dir}: no report.json here (not a run folder)"])
    try:
        rep = json.loads(rep_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ConfigError([f"{rep_path}: unreadable: {exc}"]) from None
    if not isinstance(rep, dict):
        raise ConfigError([f"{rep_path}: not a run report (a JSON object is expected)"])
    profile = _profile(run_dir)
    data = run_data.load(run_dir)
    page = Page(f"{rep.get('profile', run_dir.name)}: {rep.get('status', '?')}",
                subtitle=f"run {run_dir.name} · seed {rep.get('seed')} · started "
                         f"{rep.get('started')} · autobiopsy "
                         f"{(rep.get('provenance') or {}).get('autobiopsy', '?')}")
    parts: list[tuple[str, Any]] = [
        ("outcome", lambda: _summary(page, rep)), ("steps", lambda: _steps(page, rep)),
        ("scene", lambda: _scene(page, data, rep)), ("path", lambda: _path(page, data)),
        ("contact", lambda: _contact(page, data, profile)),
        ("ultrasound", lambda: _us(page, run_dir, profile)),
        ("clusters", lambda: _clusters(page, run_dir, data, rep)),
        ("needles", lambda: _needles(page, rep))]
    for name, fn in parts:
        try:
            fn()
        except Exception as exc:  # a damaged report.json field must not lose the page
            log.warning("report section %s not written: %s: %s", name, type(exc).__name__, exc)
            # every part opens its section first, so the last one is the part's own
            last = page.sections[-1] if page.sections else page.section(name)
            last.note(f"section {name} not written ({type(exc).__name__}: {exc})")
    return page


def write_run_report(run_dir: str | Path) -> Path:
    """Build and write ``run_dir/report.html``; returns its path.

    Raises:
        ConfigError: ``run_dir`` holds no readable ``report.json``.
    """
    return build_run_report(run_dir).write(Path(run_dir) / REPORT_FILE)
