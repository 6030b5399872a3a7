"""A synthetic torso-like atlas (skin height field + ellipsoidal liver + landmarks) and a
simulated 'patient' made from it by a known similarity, for the registration tests."""

from __future__ import annotations

import numpy as np

from autobiopsy import transforms as tf
from autobiopsy.model import Atlas, Keypoints, PointCloud, Pose, RGBDCapture, SurfaceMesh

# Atlas frame A: x across the body (patient's left +), y head (+) to feet, z up (anterior).
HALF_WIDTH = 0.17
Y_RANGE = (-0.20, 0.22)
TABLE_Z = -0.02


def skin_height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Front surface of a torso: an elliptic dome across, chest bumps, a navel dimple."""
    across = np.sqrt(np.clip(1.0 - (x / HALF_WIDTH) ** 2, 0.0, None))
    z = 0.11 * across ** 0.8
    z = z + 0.012 * np.tanh((y - 0.05) / 0.04)  # chest higher than belly
    for cx in (-0.07, 0.07):  # pectorals
        z = z + 0.018 * np.exp(-((x - cx) ** 2 + (y - 0.15) ** 2) / (2 * 0.035 ** 2))
    z = z - 0.006 * np.exp(-(x ** 2 + (y + 0.10) ** 2) / (2 * 0.012 ** 2))  # navel
    return z


def grid_mesh(nx: int = 70, ny: int = 85) -> SurfaceMesh:
    """Triangulated skin height field over the torso rectangle (frame A)."""
    xs = np.linspace(-HALF_WIDTH, HALF_WIDTH, nx)
    ys = np.linspace(*Y_RANGE, ny)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    V = np.column_stack([X.ravel(), Y.ravel(), skin_height(X.ravel(), Y.ravel())])
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    T = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return SurfaceMesh(vertices=V, triangles=T.astype(np.int32), frame="A")


def ellipsoid_mesh(center: np.ndarray, radii: np.ndarray, n: int = 16) -> SurfaceMesh:
    """A UV-sphere ellipsoid (frame A)."""
    th = np.linspace(0.0, np.pi, n)
    ph = np.linspace(0.0, 2 * np.pi, 2 * n, endpoint=False)
    T_, P_ = np.meshgrid(th[1:-1], ph, indexing="ij")
    pts = np.column_stack([np.sin(T_.ravel()) * np.cos(P_.ravel()),
                           np.sin(T_.ravel()) * np.sin(P_.ravel()), np.cos(T_.ravel())])
    V = np.vstack([[0, 0, 1], pts, [0, 0, -1]]) * radii + center
    rings, per = n - 2, 2 * n
    tris = []
    for j in range(per):
        tris.append([0, 1 + j, 1 + (j + 1) % per])
    for i in range(rings - 1):
        for j in range(per):
            a = 1 + i * per + j
            b = 1 + i * per + (j + 1) % per
            tris += [[a, a + per, b], [b, a + per, b + per]]
    last = len(V) - 1
    base = 1 + (rings - 1) * per
    for j in range(per):
        tris.append([base + j, last, base + (j + 1) % per])
    return SurfaceMesh(vertices=V, triangles=np.array(tris, dtype=np.int32), frame="A")


LIVER_CENTER = np.array([-0.07, 0.05, 0.02])  # patient's right, under the lower ribs
LIVER_RADII = np.array([0.075, 0.05, 0.035])


def atlas() -> Atlas:
    """The synthetic atlas."""
    kp = {"left_chest": (0.07, 0.15), "right_chest": (-0.07, 0.15), "navel": (0.0, -0.10)}
    keypoints = {k: np.array([x, y, float(skin_height(np.array(x), np.array(y)))])
                 for k, (x, y) in kp.items()}
    return Atlas(skin=grid_mesh(), organs={"liver": ellipsoid_mesh(LIVER_CENTER, LIVER_RADII)},
                 keypoints=keypoints, name="synthetic")


def true_similarity(yaw_deg: float = 6.0, scale: float = 1.04) -> tuple[np.ndarray, float]:
    """A rigid ``T_B^A`` (4x4) and scale: the patient lies on a table at x ≈ 0.55 m."""
    R = tf.rotz(np.deg2rad(yaw_deg)) @ tf.rotx(np.deg2rad(2.0)) @ tf.roty(np.deg2rad(-1.5))
    return tf.make(R, [0.55, 0.03, 0.12]), scale


def patient_capture(T: np.ndarray, scale: float, noise_m: float = 0.001,
                    seed: int = 0, spacing_m: float = 0.003) -> RGBDCapture:
    """A dense noisy 'camera' cloud (B) of the scaled, moved skin plus the table around it,
    seen from a camera 0.5 m above the torso."""
    rng = np.random.default_rng(seed)
    xs = np.arange(-HALF_WIDTH, HALF_WIDTH, spacing_m / scale)
    ys = np.arange(Y_RANGE[0] + 0.03, Y_RANGE[1] - 0.03, spacing_m / scale)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    skin = np.column_stack([X.ravel(), Y.ravel(), skin_height(X.ravel(), Y.ravel())])
    skin_b = tf.apply(T, scale * skin)
    tx, ty = np.meshgrid(np.arange(0.30, 0.80, 0.006), np.arange(-0.30, 0.35, 0.006))
    table = np.column_stack([tx.ravel(), ty.ravel(), np.full(tx.size, 0.12 + TABLE_Z)])
    lo, hi = skin_b.min(axis=0), skin_b.max(axis=0)
    under = np.all((table[:, :2] > lo[:2]) & (table[:, :2] < hi[:2]), axis=1)
    pts = np.vstack([skin_b, table[~under]])
    pts = pts + rng.normal(0.0, noise_m, size=pts.shape)
    cam = Pose.from_rt(tf.rotx(np.pi), [0.55, 0.03, 0.65], parent="B", child="C")
    return RGBDCapture(rgb=np.zeros((2, 2, 3), np.uint8), depth=np.zeros((2, 2), np.float32),
                       intrinsics=np.eye(3), cloud=PointCloud(points=pts, frame="B"),
                       camera_pose=cam)


def detected_keypoints(at: Atlas, T: np.ndarray, scale: float, noise_m: float = 0.002,
                       seed: int = 1) -> Keypoints:
    """The atlas landmarks mapped into B, with detection noise."""
    rng = np.random.default_rng(seed)
    return Keypoints(positions={k: tf.apply(T, scale * v) + rng.normal(0.0, noise_m, 3)
                                for k, v in at.keypoints.items()})
