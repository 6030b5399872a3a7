"""``ultrasound: pybullet-plus``: the simulated probe as the emulated lab's PLUS server streams
it — the like-for-like twin of ``ultrasound: plus-igtl`` on ``world: emulated-lab``.

The emulated PLUS server (:class:`~autobiopsy.hardware.emulated_lab.probe.LabProbeFrames`)
draws each frame's electronic noise from ``(seed, simulated time step)``, so a frame shows
the world's instant and not how many frames came before it; ``ultrasound: pybullet`` draws
it from one stream, frame after frame. This probe renders as ``ultrasound: pybullet``
(:class:`~autobiopsy.hardware.sim.ultrasound.SimUltrasound`, the same scatterer field) with
the noise drawn as the PLUS emulator draws it, and reports no skin contact (PLUS does not:
the engine infers it from the arm's force, as on the emulated lab).
"""

from __future__ import annotations

import numpy as np

from autobiopsy.context import BuildContext
from autobiopsy.hardware.sim.ultrasound import SimUltrasound, SimUltrasoundConfig
from autobiopsy.hardware.sim.world import world_from_context
from autobiopsy.model import UltrasoundFrame

__all__ = ["PlusTwinUltrasound", "instant_noise_rng", "make_ultrasound"]


def instant_noise_rng(seed: int, step: int) -> np.random.Generator:
    """The noise generator of the frame at simulated time step ``step`` (as the emulated
    PLUS server seeds it)."""
    return np.random.default_rng(np.random.SeedSequence([seed & 0xFFFFFFFF,
                                                         step & 0xFFFFFFFF, 13]))


class PlusTwinUltrasound(SimUltrasound):
    """The simulated probe with per-instant noise and no contact flag (module docstring)."""

    def frame(self) -> UltrasoundFrame:
        """The frame at the world's current instant (probe_pose None: the engine stamps it;
        ``in_contact`` None)."""
        self._require_connected()
        sim, world = self.simulator, self.world
        sim._rng = instant_noise_rng(sim.seed, round(world.time_s / world.dt))
        frame = super().frame()
        return frame.model_copy(update={"in_contact": None})


def make_ultrasound(config: SimUltrasoundConfig, context: BuildContext) -> PlusTwinUltrasound:
    """Factory of ``ultrasound: pybullet-plus`` (needs ``context.world``)."""
    if context.world is None:
        world_from_context(context, "ultrasound.pybullet-plus")  # raises the ConfigError
    return PlusTwinUltrasound(config, context)
