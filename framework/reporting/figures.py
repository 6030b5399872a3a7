"""The figures of a run's ``report.html``, drawn with matplotlib on its Agg canvas.

Each function takes plain arrays (metres in the base frame B unless a name says otherwise;
plotted in millimetres) and returns a ``matplotlib.figure.Figure`` built without pyplot, so
drawing holds no global state, needs no display and is safe in any thread. Views: "top" looks
down the base z axis (x right, y up), "side" along the base y axis (x right, z up).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle

MM = 1e3
VIEWS = (("top", 0, 1, "x (mm)", "y (mm)"), ("side", 0, 2, "x (mm)", "z (mm)"))
LAYER_STYLE = {
    "cloud": dict(s=1.0, c="0.6", alpha=0.35, label="camera cloud"),
    "atlas_skin": dict(s=1.0, c="tab:blue", alpha=0.25, label="atlas skin (registered)"),
    "roi": dict(s=2.0, c="tab:green", alpha=0.35, label="ROI (skin over the organ)"),
    "atlas_organ": dict(s=4.0, c="tab:red", alpha=0.6, label="atlas organ (registered)"),
}
"""Drawn in this order (the organ last: from above it lies under the ROI)."""


def _two_views(title: str, width_in: float = 10.0) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=(width_in, 4.2))
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.12, top=0.86, wspace=0.22)
    axes = list(fig.subplots(1, 2))
    fig.suptitle(title)
    return fig, axes


def _label_view(ax: Axes, view: tuple[str, int, int, str, str]) -> None:
    name, _, _, xl, yl = view
    ax.set_title(f"{name} view")
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)


def scene(layers: Mapping[str, np.ndarray], lesions: Sequence[np.ndarray] = ()) -> Figure:
    """The camera cloud with the registered atlas (skin, organ) and the ROI, top and side
    views; ``layers`` maps a name of :data:`LAYER_STYLE` to (N, 3) points in B, metres;
    ``lesions`` are centroids to mark."""
    fig, axes = _two_views("Point cloud, registered atlas and ROI (base frame B)")
    for ax, view in zip(axes, VIEWS, strict=True):
        _, i, j, _, _ = view
        for name, style in LAYER_STYLE.items():
            pts = layers.get(name)
            if pts is not None and len(pts):
                ax.scatter(pts[:, i] * MM, pts[:, j] * MM, marker=".", linewidths=0,
                           rasterized=True, **style)  # type: ignore[arg-type]
        for c in lesions:
            ax.plot(c[i] * MM, c[j] * MM, "x", color="k", ms=7)
        _label_view(ax, view)
    axes[0].legend(loc="best", fontsize=7, markerscale=6)
    return fig


def scan_path(path: np.ndarray, sweep: np.ndarray, reached: np.ndarray | None = None,
              roi: np.ndarray | None = None) -> Figure:
    """The planned probe positions (B, metres) coloured by sweep, joined in order, with the
    positions reached at the frames and the ROI for context; top and side views."""
    fig, axes = _two_views(f"Scan path: {len(path)} poses in {len(np.unique(sweep))} sweeps")
    for ax, view in zip(axes, VIEWS, strict=True):
        _, i, j, _, _ = view
        if roi is not None and len(roi):
            ax.scatter(roi[:, i] * MM, roi[:, j] * MM, s=1, c="tab:green", alpha=0.15,
                       linewidths=0, rasterized=True, label="ROI")
        for s in np.unique(sweep):
            p = path[sweep == s]
            ax.plot(p[:, i] * MM, p[:, j] * MM, "-o", ms=2.5, lw=1.0, label=f"sweep {s}")
        if reached is not None and len(reached):
            ax.plot(reached[:, i] * MM, reached[:, j] * MM, "k.", ms=1.5, label="reached")
        _label_view(ax, view)
    axes[0].legend(loc="best", fontsize=7)
    return fig


def contact(end_s: np.ndarray, force_n: np.ndarray, mean_n: np.ndarray, sd_n: np.ndarray,
            in_contact: np.ndarray, skipped: np.ndarray, desired_n: float | None = None
            ) -> Figure:
    """Axial contact force over the scan (newtons against the arm's clock, seconds): the
    force at the end of each motion, its mean ± SD over the motion, and the motions that
    ended out of contact."""
    fig = Figure(figsize=(10, 3.6))
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.14, top=0.9)
    ax = fig.subplots()
    ok = ~skipped
    t, f = end_s[ok], force_n[ok]
    ax.fill_between(t, (mean_n - sd_n)[ok], (mean_n + sd_n)[ok], step="pre", alpha=0.25,
                    color="tab:blue", label="mean ± SD over each motion")
    ax.plot(t, mean_n[ok], drawstyle="steps-pre", lw=0.8, color="tab:blue")
    ax.plot(t, f, ".", ms=3, color="k", label="at the frame")
    lost = ok & (in_contact == 0)
    if lost.any():
        ax.plot(end_s[lost], force_n[lost], "v", color="tab:red", ms=5,
                label=f"out of contact ({int(lost.sum())})")
    if desired_n is not None:
        ax.axhline(desired_n, color="tab:green", lw=0.8, ls="--", label="desired force")
    known = in_contact[ok] >= 0
    share = (100.0 * float(np.mean(in_contact[ok][known] == 1))) if known.any() else None
    ax.set_title("Contact force along the probe axis during the scan" +
                 (f" ({share:.0f} % of motions ended in contact)" if share is not None else ""))
    ax.set_xlabel("scan time on the arm's clock (s)")
    ax.set_ylabel("force (N)")
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize=7)
    return fig


def us_frames(frames: Sequence[tuple[str, np.ndarray, Sequence[Mapping[str, Any]]]],
              spacing_mm: tuple[float, float] = (0.2, 0.2)) -> Figure:
    """Sample ultrasound frames with their detections circled: ``(title, image (H, W)
    uint8, detections with center_px and radius_px)``; axes in pixels."""
    n = len(frames)
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    fig = Figure(figsize=(3.4 * cols, 3.0 * rows))
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.88, wspace=0.05, hspace=0.15)
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax, (title, img, dets) in zip(axes, frames, strict=False):
        ax.imshow(img, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
        for d in dets:
            cx, cy = d["center_px"]
            ax.add_patch(Circle((cx, cy), d["radius_px"], fill=False, color="tab:orange",
                                lw=1.2))
        ax.set_title(title, fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in axes[n:]:
        ax.set_axis_off()
    fig.suptitle(f"Ultrasound frames with their detections ({spacing_mm[0]:g} mm/px)")
    return fig


def clusters(points: np.ndarray, labels: np.ndarray | None,
             centroids: Mapping[int, np.ndarray]) -> Figure:
    """Target points (B, metres) coloured by cluster (grey: noise or unlabelled) with each
    lesion's centroid and label; top and side views."""
    fig, axes = _two_views(f"Lesion clusters: {len(centroids)} ({len(points)} clustered "
                           "points shown)")
    for ax, view in zip(axes, VIEWS, strict=True):
        _, i, j, _, _ = view
        if labels is None:
            ax.scatter(points[:, i] * MM, points[:, j] * MM, s=1, c="0.5", linewidths=0,
                       rasterized=True)
        else:
            noise = labels < 0
            ax.scatter(points[noise, i] * MM, points[noise, j] * MM, s=1, c="0.7",
                       linewidths=0, rasterized=True)
            for lab in np.unique(labels[~noise]):
                m = labels == lab
                ax.scatter(points[m, i] * MM, points[m, j] * MM, s=1.5, linewidths=0,
                           rasterized=True, label=f"cluster {lab}")
        for lab, c in centroids.items():
            ax.plot(c[i] * MM, c[j] * MM, "k+", ms=9)
            ax.annotate(str(lab), (c[i] * MM, c[j] * MM), textcoords="offset points",
                        xytext=(4, 4), fontsize=8)
        _label_view(ax, view)
    return fig


def needles(rows: Sequence[Mapping[str, Any]]) -> Figure:
    """Each needle against its target, in the needle's own plane: the horizontal axis runs
    along the needle (mm from the target's foot on the line), the vertical one towards the
    line from the target, so the line's height is the targeting error. Each row has
    ``title``, ``target`` and ``planned`` (B, metres), ``entry``, ``axis`` (unit), ``point``
    (on the line), ``depth_m``, ``radius_m`` (the lesion's, to draw), ``error_mm``."""
    n = len(rows)
    cols = min(n, 3)
    r = (n + cols - 1) // cols
    fig = Figure(figsize=(3.6 * cols, 3.2 * r))
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.14, top=0.84, wspace=0.4, hspace=0.45)
    axes = np.atleast_1d(fig.subplots(r, cols)).ravel()
    for ax, row in zip(axes, rows, strict=False):
        target = np.asarray(row["target"], dtype=float)
        axis = np.asarray(row["axis"], dtype=float)
        axis = axis / np.linalg.norm(axis)
        point = np.asarray(row["point"], dtype=float)
        foot = point + axis * float((target - point) @ axis)
        off = foot - target
        e2 = off / np.linalg.norm(off) if np.linalg.norm(off) > 1e-9 else _any_normal(axis)

        def uv(p: np.ndarray, foot: np.ndarray = foot, e2: np.ndarray = e2,
               axis: np.ndarray = axis, target: np.ndarray = target) -> tuple[float, float]:
            """(along the needle, towards the line) of ``p``, millimetres."""
            return float((p - foot) @ axis) * MM, float((p - target) @ e2) * MM

        entry = np.asarray(row.get("entry", point), dtype=float)
        tip = entry + axis * float(row.get("depth_m") or 0.0)
        (u0, v0), (u1, v1) = uv(entry), uv(tip)
        ax.plot([u0, u1], [v0, v1], "-", color="tab:gray", lw=2, label="needle")
        ax.plot([u1], [v1], "v", color="k", ms=5)
        rad = float(row.get("radius_m") or 0.0) * MM
        if rad > 0:
            ax.add_patch(Circle((0.0, 0.0), rad, fill=False, color="tab:red", lw=1,
                                label="lesion"))
        ax.plot([0], [0], "o", color="tab:red", ms=5, label="target")
        if row.get("planned") is not None:
            pu, pv = uv(np.asarray(row["planned"], dtype=float))
            ax.plot([pu], [pv], "x", color="tab:blue", ms=6, label="planned")
        lim = max(3.0 * max(rad, abs(v0), 2.0), 15.0)
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.grid(True, lw=0.3)
        err = row.get("error_mm")
        ax.set_title(f"{row['title']}: " + (f"{err:.2f} mm" if err is not None else "n/a"),
                     fontsize=9)
        ax.set_xlabel("along the needle (mm)", fontsize=8)
        ax.set_ylabel("to the needle line (mm)", fontsize=8)
    for ax in axes[n:]:
        ax.set_axis_off()
    axes[0].legend(loc="lower left", fontsize=6)
    fig.suptitle("Needles against their targets")
    return fig


def _any_normal(v: np.ndarray) -> np.ndarray:
    a = np.array([1.0, 0.0, 0.0]) if abs(v[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    n = np.cross(v, a)
    return n / np.linalg.norm(n)
