"""A module only :mod:`tests.test_component_refs` imports, through lazy references (so that
the test can see it is not imported before first use)."""

from __future__ import annotations

from autobiopsy.model import Config
from autobiopsy.model.perception import Detection, UltrasoundFrame
from autobiopsy.stages import LesionDetector


class LazyConfig(Config):
    """``threshold``: unused (dimensionless)."""

    threshold: float = 0.5


class LazyDetector(LesionDetector):
    """Finds nothing."""

    def detect(self, frame: UltrasoundFrame) -> list[Detection]:
        """No detections."""
        return []
