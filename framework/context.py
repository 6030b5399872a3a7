"""What a component receives besides its own parameters: the run's seed, a shared simulated
world (for simulated devices only), the safety limits and a logger."""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from autobiopsy.model import Box


class SafetyLimits(BaseModel):
    """Limits every controller and the engine enforce.

    Attributes:
        force_limit_n: contact force above which the arm stops (paper: 12).
        workspace: probe positions outside this box (base frame, metres) are skipped.
        max_insertion_depth_m: deepest insertion allowed (guide: 0.1 m).
    """

    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True)

    force_limit_n: float = Field(default=12.0, gt=0)
    workspace: Box | None = None
    max_insertion_depth_m: float = Field(default=0.100, gt=0, le=0.1)


@dataclass
class BuildContext:
    """Passed to every component factory.

    Attributes:
        seed: the run's seed; use :meth:`rng` for random streams, never global state.
        slot: the profile slot the component fills (``detector``, ``arm``, ...).
        world: the shared simulated world, or None on real hardware. Perception stages must
            not read ground truth from it; only evaluators may.
        safety: the profile's safety limits.
        log: logger for this component.
    """

    seed: int = 0
    slot: str = ""
    world: Any = None
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    log: logging.Logger = field(default_factory=lambda: logging.getLogger("autobiopsy"))

    def rng(self, stream: str = "") -> np.random.Generator:
        """Independent, reproducible generator for ``(seed, slot, stream)``."""
        digest = hashlib.sha256(f"{self.slot}/{stream}".encode()).digest()
        words = [int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4)]
        return np.random.default_rng(np.random.SeedSequence([self.seed & 0xFFFFFFFF, *words]))

    def for_slot(self, slot: str) -> BuildContext:
        """A copy of this context for another slot."""
        return BuildContext(seed=self.seed, slot=slot, world=self.world, safety=self.safety,
                            log=logging.getLogger(f"autobiopsy.{slot}"))
