"""The true needle of the simulated 2-DOF guide: where the commanded angle and depth really put
it, with the run's seeded errors (``errors.needle``), for the simulated world and evaluators.

Geometry in the true probe frame U (z along the beam, x along the image columns, the guide
rotating in the x-z image plane about ``needle_guide.pivot_u``): the needle leaves the pivot
along ``d_U = (sin θ cos τ, sin τ, cos θ cos τ)`` with ``θ`` the commanded guide angle plus the
guide's systematic offset (``angle_offset_sd_rad``, fixed per run: what the guide calibration
measures) plus the insertion's in-plane error (``angle_sd_rad``, drawn anew at each insertion)
and ``τ`` the guide's out-of-plane tilt (``tilt_sd_rad``, fixed per run). The part in tissue
bends sideways by ``c·s²`` (``deflection_per_m`` = c, ``s`` the length past the skin entry) in
a direction fixed per run. Lengths in metres, angles in radians; results in the robot base frame B.

Nothing here talks to PyBullet: the world passes the true probe pose and a test of which
points are in tissue, so the physics runs and is tested on its own. The world's test is the
phantom's tissue: the water bath (``hardware/sim/water_bath.py``) is not in it, so a needle in
the bath finds no skin entry along the guide's whole travel and runs straight, with its base
at the pivot (``tests/sim/test_water_bath.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autobiopsy import transforms as tf
from autobiopsy.devices import NeedleTruth
from autobiopsy.errors import NeedleError
from autobiopsy.hardware.sim.error_model import NeedleErrors
from autobiopsy.tool import NeedleGuideGeometry

__all__ = ["NeedleGeometry", "NeedlePhysics"]

FloatArray = NDArray[np.float64]
InTissue = Callable[[FloatArray], NDArray[np.bool_]]
"""Which of the points (N, 3) in B (the tissue as it is now, deformed) are inside tissue."""


@dataclass(frozen=True)
class NeedleGeometry:
    """The needle at one instant (B, metres).

    Attributes:
        pivot: (3,) the guide pivot; direction: (3,) unit direction of the straight needle.
        curve: (samples, 3) points from the pivot to the (deflected) tip.
        depth_in_tissue_m: length of the needle past the skin entry (0 while outside).
    """

    pivot: FloatArray
    direction: FloatArray
    curve: FloatArray
    depth_in_tissue_m: float


class NeedlePhysics:
    """The guide's commanded state and the true needle it gives (see the module docstring).

    Args:
        guide: the guide geometry (pivot, travel).
        errors: the needle error terms.
        rng: independent generator per stream name (``needle/tilt``, ``needle/deflection``,
            ``needle/angle``, ``needle/angle_offset``), e.g. :meth:`SimWorld.rng`.
    """

    def __init__(self, guide: NeedleGuideGeometry, errors: NeedleErrors,
                 rng: Callable[[str], np.random.Generator]) -> None:
        self.guide = guide
        self.errors = errors
        self._tilt = float(rng("needle/tilt").normal(0.0, 1.0) * errors.tilt_sd_rad)
        self._bend_phase = float(rng("needle/deflection").uniform(0, 2 * np.pi))
        self._angle_rng = rng("needle/angle")
        self._offset = float(rng("needle/angle_offset").normal(0.0, 1.0)
                             * errors.angle_offset_sd_rad)
        self._angle = 0.0
        self._angle_err = 0.0
        self._depth = 0.0

    def set(self, angle_rad: float, depth_m: float) -> None:
        """Command the guide angle (rad) and insertion depth (m). Each insertion (depth
        leaving 0) draws a new in-plane angle error.

        Raises:
            NeedleError: ``depth_m`` outside the guide's travel.
        """
        if not 0.0 <= depth_m <= self.guide.max_depth_m + 1e-9:
            raise NeedleError(f"insertion depth {depth_m:.4f} m outside "
                              f"0..{self.guide.max_depth_m} m")
        if self._depth <= 1e-9 < depth_m:  # a new insertion: a new alignment error
            self._angle_err = float(self._angle_rng.normal(0.0, 1.0) * self.errors.angle_sd_rad)
        self._angle = float(angle_rad)
        self._depth = float(depth_m)

    def state(self) -> tuple[float, float]:
        """Commanded (angle rad, depth m)."""
        return self._angle, self._depth

    @property
    def inserted(self) -> bool:
        """Whether the needle is out of the guide (depth above 1 µm)."""
        return self._depth > 1e-6

    def straight_u(self) -> tuple[FloatArray, FloatArray]:
        """The guide pivot (3,) and the straight needle's true unit direction (3,) in the
        true probe frame U (commanded angle plus the run's offset and the insertion's error,
        and the tilt)."""
        theta = self._angle + self._offset + self._angle_err
        tau = self._tilt
        d_u = np.array([np.sin(theta) * np.cos(tau), np.sin(tau), np.cos(theta) * np.cos(tau)])
        return np.asarray(self.guide.pivot_u, dtype=float), d_u

    @property
    def angle_offset_rad(self) -> float:
        """The guide's systematic in-plane angle offset of this run (true − commanded), rad."""
        return self._offset

    @property
    def tilt_rad(self) -> float:
        """The guide's out-of-plane tilt of this run, rad."""
        return self._tilt

    def geometry(self, T_B_U: FloatArray, in_tissue: InTissue, samples: int = 25
                 ) -> NeedleGeometry:
        """The needle for the true probe pose ``T_B_U`` (4, 4); the skin entry is the first
        of 201 points along the straight needle for which ``in_tissue`` holds."""
        pivot_u, d_u = self.straight_u()
        pivot = tf.apply(T_B_U, pivot_u)
        d = T_B_U[:3, :3] @ d_u
        depth = self._depth
        s = np.linspace(0.0, self.guide.max_depth_m, 201)
        inside = in_tissue(pivot + np.outer(s, d))
        s_entry = float(s[np.argmax(inside)]) if inside.any() else np.inf
        s_in = max(0.0, depth - s_entry)
        # deflection direction: fixed per run, perpendicular to the needle
        e1 = np.cross(d, T_B_U[:3, 1])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(d, e1)
        bend = np.cos(self._bend_phase) * e1 + np.sin(self._bend_phase) * e2
        c = self.errors.deflection_per_m
        ss = np.linspace(0.0, depth, samples)
        curve = pivot + np.outer(ss, d) + np.outer(c * np.maximum(ss - s_entry, 0.0) ** 2, bend)
        return NeedleGeometry(pivot=pivot, direction=d, curve=curve, depth_in_tissue_m=s_in)

    def truth(self, T_B_U: FloatArray, in_tissue: InTissue) -> NeedleTruth | None:
        """The real needle: base = where it enters the skin (the pivot while still outside),
        axis = unit chord from there to the tip, tip = the deflected tip; None when
        retracted."""
        if not self.inserted:
            return None
        g = self.geometry(T_B_U, in_tissue)
        tip = g.curve[-1]
        if g.depth_in_tissue_m <= 0.0:
            return NeedleTruth(base=g.pivot, axis=g.direction, tip=tip)
        base = g.pivot + g.direction * (self._depth - g.depth_in_tissue_m)
        axis = tip - base
        return NeedleTruth(base=base, axis=axis / np.linalg.norm(axis), tip=tip)
