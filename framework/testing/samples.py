"""Synthetic inputs for the conformance checks (deterministic, small, no devices)."""

from __future__ import annotations

import cv2
import numpy as np

from autobiopsy import transforms as tf
from autobiopsy.model import Lesion, Pose, SkinPatch, UltrasoundFrame


def ultrasound_frame(with_lesion: bool = True, seed: int = 0, index: int = 0) -> UltrasoundFrame:
    """A 512×512 speckle-like frame at 0.2 mm/px, optionally with one bright 12 mm disc at
    pixel (256, 250); the probe sits at z = 0.2 m looking down (-z of B)."""
    rng = np.random.default_rng(seed)
    speckle = rng.rayleigh(scale=40.0, size=(512, 512))
    img = cv2.GaussianBlur(speckle, (0, 0), 1.2)
    if with_lesion:
        yy, xx = np.mgrid[0:512, 0:512]
        inside = (xx - 256) ** 2 + (yy - 250) ** 2 <= 30**2
        img[inside] *= 3.0
    img8 = np.clip(img, 0, 255).astype(np.uint8)
    pose = Pose.from_rt(tf.rotx(np.pi), [0.5, 0.0, 0.2], parent="B", child="U")
    return UltrasoundFrame(image=img8, probe_pose=pose, in_contact=True, index=index)


def blob_points(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Three 5 mm-SD blobs of 300 points (metres) plus 60 uniform noise points; returns the
    points (N, 3) and the blob centres (3, 3)."""
    rng = np.random.default_rng(seed)
    centres = np.array([[0.50, 0.00, 0.10], [0.56, 0.05, 0.09], [0.45, -0.06, 0.11]])
    blobs = [c + rng.normal(0, 0.003, size=(300, 3)) for c in centres]
    noise = rng.uniform([0.35, -0.15, 0.0], [0.65, 0.15, 0.2], size=(60, 3))
    return np.concatenate([*blobs, noise]), centres


def skin_patch(organ: str = "liver") -> SkinPatch:
    """A gently curved 120 × 80 mm skin patch around (0.55, 0, 0.2) m with outward normals."""
    xs, ys = np.meshgrid(np.linspace(0.49, 0.61, 25), np.linspace(-0.04, 0.04, 17))
    xy = np.column_stack([xs.ravel(), ys.ravel()])
    z = 0.2 - 2.0 * (xy[:, 1] ** 2)
    normals = np.column_stack([np.zeros(len(xy)), 4.0 * xy[:, 1], np.ones(len(xy))])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return SkinPatch(organ=organ, points=np.column_stack([xy, z]), normals=normals)


def lesion(depth_m: float = 0.05) -> Lesion:
    """A 16 mm lesion ``depth_m`` below the centre of :func:`skin_patch`."""
    return Lesion(label=0, centroid=np.array([0.55, 0.0, 0.2 - depth_m]),
                  extent=np.array([0.016, 0.016, 0.016]), point_count=200, confidence=0.9)
