"""A tiny analytic tissue for the ultrasound tests: flat skin, uniform soft tissue, spheres.

Base frame B with z up; the skin is the plane ``z = skin_z`` with tissue below it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from autobiopsy import transforms as tf


@dataclass
class Sample:
    label: np.ndarray
    echogenicity: np.ndarray
    attenuation_db_cm_mhz: np.ndarray


@dataclass
class Sphere:
    center: np.ndarray
    radius_m: float
    echogenicity: float = 3.0
    attenuation_db_cm_mhz: float = 0.3


@dataclass
class SlabTissue:
    """Soft tissue below ``skin_z`` holding spheres (echogenicity 1, 0.3 dB/cm/MHz: what the
    simulator's TGC undoes, so the image is flat with depth)."""

    skin_z: float = 0.15
    spheres: list[Sphere] = field(default_factory=list)
    attenuation: float = 0.3

    def __call__(self, points_b: np.ndarray) -> Sample:
        p = np.asarray(points_b, dtype=float)
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        inside = z <= self.skin_z
        label = inside.astype(np.int16)
        echo = inside.astype(np.float32)
        att = echo * np.float32(self.attenuation)
        for k, s in enumerate(self.spheres):
            m = ((x - s.center[0]) ** 2 + (y - s.center[1]) ** 2 + (z - s.center[2]) ** 2
                 < s.radius_m ** 2) & inside
            label[m] = 10 + k
            echo[m] = s.echogenicity
            att[m] = s.attenuation_db_cm_mhz
        return Sample(label, echo, att)


def probe_down(x: float, y: float, z: float, tilt_rad: float = 0.0,
               yaw_rad: float = 0.0) -> np.ndarray:
    """T_B_U of a probe at (x, y, z) looking down (U z = −B z), optionally rolled about its
    elevation axis by ``tilt_rad`` and turned about the vertical by ``yaw_rad``."""
    R = tf.rotz(yaw_rad) @ np.diag([1.0, -1.0, -1.0]) @ tf.roty(tilt_rad)
    return tf.make(R, [x, y, z])
