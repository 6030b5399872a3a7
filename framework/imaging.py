"""Ultrasound image pixels to 3-D points (paper, Section II-A, Eqs. 2–4).

The image frame F lies in the probe's x–z plane: pixel (x, y) with spacing (Sx, Sy) mm and
image origin (ox, oy) pixels (the centre column on the probe face, ``UltrasoundFrame.origin_px``)
is the point ``((x − ox)·Sx, 0, (y − oy)·Sy)`` of the probe frame U (x lateral along the image
columns, z along the beam into tissue), converted to metres; this is ``T_U^F`` applied to the
pixel. The base-frame point is then ``T_B^E · T_E^U · T_U^F · p`` where ``T_B^E · T_E^U`` is the
frame's ``probe_pose`` (``T_B^U``, stamped by the engine from the arm and the tool model).

The paper writes ``x_F = x_EE + (256 − x)·Sx``: the same mapping with the probe's lateral axis
pointing the other way; here the sign lives in the tool model's ``T_E^U``, so the image is
never mirrored in code.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autobiopsy.errors import DetectionFailed
from autobiopsy.model import Detection, UltrasoundFrame

FloatArray = NDArray[np.float64]

__all__ = ["detections_to_points", "pixels_to_base", "pixels_to_probe", "probe_to_pixels"]


def _as_pixels(pixels_xy: ArrayLike) -> FloatArray:
    p = np.asarray(pixels_xy, dtype=np.float64)
    if p.ndim == 1 and p.shape == (2,):
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 2:
        raise DetectionFailed(f"pixels must have shape (N, 2), got {p.shape}")
    return p


def pixels_to_probe(pixels_xy: ArrayLike, spacing_mm: Sequence[float] = (0.2, 0.2),
                    origin_px: Sequence[float] = (256.0, 0.0)) -> FloatArray:
    """Image pixels (N, 2) (x column, y row) to points (N, 3) in the probe frame U, metres.

    Args:
        pixels_xy: pixel coordinates (x, y); fractional values are allowed.
        spacing_mm: (Sx, Sy) lateral and axial pixel size, millimetres.
        origin_px: pixel (ox, oy) of U's origin (centre of the probe face).

    Returns:
        ``[(x − ox)·Sx, 0, (y − oy)·Sy] / 1000`` per pixel.
    """
    p = _as_pixels(pixels_xy)
    sx, sy = (float(v) / 1000.0 for v in spacing_mm)
    ox, oy = (float(v) for v in origin_px)
    out = np.zeros((len(p), 3))
    out[:, 0] = (p[:, 0] - ox) * sx
    out[:, 2] = (p[:, 1] - oy) * sy
    return out


def probe_to_pixels(points_u: ArrayLike, spacing_mm: Sequence[float] = (0.2, 0.2),
                    origin_px: Sequence[float] = (256.0, 0.0)) -> FloatArray:
    """Inverse of :func:`pixels_to_probe` for points (N, 3) in U (metres): their (x, y) pixel
    coordinates (N, 2) after orthogonal projection onto the image plane (y_U dropped)."""
    q = np.asarray(points_u, dtype=np.float64).reshape(-1, 3)
    sx, sy = (float(v) / 1000.0 for v in spacing_mm)
    ox, oy = (float(v) for v in origin_px)
    return np.column_stack([q[:, 0] / sx + ox, q[:, 2] / sy + oy])


def pixels_to_base(frame: UltrasoundFrame, pixels_xy: ArrayLike) -> FloatArray:
    """Pixels (N, 2) of ``frame`` to points (N, 3) in the base frame B, metres.

    Uses ``frame.probe_pose`` (``T_B^U``), ``frame.spacing_mm`` and ``frame.origin_px``.

    Raises:
        DetectionFailed: the frame carries no probe pose, or the pixels are not (N, 2).
    """
    if frame.probe_pose is None:
        raise DetectionFailed(f"frame {frame.index} has no probe pose; cannot lift pixels to 3-D")
    points_u = pixels_to_probe(pixels_xy, frame.spacing_mm, frame.origin_px)
    return frame.probe_pose.apply(points_u).reshape(-1, 3)


def detections_to_points(frame: UltrasoundFrame, detections: Sequence[Detection]) -> FloatArray:
    """The target pixels of all ``detections`` of ``frame`` as points (N, 3) in B, metres
    (in detection order; (0, 3) when there are none)."""
    chunks = [d.pixels for d in detections if len(d.pixels)]
    if not chunks:
        return np.zeros((0, 3))
    return pixels_to_base(frame, np.concatenate(chunks, axis=0))
