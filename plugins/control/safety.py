"""Force watchdog and contact-force statistics shared by the controllers.

Sign convention: the contact force *along the probe axis* is the component of the external
force on the tool (``ArmState.wrench[:3]``, base frame, applied by the environment to the
tool) opposite the probe's z axis, so pressing the probe into the skin gives a positive
value. Newtons.
"""

from __future__ import annotations

import math

import numpy as np

from autobiopsy.devices import Arm, ArmState
from autobiopsy.errors import ForceLimitExceeded

__all__ = ["ForceStats", "ForceWatchdog", "axial_force"]


def axial_force(state: ArmState, probe_axis_b: np.ndarray) -> float:
    """Contact force along the probe axis (N, pushing into the skin > 0).

    Args:
        state: the arm state whose ``wrench`` holds the force on the tool (base frame).
        probe_axis_b: unit z axis of the probe frame U in the base frame.
    """
    f = state.wrench
    return -float(f[0] * probe_axis_b[0] + f[1] * probe_axis_b[1] + f[2] * probe_axis_b[2])


class ForceStats:
    """Running statistics of the axial contact force over control steps (Welford-free sums:
    the values are a few newtons, so plain sums are accurate)."""

    def __init__(self) -> None:
        self.n = 0
        self.out_of_contact = 0
        self._sum = 0.0
        self._sumsq = 0.0
        self.max = 0.0

    def add(self, force_n: float, in_contact: bool) -> None:
        """Record one control step."""
        self.n += 1
        self._sum += force_n
        self._sumsq += force_n * force_n
        if force_n > self.max:
            self.max = force_n
        if not in_contact:
            self.out_of_contact += 1

    @property
    def mean(self) -> float:
        """Mean force, N (0 without samples)."""
        return self._sum / self.n if self.n else 0.0

    @property
    def sd(self) -> float:
        """Population standard deviation of the force, N."""
        if not self.n:
            return 0.0
        m = self.mean
        return math.sqrt(max(0.0, self._sumsq / self.n - m * m))

    @property
    def out_of_contact_fraction(self) -> float:
        """Share of steps without contact, in [0, 1]."""
        return self.out_of_contact / self.n if self.n else 0.0


class ForceWatchdog:
    """Checks every control step's axial force against the safety limit and keeps the stats.

    Args:
        arm: the arm to stop when the limit is passed.
        limit_n: force threshold, N (``context.safety.force_limit_n``; paper: 12 N).
        contact_threshold_n: force above which the probe counts as in contact when the arm
            does not report contact itself.
    """

    def __init__(self, arm: Arm, limit_n: float, contact_threshold_n: float) -> None:
        self.arm = arm
        self.limit_n = float(limit_n)
        self.contact_threshold_n = float(contact_threshold_n)
        self.stats = ForceStats()
        self.last_force_n = 0.0
        self.last_in_contact = False

    def check(self, state: ArmState, probe_axis_b: np.ndarray) -> float:
        """Record the step; stop the arm and raise above the limit.

        Returns:
            The axial force, N.

        Raises:
            ForceLimitExceeded: the force passed ``limit_n``; ``arm.stop()`` was called first.
        """
        force = axial_force(state, probe_axis_b)
        contact = state.in_contact if state.in_contact is not None else (
            force > self.contact_threshold_n)
        self.last_force_n = force
        self.last_in_contact = bool(contact)
        self.stats.add(force, bool(contact))
        if force > self.limit_n:
            self.arm.stop()
            raise ForceLimitExceeded(force, self.limit_n)
        return force
