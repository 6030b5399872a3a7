"""Registers the registration-package components (entry point ``autobiopsy.plugins``).

Configs and factories are named by reference (``"module:attr"``): listing or validating
imports only :mod:`~autobiopsy.plugins.registration.config`, never Open3D or OpenCV.
"""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec

_PKG = "autobiopsy.plugins.registration"


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """The ``color-markers`` keypoint detector and the ``atir`` registration."""
    return [
        ComponentSpec(kind="keypoints", name="color-markers",
                      config=f"{_PKG}.config:ColorMarkerConfig",
                      factory=f"{_PKG}.keypoints:ColorMarkerDetector",
                      summary="coloured landmark markers by HSV threshold, deprojected to B"),
        ComponentSpec(kind="registration", name="atir", config=f"{_PKG}.config:AtirConfig",
                      factory=f"{_PKG}.atir:AtirRegistration",
                      summary="ATIR: keypoint similarity + point-to-plane ICP, organ hull ROI"),
    ]
