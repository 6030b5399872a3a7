"""A water tank on the table of the simulated world: the needle-guide calibration's medium.

A lab calibrates its needle guide with the probe and the needle in a water bath
(``docs/calibration.md``, "Needle guide"): no tissue, so the needle runs straight and nothing
in the image but the needle. This is that bath: an open box on the table (axis-aligned in B),
``center_xy_m`` and ``inner_size_m`` its inside, filled from the table top up to
``surface_z_m``. Off by default; ``profiles/sim-calibration.yaml`` sets it out beyond the
mannequin's shoulders, where the arm reaches and away from the mannequin and the board.

What the bath does, each from the physics (``docs/simulation.md``, "The water bath"):

- **ultrasound**: water is a coupling medium, so a point of the (convex) face under the water
  surface is coupled (:meth:`WaterBath.face_wetted`), and water is anechoic: no scatterers, so
  no speckle and no tissue echo; its attenuation is that of water (0.00217 dB/(cm·MHz²),
  ``attenuation_db_cm_mhz`` at the renderer's 3.5 MHz). The renderer sees water as a tissue
  class of its own (:data:`WATER`, echogenicity 0) through :meth:`WaterBath.tissue_fn`; the
  needle is drawn in water as in tissue (:meth:`WaterBath.needle_in_water`); the noise floor
  and the echo clutter of the error model are unchanged (the clutter multiplies the tissue's
  echo, of which water has none).
- **needle**: the world's tissue (``phantom.tissue``) does not know the bath: water is not
  tissue to the needle physics, so its skin entry is never found in the bath (no bend, no
  insertion forces, no tissue motion), as long as the bath is deep enough that the needle does
  not reach the floor (:meth:`WaterBath.contains` the needle's whole travel: see the test).
- **contact**: the contact model looks up the mannequin's skin only; outside the torso the skin
  is the table top, below the water: a probe face in the water touches nothing (no force).

Units: metres; positions in the robot base frame B.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, model_validator

from autobiopsy import transforms as tf
from autobiopsy.model import Config

__all__ = ["WATER", "WATER_ATTENUATION_DB_CM_MHZ2", "WaterBath", "WaterBathConfig",
           "add_bath"]

FloatArray = NDArray[np.float64]

WATER = 3
"""Tissue label of water for the renderer (the phantom's are 0 air, 1 soft tissue, 2 agar,
10 + k lesion k)."""

WATER_ATTENUATION_DB_CM_MHZ2 = 0.00217
"""Attenuation of distilled water at 20 °C, dB/(cm·MHz²): it grows with the square of the
frequency, 2.17e-3·f² dB/cm (the power law of Szabo, *Diagnostic Ultrasound Imaging: Inside
Out*, 2004, fitted to Pinkerton's 1949 measurements; as quoted by k-Wave's
``attenuationWater``, http://www.k-wave.org/documentation/waterAbsorption.php)."""


class WaterBathConfig(Config):
    """The water tank (inside dimensions; B, metres).

    Attributes:
        center_xy_m: centre of the tank's inside on the table (B x, y). Default: beyond the
            mannequin's shoulders (y_M > 0.32 m with the default placement), on the table,
            within the arm's reach for a probe pointing down.
        inner_size_m: inside size along B x and B y.
        surface_z_m: height of the water surface in B (the tank is filled from the table
            top; 0.12 m of water on the default table at z = 0: deeper than the needle's
            travel below a probe face a few millimetres under the surface).
        wall_m: wall and floor thickness, for the picture only (the walls are visual).
        frequency_mhz: the frequency at which the renderer's linear-in-frequency attenuation
            is matched to water's quadratic one (the renderer's default 3.5 MHz).
    """

    center_xy_m: tuple[float, float] = (0.50, 0.43)
    inner_size_m: tuple[float, float] = (0.16, 0.12)
    surface_z_m: float = Field(default=0.12, gt=-1.0, lt=2.0)
    wall_m: float = Field(default=0.004, ge=0.0, le=0.05)
    frequency_mhz: float = Field(default=3.5, gt=0.0)

    @model_validator(mode="after")
    def _positive(self) -> WaterBathConfig:
        if min(self.inner_size_m) <= 0.0:
            raise ValueError(f"inner_size_m {self.inner_size_m} must be positive")
        return self

    @property
    def attenuation_db_cm_mhz(self) -> float:
        """Water's attenuation in the renderer's dB/(cm·MHz) at ``frequency_mhz``."""
        return WATER_ATTENUATION_DB_CM_MHZ2 * self.frequency_mhz


@dataclass(frozen=True)
class _WaterSample:
    """A tissue sample with water written in (``TissueLike`` of the renderer)."""

    label: NDArray[Any]
    echogenicity: NDArray[np.float32]
    attenuation_db_cm_mhz: NDArray[np.float32]


class WaterBath:
    """The water in the tank (see the module docstring).

    Args:
        config: the tank.
        floor_z_m: the inside of its floor, B z (the table top).
    """

    def __init__(self, config: WaterBathConfig, floor_z_m: float) -> None:
        self.config = config
        self.floor_z_m = float(floor_z_m)
        if config.surface_z_m <= self.floor_z_m:
            raise ValueError(f"water surface {config.surface_z_m} m not above the tank's floor "
                             f"{self.floor_z_m} m")
        c = np.asarray(config.center_xy_m, dtype=float)
        h = 0.5 * np.asarray(config.inner_size_m, dtype=float)
        self._lo = np.array([*(c - h), self.floor_z_m])
        self._hi = np.array([*(c + h), config.surface_z_m])

    @property
    def surface_z_m(self) -> float:
        """The water surface, B z (m)."""
        return float(self.config.surface_z_m)

    def contains(self, points_b: Any) -> NDArray[np.bool_]:
        """Which points (N, 3) in B (m) are in the water (inside the tank, at or below the
        surface)."""
        P = np.asarray(points_b, dtype=float).reshape(-1, 3)
        out: NDArray[np.bool_] = np.all((self._lo <= P) & (self._hi >= P), axis=1)
        return out

    def tissue_fn(self, tissue_fn: Callable[[Any], Any]) -> Callable[[Any], _WaterSample]:
        """``tissue_fn`` (points (N, 3) in B -> labels, echogenicity, attenuation) with the
        water written in where it found air: label :data:`WATER`, echogenicity 0 (anechoic),
        water's attenuation. For the renderer only: the needle and the contact physics keep
        the phantom's own tissue (water is not tissue to them)."""
        att = np.float32(self.config.attenuation_db_cm_mhz)

        def sample(points_b: Any) -> _WaterSample:
            t = tissue_fn(points_b)
            label = np.asarray(t.label)
            wet = (label == 0) & self.contains(points_b)
            if not wet.any():
                return _WaterSample(label, np.asarray(t.echogenicity, np.float32),
                                    np.asarray(t.attenuation_db_cm_mhz, np.float32))
            label = label.copy()
            echo = np.array(t.echogenicity, dtype=np.float32)
            atten = np.array(t.attenuation_db_cm_mhz, dtype=np.float32)
            label[wet] = WATER
            echo[wet] = 0.0
            atten[wet] = att
            return _WaterSample(label, echo, atten)

        return sample

    def face_wetted(self, T_B_U: Any, lateral_u: Any, radius_m: float) -> NDArray[np.bool_]:
        """Which lateral positions (K,) of a convex face (m along U x, where the scan lines
        leave it) are under water for the probe at ``T_B_U`` (4, 4): the face point at lateral
        ``s`` lies ``R − √(R² − s²)`` behind the plane of the face centre (``radius_m`` = R),
        so a face pointing down must be under the surface by that much at its edges (8 mm at
        ±30 mm on a 60 mm radius) for every line to couple."""
        s = np.asarray(lateral_u, dtype=float).reshape(-1)
        R = float(radius_m)
        z = -(R - np.sqrt(np.maximum(R * R - s * s, 0.0)))
        pts_u = np.column_stack([s, np.zeros_like(s), z])
        return self.contains(tf.apply(np.asarray(T_B_U, dtype=float), pts_u))

    def needle_in_water(self, curve_b: FloatArray | None) -> FloatArray | None:
        """The part of the needle (a polyline (K, 3) in B from the guide pivot to the tip) that
        is in the water, from where it crosses into it (found to 1 µm on the segment that
        crosses) to where it leaves it or ends: what the image shows; None when no part is
        in the water."""
        if curve_b is None:
            return None
        P = np.asarray(curve_b, dtype=float).reshape(-1, 3)
        inside = self.contains(P)
        if not inside.any():
            return None
        i = int(np.argmax(inside))
        j = i + int(np.argmin(inside[i:])) if not inside[i:].all() else len(P)
        pts = [P[k] for k in range(i, j)]
        if i > 0:
            pts.insert(0, self._crossing(P[i - 1], P[i]))
        if j < len(P):
            pts.append(self._crossing(P[j], P[j - 1]))
        return np.vstack(pts) if len(pts) >= 2 else None

    def _crossing(self, outside: FloatArray, inside: FloatArray) -> FloatArray:
        """The point where the segment from a point out of the water to one in it enters it
        (bisection to 1 µm)."""
        a, b = np.asarray(outside, float), np.asarray(inside, float)
        while float(np.linalg.norm(b - a)) > 1e-6:
            m = 0.5 * (a + b)
            if self.contains(m[None])[0]:
                b = m
            else:
                a = m
        return b


def add_bath(client: int, T_W_B: FloatArray, bath: WaterBath) -> list[int]:
    """The tank's walls and floor as visual bodies (nothing collides with them, as with the
    mannequin) in the PyBullet ``client``; ``T_W_B`` the robot base in PyBullet's world frame.
    Returns their body ids."""
    from autobiopsy.hardware.sim.bullet import pybullet as p

    cfg = bath.config
    w = cfg.wall_m
    cx, cy = cfg.center_xy_m
    hx, hy = 0.5 * cfg.inner_size_m[0], 0.5 * cfg.inner_size_m[1]
    z0, z1 = bath.floor_z_m, cfg.surface_z_m + 0.01  # walls 10 mm above the water
    hz = 0.5 * (z1 - z0)
    boxes = [((cx, cy, z0 - w / 2), (hx + w, hy + w, w / 2)),  # floor
             ((cx - hx - w / 2, cy, z0 + hz), (w / 2, hy + w, hz)),
             ((cx + hx + w / 2, cy, z0 + hz), (w / 2, hy + w, hz)),
             ((cx, cy - hy - w / 2, z0 + hz), (hx, w / 2, hz)),
             ((cx, cy + hy + w / 2, z0 + hz), (hx, w / 2, hz))]
    bodies = []
    for centre, half in boxes:
        if min(half) <= 0.0:
            continue
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=list(half),
                                  rgbaColor=[0.75, 0.85, 0.95, 1.0], physicsClientId=client)
        T = np.asarray(T_W_B, dtype=float) @ tf.make(np.eye(3), centre)
        bodies.append(int(p.createMultiBody(
            baseMass=0, baseVisualShapeIndex=vis, basePosition=T[:3, 3].tolist(),
            baseOrientation=tf.quaternion(T[:3, :3]).tolist(), physicsClientId=client)))
    return bodies
