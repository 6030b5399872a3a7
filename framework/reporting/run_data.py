"""The geometry a run's report draws, kept in the run folder as ``report_data.npz``.

The run folder's other files hold the report, the scan log and the images, but not the
camera's point cloud in B, the registered atlas, the organ's skin patch (ROI), the planned scan
path or the per-motion contact force: those live in the engine's memory. At the end of a run
the report observer (:mod:`autobiopsy.reporting.plugin`) keeps a bounded sample of them here,
so that ``autobiopsy report RUN_DIR`` can draw the page again from the folder alone.

Arrays (every position in metres, base frame B; a missing step leaves its arrays out):

=========================  ==================================================================
``cloud``                  (≤ 20 000, 3) the RGB-D capture's points, evenly subsampled
``cloud_rgb``              (same rows, 3) their colours, uint8, when the camera gives them
``atlas_skin``             (≤ 8 000, 3) the atlas skin's vertices mapped into B by the
                           registration (``x_B = T_B^A · (scale · x_A)``)
``atlas_organ``            (≤ 8 000, 3) the same for the scanned organ (``workflow.organ``)
``roi``                    (≤ 8 000, 3) the skin patch above the organ (the ROI)
``path``                   (N, 3) planned probe positions, ``path_sweep`` (N,) their sweeps
``reached``                (M, 3) probe positions reached at the scan's frames
``motion_end_s``           (K,) end of each scan motion (one per waypoint) on the arm's
                           clock, seconds from the scan's start; ``motion_force_n`` the
                           axial force at its end, ``motion_force_mean_n``/
                           ``motion_force_sd_n`` over it, newtons;
                           ``motion_in_contact`` (K,) 1/0/-1 (unknown), ``motion_skipped``
``cluster_points``         (≤ 20 000, 3) the clustered target points, ``cluster_labels`` their
                           labels (-1 noise)
=========================  ==================================================================
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

DATA_FILE = "report_data.npz"
MAX_CLOUD = 20_000
MAX_MESH = 8_000


def subsample(points: np.ndarray, limit: int) -> np.ndarray:
    """Indices of at most ``limit`` rows of ``points``, evenly spaced (deterministic)."""
    n = len(points)
    if n <= limit:
        return np.arange(n)
    return np.linspace(0, n - 1, limit).round().astype(np.int64)


def _mapped(vertices: np.ndarray, registration: Any) -> np.ndarray:
    """Atlas vertices (A, metres) in B: ``T_B^A · (scale · x_A)``."""
    T = np.asarray(registration.transform.matrix, dtype=float)
    pts = np.asarray(vertices, dtype=float) * float(registration.scale)
    return pts @ T[:3, :3].T + T[:3, 3]


def collect(data: Mapping[str, Any], organ: str | None = None) -> dict[str, np.ndarray]:
    """The arrays of ``report_data.npz`` (see the module) from the engine's data.

    Each block is taken on its own: a missing or malformed entry leaves its arrays out and
    logs a warning, never raises.
    """
    out: dict[str, np.ndarray] = {}

    def block(name: str, fn: Any) -> None:
        try:
            fn()
        except Exception as exc:  # the report must not fail the run
            log.warning("report data %s not kept: %s: %s", name, type(exc).__name__, exc)

    def cloud() -> None:
        cap = data.get("capture")
        if cap is None or cap.cloud.frame != "B":
            return
        pts = np.asarray(cap.cloud.points, dtype=float)
        keep = subsample(pts, MAX_CLOUD)
        out["cloud"] = pts[keep]
        if cap.cloud.colors is not None:
            rgb = np.asarray(cap.cloud.colors)
            if rgb.dtype.kind == "f":
                rgb = np.clip(rgb * (255.0 if rgb.max(initial=0) <= 1.0 else 1.0), 0, 255)
            out["cloud_rgb"] = rgb[keep].astype(np.uint8)

    def atlas() -> None:
        atl, reg = data.get("atlas"), data.get("registration")
        if atl is None or reg is None:
            return
        skin = np.asarray(atl.skin.vertices, dtype=float)
        out["atlas_skin"] = _mapped(skin[subsample(skin, MAX_MESH)], reg)
        mesh = atl.organs.get(organ) if organ else None
        if mesh is not None:
            v = np.asarray(mesh.vertices, dtype=float)
            out["atlas_organ"] = _mapped(v[subsample(v, MAX_MESH)], reg)

    def roi() -> None:
        patch = data.get("patch")
        if patch is not None:
            pts = np.asarray(patch.points, dtype=float)
            out["roi"] = pts[subsample(pts, MAX_MESH)]

    def path() -> None:
        p = data.get("path")
        if p is not None and len(p):
            out["path"] = np.asarray(p.poses, dtype=float)[:, :3, 3]
            out["path_sweep"] = np.asarray(p.sweep, dtype=np.int64)
        frames = [f for f in data.get("frames", []) if f.probe_pose is not None]
        if frames:
            out["reached"] = np.array([f.probe_pose.matrix[:3, 3] for f in frames])

    def motions() -> None:
        # data["motions"]: the camera-view move (before the capture), one per scan waypoint,
        # then the needles' moves; keep the scan's
        p = data.get("path")
        if p is None:
            return
        first = 1 if "capture" in data else 0
        ms = list(data.get("motions", []))[first:first + len(p)]
        if not ms:
            return
        out["motion_end_s"] = np.cumsum([max(m.duration_s, 0.0) for m in ms])
        out["motion_force_n"] = np.array([m.force_n for m in ms], dtype=float)
        out["motion_force_mean_n"] = np.array([m.force_mean_n for m in ms], dtype=float)
        out["motion_force_sd_n"] = np.array([m.force_sd_n for m in ms], dtype=float)
        out["motion_in_contact"] = np.array(
            [-1 if m.in_contact is None else int(m.in_contact) for m in ms], dtype=np.int8)
        out["motion_skipped"] = np.array([bool(m.skipped) for m in ms])

    def clusters() -> None:
        c = data.get("clusters")
        if c is None or c.points is None or c.labels is None:
            return
        pts, labels = np.asarray(c.points, dtype=float), np.asarray(c.labels, dtype=np.int64)
        keep = subsample(pts, MAX_CLOUD)
        out["cluster_points"], out["cluster_labels"] = pts[keep], labels[keep]

    for name, fn in (("cloud", cloud), ("atlas", atlas), ("roi", roi), ("path", path),
                     ("motions", motions), ("clusters", clusters)):
        block(name, fn)
    return out


def save(run_dir: str | Path, data: Mapping[str, Any], organ: str | None = None) -> Path:
    """Write ``report_data.npz`` in ``run_dir`` (atomically) from the engine's data."""
    arrays = collect(data, organ)
    path = Path(run_dir) / DATA_FILE
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)  # type: ignore[arg-type]
    os.replace(tmp, path)
    return path


def load(run_dir: str | Path) -> dict[str, np.ndarray]:
    """The arrays of ``run_dir/report_data.npz``; empty when the file is missing or
    unreadable (a warning is logged for an unreadable one)."""
    path = Path(run_dir) / DATA_FILE
    if not path.is_file():
        return {}
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except (OSError, ValueError) as exc:
        log.warning("%s unreadable: %s", path, exc)
        return {}
