"""Registers the registration-package components (entry point ``autobiopsy.plugins``)."""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """The ``color-markers`` keypoint detector and the ``atir`` registration."""
    from autobiopsy.plugins.registration.atir import AtirConfig, AtirRegistration
    from autobiopsy.plugins.registration.keypoints import ColorMarkerConfig, ColorMarkerDetector

    return [
        ComponentSpec(kind="keypoints", name="color-markers", config=ColorMarkerConfig,
                      factory=ColorMarkerDetector,
                      summary="coloured landmark markers by HSV threshold, deprojected to B"),
        ComponentSpec(kind="registration", name="atir", config=AtirConfig,
                      factory=AtirRegistration,
                      summary="ATIR: keypoint similarity + point-to-plane ICP, organ hull ROI"),
    ]
