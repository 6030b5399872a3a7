"""The simulated 2-DOF needle guide (plugin ``needle_driver: pybullet``).

Moves are blocking and speed-limited, like the Dynamixel guide's profile moves: the driver
updates the guide joints and the true needle in small steps (``update_period_s``) and lets
simulated time pass between them — through the caller's ``wait(dt)`` when one is given (the
engine passes the controller's ``holder(arm)``, a ``controller.hold(arm, dt)`` per call that
keeps its set-up across the move, so the arm's controller keeps running while the needle's
forces push the probe), else by :meth:`SimWorld.advance` (the arm held in position).
Homing drives the needle out (depth 0) and the guide to its mechanical stop at the lower end
of its range, ``needle_guide.angle_min_rad``; commands before homing are refused.

Errors: out-of-range angles or depths, rotating the guide while the needle is in, and use
before homing raise :class:`~autobiopsy.errors.NeedleError`; use before ``connect()`` raises
:class:`~autobiopsy.errors.DeviceDisconnected`.
"""

from __future__ import annotations

import math

from autobiopsy.context import BuildContext
from autobiopsy.devices import Capability, NeedleDriver, NeedleState, NeedleWait
from autobiopsy.errors import DeviceFault, NeedleError
from autobiopsy.hardware.sim.config import SimNeedleConfig
from autobiopsy.hardware.sim.world import SimWorld, world_from_context

__all__ = ["SimNeedleConfig", "SimNeedleDriver", "make_needle_driver"]


class SimNeedleDriver(NeedleDriver):
    """The simulated needle guide (see the module docstring)."""

    capabilities = frozenset({Capability.SIMULATED})
    config: SimNeedleConfig

    def __init__(self, config: SimNeedleConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self._homed = False

    @property
    def world(self) -> SimWorld:
        """The shared world."""
        return world_from_context(self.context, "needle_driver.pybullet")

    def _connect(self) -> None:
        if self.world.closed:
            raise DeviceFault("the simulated world is closed", device=self.name)

    def _close(self) -> None:
        self._homed = False

    # --- commands ------------------------------------------------------------------------
    def state(self) -> NeedleState:
        """Guide angle (rad), insertion depth (m) and homed flag."""
        self._require_connected()
        angle, depth = self.world.needle_state()
        return NeedleState(angle_rad=angle, depth_m=depth, homed=self._homed)

    def home(self) -> NeedleState:
        """Retract, then drive the guide to its lower mechanical stop."""
        self._require_connected()
        angle, depth = self.world.needle_state()
        if depth > 0:
            self._move(angle, 0.0, None)
        self._move(self.world.tool.needle_guide.angle_min_rad, 0.0, None)
        self._homed = True
        return self.state()

    def set_angle(self, angle_rad: float, *, wait: NeedleWait | None = None) -> NeedleState:
        """Rotate the guide to ``angle_rad`` (within the guide's range; needle retracted);
        ``wait(dt)`` lets ``dt`` seconds pass between updates (default: the world advances
        with the arm held)."""
        self._require_homed()
        guide = self.world.tool.needle_guide
        if not guide.angle_min_rad - 1e-9 <= angle_rad <= guide.angle_max_rad + 1e-9:
            raise NeedleError(f"guide angle {math.degrees(angle_rad):.2f}° outside "
                              f"{math.degrees(guide.angle_min_rad):.1f}..."
                              f"{math.degrees(guide.angle_max_rad):.1f}°")
        _, depth = self.world.needle_state()
        if depth > 1e-9:
            raise NeedleError("cannot rotate the guide while the needle is inserted")
        self._move(angle_rad, 0.0, wait)
        return self.state()

    def insert(self, depth_m: float, *, wait: NeedleWait | None = None) -> NeedleState:
        """Advance (or pull back) the needle to ``depth_m`` (m) along the guide; ``wait`` as
        for :meth:`set_angle`."""
        self._require_homed()
        limit = min(self.world.tool.needle_guide.max_depth_m,
                    self.context.safety.max_insertion_depth_m)
        if not 0.0 <= depth_m <= limit + 1e-9:
            raise NeedleError(f"insertion depth {depth_m * 1e3:.1f} mm outside "
                              f"0..{limit * 1e3:.1f} mm")
        angle, _ = self.world.needle_state()
        self._move(angle, min(depth_m, limit), wait)
        return self.state()

    def retract(self, *, wait: NeedleWait | None = None) -> NeedleState:
        """Pull the needle fully back; ``wait`` as for :meth:`set_angle`."""
        self._require_connected()
        angle, depth = self.world.needle_state()
        if depth > 0:
            self._move(angle, 0.0, wait)
        return self.state()

    def stop(self) -> None:
        """Moves are blocking, so nothing is moving between calls; safe at any time."""

    # --- helpers -------------------------------------------------------------------------
    def _require_homed(self) -> None:
        self._require_connected()
        if not self._homed:
            raise NeedleError("the needle guide must be homed first")

    def _move(self, angle_rad: float, depth_m: float, wait: NeedleWait | None) -> None:
        world = self.world
        a0, d0 = world.needle_state()
        cfg = self.config
        duration = max(abs(angle_rad - a0) / cfg.angle_speed_rad_s,
                       abs(depth_m - d0) / cfg.insertion_speed_m_s)
        steps = max(1, math.ceil(duration / cfg.update_period_s))
        for k in range(1, steps + 1):
            s = k / steps
            world.set_needle(a0 + s * (angle_rad - a0), d0 + s * (depth_m - d0))
            if wait is None:
                world.advance(duration / steps)
            else:
                wait(duration / steps)


def make_needle_driver(config: SimNeedleConfig, context: BuildContext) -> SimNeedleDriver:
    """Factory of ``needle_driver: pybullet`` (needs ``context.world``)."""
    if context.world is None:
        world_from_context(context, "needle_driver.pybullet")  # raises the ConfigError
    return SimNeedleDriver(config, context)
