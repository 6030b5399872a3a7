"""Registers this package's components with autobiopsy (entry point ``autobiopsy.plugins``).

Configs and factories are named by reference (``"module:attr"``): listing or validating
imports only :mod:`~autobiopsy.plugins.detection.config`, never OpenCV.
"""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec

_PKG = "autobiopsy.plugins.detection"


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """This package's components: the ``cht-cir`` detector and its ``hough`` baseline."""
    return [
        ComponentSpec(kind="detector", name="cht-cir", config=f"{_PKG}.config:ChtCirConfig",
                      factory=f"{_PKG}.cht_cir:ChtCirDetector",
                      summary="Circle Hough Transform + circular-intensity rejection (paper)"),
        ComponentSpec(kind="detector", name="hough", config=f"{_PKG}.config:HoughConfig",
                      factory=f"{_PKG}.hough:HoughDetector",
                      summary="Circle Hough Transform alone (baseline for cht-cir)"),
    ]
