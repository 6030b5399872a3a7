"""What the built-in calibrations share: moving the arm to a view, and rigid transforms as
6-vectors for the least-squares solvers. Metres and radians; poses ``T_parent_child``."""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray

from autobiopsy import transforms as tf
from autobiopsy.devices import Arm
from autobiopsy.errors import CalibrationError, ControlError, TargetUnreachable
from autobiopsy.model import Pose
from autobiopsy.stages import Controller

FloatArray = NDArray[np.float64]

__all__ = ["from_vec", "move_probe", "need_views", "rotation_deg", "to_vec"]


def to_vec(T: FloatArray) -> FloatArray:
    """(6,) ``[rotation vector (rad), translation (m)]`` of a 4 x 4 rigid transform."""
    R = np.asarray(T, dtype=float)[:3, :3]
    return np.concatenate([tf.axis_angle(R), np.asarray(T, dtype=float)[:3, 3]])


def from_vec(v: FloatArray) -> FloatArray:
    """The 4 x 4 rigid transform of a (6,) ``[rotation vector, translation]``."""
    w = np.asarray(v[:3], dtype=float)
    angle = float(np.linalg.norm(w))
    R = np.eye(3) if angle < 1e-12 else tf.from_axis_angle(w / angle, angle)
    return tf.make(R, v[3:6])


def rotation_deg(A: FloatArray, B: FloatArray) -> float:
    """Angle between the rotations of two transforms, degrees."""
    R = np.asarray(A, dtype=float)[:3, :3].T @ np.asarray(B, dtype=float)[:3, :3]
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def move_probe(controller: Controller, arm: Arm, T_B_U: FloatArray, contact: bool,
               log: logging.Logger, what: str) -> str | None:
    """Move the probe to ``T_B_U`` with the rig's controller; None when the arm got there,
    else why not (the view is then rejected, the calibration goes on)."""
    try:
        result = controller.move_to(arm, Pose(matrix=T_B_U, parent="B", child="U"),
                                    contact=contact)
    except TargetUnreachable as exc:
        return f"{what}: unreachable ({exc})"
    except ControlError as exc:
        arm.stop()
        log.warning("%s: %s", what, exc)
        return f"{what}: {type(exc).__name__}: {exc}"
    if result.skipped:
        return f"{what}: skipped ({result.note})"
    return None


def need_views(kind: str, used: int, needed: int, reasons: list[str]) -> None:
    """Raise :class:`CalibrationError` when fewer than ``needed`` views were usable."""
    if used < needed:
        why = f"; first problem: {reasons[0]}" if reasons else ""
        raise CalibrationError(f"{kind}: {used} usable views, at least {needed} needed "
                               f"({len(reasons)} rejected{why})")
