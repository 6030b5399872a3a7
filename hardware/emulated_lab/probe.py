"""The emulated lab's probe behind a PLUS-like OpenIGTLink server: frames of the simulated
probe, rendered when the lab's world stands still.

The lab runs on a virtual clock (:mod:`~autobiopsy.hardware.emulated_lab.lab`): time passes only
while a device is used, so while the engine waits for a frame the world is frozen and every
frame PLUS would stream in that wall-clock time shows the same instant. :class:`LabProbeFrames`
is the :class:`~autobiopsy.hardware.igtl.emulator.IgtlImageServer`'s image source:

- the world's state is keyed by its simulated time and the guide's (angle, depth);
- a state is rendered once it has stayed unchanged for ``still_s`` of wall time (a world that
  is moving — set-points arriving — is not rendered and nothing is sent: no frame of the
  instant the engine will ask about exists yet). The stream ticks fast (the server's
  ``rate_hz``) so that a still world is noticed soon; ``still_s`` is long against the pauses
  between an engine's set-points, so an instant in the middle of a motion is almost never
  rendered (if it were, its frame would still be what the probe saw at that instant);
- a state already rendered is sent again unchanged every ``resend_s`` (the same instant
  gives the same image), as PLUS goes on streaming;
- the frame's electronic noise is drawn from ``(seed, simulated time step)``, so a frame
  depends on the world's instant and not on how many other instants the stream happened to
  render: the emulated run is reproducible.

The header timestamp is the world's simulated time (s), as the simulated probe stamps it.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from autobiopsy.context import BuildContext
from autobiopsy.hardware.sim.ultrasound import SimUltrasound, SimUltrasoundConfig
from autobiopsy.hardware.sim.world import SimWorld

__all__ = ["LabProbeFrames"]


class LabProbeFrames:
    """Image source of the emulated PLUS server (see the module docstring).

    Args:
        world: the simulated rig; lock: held while reading and rendering the world (the
            lab's lock: the emulators' threads step it).
        settings: the simulated scanner's parameters (image size, spacing, imaging).
        still_s: wall time a state must stay unchanged before it is rendered, s.
        resend_s: wall time between two sends of the same rendered state, s.
        clock: wall clock, s (``time.monotonic``).

    Attributes:
        renders: frames rendered so far; sent: frames handed to the server.
    """

    def __init__(self, world: SimWorld, lock: Any = None,
                 settings: SimUltrasoundConfig | None = None, still_s: float = 0.15,
                 resend_s: float = 0.25,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if still_s < 0 or resend_s < 0:
            raise ValueError(f"still_s and resend_s must be >= 0, got {still_s}, {resend_s}")
        self.world = world
        self.settings = settings if settings is not None else SimUltrasoundConfig()
        self.lock = lock if lock is not None else contextlib.nullcontext()
        self.still_s = float(still_s)
        self.resend_s = float(resend_s)
        self.clock = clock
        # the same scatterer field as ``ultrasound: pybullet`` on this world (one seed drawn
        # from the world's "ultrasound" stream when it connects)
        self.probe = SimUltrasound(self.settings,
                                   BuildContext(slot="ultrasound", world=world))
        self.probe.connect()
        self._seen: tuple[Any, ...] | None = None
        self._seen_since = 0.0
        self._rendered: tuple[tuple[Any, ...], np.ndarray] | None = None
        self._last_sent = -np.inf
        self._guard = threading.Lock()
        self.renders = 0
        self.sent = 0

    @property
    def spacing_mm(self) -> tuple[float, float]:
        """Pixel size (lateral, axial), mm."""
        return (float(self.settings.spacing_mm[0]), float(self.settings.spacing_mm[1]))

    @property
    def origin_px(self) -> tuple[float, float]:
        """The pixel at the probe frame's origin (centre of the top row), pixels."""
        return (self.settings.shape_px[1] / 2.0, 0.0)

    def _key(self) -> tuple[Any, ...]:
        w = self.world
        return (round(w.time_s / w.dt), *w.needle_state())

    def timestamp_s(self) -> float:
        """The world's simulated time, s (the IMAGE header's timestamp)."""
        return float(self.world.time_s)

    def __call__(self) -> np.ndarray | None:
        """The frame to send this tick, or None (the world is moving, not still long enough,
        or its frame was sent less than ``resend_s`` ago)."""
        with self._guard, self.lock:
            now = self.clock()
            key = self._key()
            if self._rendered is not None and self._rendered[0] == key:
                if now - self._last_sent < self.resend_s:
                    return None
                image = self._rendered[1]
            elif key != self._seen:
                self._seen, self._seen_since = key, now
                return None
            elif now - self._seen_since < self.still_s:
                return None
            else:
                image = self._render(key)
                self._rendered = (key, image)
            self._last_sent = now
            self.sent += 1
            return image

    def _render(self, key: tuple[Any, ...]) -> np.ndarray:
        sim = self.probe.simulator
        # The noise offsets of this frame from (seed, step): the image depends on the instant
        # only. (BModeSimulator draws them from its ``_rng``, one call per render.)
        sim._rng = np.random.default_rng(np.random.SeedSequence([sim.seed & 0xFFFFFFFF,
                                                                 int(key[0]) & 0xFFFFFFFF, 13]))
        self.renders += 1
        return np.asarray(self.probe.frame().image)

    def close(self) -> None:
        """Disconnect the simulated probe."""
        self.probe.close()
