"""Cluster the scan's 3-D target points into lesions (DBSCAN in the paper), then give each
lesion its support (frames and sweeps that see it) and centre it along the sweep from its
cross-sections (:func:`slice_centred`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from autobiopsy.engine.steps.base import Step, StepContext
from autobiopsy.imaging import pixels_to_base
from autobiopsy.model import Detection, Lesion, UltrasoundFrame


class Cluster(Step):
    """The clusterer on every target point of the scan (B, metres)."""

    name = "clustering"
    needs = ("clusterer",)
    consumes = ("target_points",)
    produces = ("clusters", "lesions")

    def run(self, ctx: StepContext) -> dict[str, Any]:
        chunks = ctx.data["target_points"]
        points = np.concatenate(chunks, axis=0) if chunks else np.zeros((0, 3))
        result = ctx.rig.one("clusterer").cluster(points)
        frames, detections = ctx.data.get("frames", []), ctx.data.get("detections", [])
        lesions = with_support(list(result.lesions), frames, detections,
                               ctx.data.get("frame_sweeps", []))
        lesions, shifts = slice_centred(lesions, frames, detections)
        ctx.data["clusters"] = result
        ctx.data["lesions"] = lesions
        ctx.report.lesions = list(lesions)
        for lesion in lesions:
            ctx.notify("autobiopsy_lesion_found", lesion=lesion, run_id=ctx.run_id,
                       run_dir=str(ctx.run_dir))
        return {"points": len(points), "lesions": len(result.lesions),
                "noise": result.noise_count,
                "slice_centring_mm": [None if d is None else round(1e3 * d, 2) for d in shifts]}


SUPPORT_MARGIN_M = 0.003
"""A detection supports a lesion when its centre lies within the lesion's extent grown by
this margin (a detection's centre is good to about a millimetre)."""


def _supporting(lesion: Lesion, centres: list[tuple[int, Detection, np.ndarray]]
                ) -> list[tuple[int, Detection, np.ndarray]]:
    """The (frame index, detection, centre in B) of ``centres`` that lie on ``lesion``."""
    half = np.asarray(lesion.extent) / 2 + SUPPORT_MARGIN_M
    return [t for t in centres if np.all(np.abs(t[2] - lesion.centroid) <= half)]


def _centres(frames: list[UltrasoundFrame], detections: list[list[Detection]]
             ) -> list[tuple[int, Detection, np.ndarray]]:
    """Every detection of the scan with its frame index and its circle centre lifted to B."""
    out: list[tuple[int, Detection, np.ndarray]] = []
    for i, (frame, dets) in enumerate(zip(frames, detections, strict=False)):
        if dets and frame.probe_pose is not None:
            lifted = pixels_to_base(frame, np.array([d.center_px for d in dets]))
            out.extend((i, d, c) for d, c in zip(dets, lifted, strict=True))
    return out


PARALLEL_COS = float(np.cos(np.deg2rad(10.0)))
"""Image planes whose normals are within 10° of their mean count as parallel slices."""


def slice_centred(lesions: list[Lesion], frames: list[UltrasoundFrame],
                  detections: list[list[Detection]]) -> tuple[list[Lesion], list[float | None]]:
    """``lesions`` re-centred along the normal of the image planes that cut them, and the
    shift of each (metres along that normal; None where the centroid is kept).

    The clusterer's centroid is the mean of the target pixels lifted to B, which weights each
    slice by its area: along the sweep it lands wherever the frames happen to cut the lesion
    (0.46 mm off for a 17 mm target with frames 4 mm apart in ``sim-perfect``), not at its
    centre. A ball cut by parallel planes at offsets ``s_i`` (along their normal n, metres)
    shows circles of radius ``r_i`` with ``r_i² = R² − (s_i − s_c)²``, i.e. ``r_i² + s_i² = k +
    2·s_c·s_i``, linear in (k, s_c): the least-squares ``s_c`` is the centre along n, whatever
    the sampling. In the image plane the centroid stays the pixel mean (the circle centres
    agree with it there). Each detection lying on the lesion (as in :func:`with_support`)
    gives one ``(s_i, r_i)``, ``r_i`` its circle's radius in the mean pixel spacing.

    The centroid is kept (shift None) unless the fit is well posed and plausible: at least
    three distinct plane offsets, all planes within 10° of parallel, a positive ``R²``, and
    ``s_c`` inside the sampled offsets and no farther from the mean than the largest gap
    between neighbouring offsets (the area-weighted mean cannot be farther off than that).
    """
    centres = _centres(frames, detections)
    out: list[Lesion] = []
    shifts: list[float | None] = []
    for les in lesions:
        on = _supporting(les, centres)
        shift = _slice_shift(les, [(frames[i], d, c) for i, d, c in on])
        shifts.append(shift)
        if shift is None:
            out.append(les)
            continue
        normal = _mean_normal([frames[i] for i, _, _ in on])
        assert normal is not None
        centroid = np.asarray(les.centroid) + shift * normal
        out.append(type(les).model_validate({**dict(les), "centroid": centroid}))
    return out, shifts


def _mean_normal(frames: list[UltrasoundFrame]) -> np.ndarray | None:
    """Mean unit normal (the probe's y axis, sign-aligned) of the frames' image planes, or
    None when they are not parallel within :data:`PARALLEL_COS`."""
    normals = np.array([f.probe_pose.rotation[:, 1] for f in frames if f.probe_pose is not None])
    if len(normals) == 0:
        return None
    normals *= np.where(normals @ normals[0] < 0, -1.0, 1.0)[:, None]
    mean = normals.mean(axis=0)
    mean /= np.linalg.norm(mean)
    if np.min(normals @ mean) < PARALLEL_COS:
        return None
    return np.asarray(mean)


def _slice_shift(lesion: Lesion, on: list[tuple[UltrasoundFrame, Detection, np.ndarray]]
                 ) -> float | None:
    """The fitted centre offset ``s_c`` of :func:`slice_centred` (metres), or None."""
    normal = _mean_normal([f for f, _, _ in on])
    if normal is None:
        return None
    s = np.array([float(np.dot(c - np.asarray(lesion.centroid), normal)) for _, _, c in on])
    r = np.array([d.radius_px * 1e-3 * float(np.mean(f.spacing_mm)) for f, d, _ in on])
    distinct = np.unique(np.round(s, 5))
    if len(distinct) < 3:
        return None
    A = np.column_stack([np.ones_like(s), 2.0 * s])
    k, s_c = np.linalg.lstsq(A, r**2 + s**2, rcond=None)[0]
    if k + s_c**2 <= 0 or not distinct[0] <= s_c <= distinct[-1]:
        return None
    if abs(s_c) > float(np.max(np.diff(distinct))):
        return None
    return float(s_c)


def with_support(lesions: list[Lesion], frames: list[UltrasoundFrame],
                 detections: list[list[Detection]], sweeps: list[int]) -> list[Lesion]:
    """``lesions`` with ``support_frames`` and ``support_sweeps``: how many scan frames (and
    distinct sweeps among them) have a detection whose centre, lifted to B, lies on the
    lesion (inside its extent grown by :data:`SUPPORT_MARGIN_M`)."""
    centres = _centres(frames, detections)
    out = []
    for les in lesions:
        on = {i for i, _, _ in _supporting(les, centres)}
        swept = {sweeps[i] for i in on if i < len(sweeps)}
        out.append(type(les).model_validate({**dict(les), "support_frames": len(on),
                                             "support_sweeps": len(swept)}))
    return out
