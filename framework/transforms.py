"""SE(3) helpers on 4x4 homogeneous matrices (metres, radians).

Convention: ``T_a_b`` maps coordinates expressed in frame ``b`` into frame ``a``
(``p_a = T_a_b @ p_b``); the paper writes it ``T^b_a``. Both the simulated rig and the real
adapters use these functions, so they live in the framework.

Rotations go through :class:`scipy.spatial.transform.Rotation`; this module is the project's
thin, typed facade over it (plain 3x3 / 4x4 float arrays in and out). None of these runs in the
1 kHz control loop (a SciPy rotation costs ~20-60 µs against a few µs for a hand-written
formula; the loop uses pinocchio and PyBullet's own conversions).
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

FloatArray = NDArray[np.float64]


@functools.cache
def _rotation() -> type[Rotation]:
    """SciPy's Rotation, imported on first use (SciPy costs ~0.6 s to import, and light
    commands such as ``autobiopsy validate`` import this module)."""
    from scipy.spatial.transform import Rotation

    return Rotation

__all__ = [
    "apply",
    "axis_angle",
    "from_axis_angle",
    "inverse",
    "look_at",
    "look_rotation",
    "make",
    "orthonormalize",
    "quaternion",
    "rotation_error",
    "rotx",
    "roty",
    "rotz",
    "rpy_to_matrix",
    "translation",
]


def make(rotation: ArrayLike | None = None, translation: ArrayLike | None = None) -> FloatArray:
    """Build a 4x4 transform from a 3x3 rotation and a translation in metres."""
    out = np.eye(4)
    if rotation is not None:
        out[:3, :3] = np.asarray(rotation, dtype=float)
    if translation is not None:
        out[:3, 3] = np.asarray(translation, dtype=float)
    return out


def translation(xyz: ArrayLike) -> FloatArray:
    """Pure translation by ``xyz`` metres."""
    return make(None, xyz)


def inverse(T: ArrayLike) -> FloatArray:
    """Inverse of a rigid transform (uses the transpose of the rotation)."""
    M = np.asarray(T, dtype=float)
    R = M[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ M[:3, 3]
    return out


def apply(T: ArrayLike, points: ArrayLike) -> FloatArray:
    """Transform points of shape (3,) or (N, 3) by the 4x4 ``T``."""
    M = np.asarray(T, dtype=float)
    P = np.asarray(points, dtype=float)
    return P @ M[:3, :3].T + M[:3, 3]


def rotx(angle: float) -> FloatArray:
    """Rotation matrix about x by ``angle`` radians."""
    return _rotation().from_euler("x", angle).as_matrix()


def roty(angle: float) -> FloatArray:
    """Rotation matrix about y by ``angle`` radians."""
    return _rotation().from_euler("y", angle).as_matrix()


def rotz(angle: float) -> FloatArray:
    """Rotation matrix about z by ``angle`` radians."""
    return _rotation().from_euler("z", angle).as_matrix()


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """URDF fixed-axis roll-pitch-yaw (radians) to a rotation matrix: Rz(yaw) Ry(pitch) Rx(roll)."""
    return _rotation().from_euler("xyz", (roll, pitch, yaw)).as_matrix()  # lower case: extrinsic


def from_axis_angle(axis: ArrayLike, angle: float) -> FloatArray:
    """Rotation matrix about ``axis`` (any length; normalised here) by ``angle`` radians;
    the identity for an axis shorter than 1e-12."""
    a = np.asarray(axis, dtype=float)
    n = np.linalg.norm(a)
    if n < 1e-12:
        return np.eye(3)
    return _rotation().from_rotvec(a * (angle / n)).as_matrix()


def axis_angle(R: ArrayLike) -> FloatArray:
    """Rotation vector (axis times angle, radians, angle in [0, π]) of a 3x3 rotation matrix."""
    return _rotation().from_matrix(np.asarray(R, dtype=float)).as_rotvec()


def rotation_error(R_current: ArrayLike, R_desired: ArrayLike) -> FloatArray:
    """Rotation vector (base frame, radians) that turns ``R_current`` into ``R_desired``."""
    Rc = np.asarray(R_current, dtype=float)
    Rd = np.asarray(R_desired, dtype=float)
    return axis_angle(Rd @ Rc.T)


def orthonormalize(R: ArrayLike) -> FloatArray:
    """Closest rotation matrix to ``R`` in the Frobenius norm (a proper rotation, det +1)."""
    return _rotation().from_matrix(np.asarray(R, dtype=float)).as_matrix()


def quaternion(R: ArrayLike) -> FloatArray:
    """Unit quaternion ``(x, y, z, w)`` (scalar last, PyBullet's order; ``w >= 0``) of a 3x3
    rotation matrix."""
    return _rotation().from_matrix(np.asarray(R, dtype=float)).as_quat(canonical=True)


def look_rotation(z_axis: ArrayLike, reference_y: ArrayLike = (0.0, 1.0, 0.0)) -> FloatArray:
    """Rotation whose z column is ``z_axis``, built as in the paper's Eq. for scan poses.

    ``x = z × y_ref / |z × y_ref|``, ``y = z × x``; columns ``[x y z]``. ``reference_y`` is the
    robot base's y axis unless given. Raises ``ValueError`` when ``z_axis`` is parallel to it.
    """
    z = np.asarray(z_axis, dtype=float)
    z = z / np.linalg.norm(z)
    x = np.cross(z, np.asarray(reference_y, dtype=float))
    nx = np.linalg.norm(x)
    if nx < 1e-9:
        raise ValueError("z axis is parallel to the reference y axis")
    x /= nx
    y = np.cross(z, x)
    y /= np.linalg.norm(y)
    return np.column_stack([x, y, z])


def look_at(eye: ArrayLike, target: ArrayLike, right: ArrayLike = (1.0, 0.0, 0.0)) -> FloatArray:
    """Pose (4×4) at ``eye`` whose z axis points at ``target`` and whose x axis is as close as
    possible to ``right`` (a camera looking at a point: z forward, x right, y down).

    ``z = (target − eye)/|·|``, ``x = right − (right·z) z`` normalised, ``y = z × x``. Raises
    ``ValueError`` when ``eye`` and ``target`` coincide or ``right`` is parallel to ``z``.
    """
    e = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - e
    nz = np.linalg.norm(z)
    if nz < 1e-9:
        raise ValueError("eye and target coincide")
    z = z / nz
    r = np.asarray(right, dtype=float)
    x = r - z * float(r @ z)
    nx = np.linalg.norm(x)
    if nx < 1e-9:
        raise ValueError("the right vector is parallel to the viewing direction")
    x = x / nx
    return make(np.column_stack([x, np.cross(z, x), z]), e)
