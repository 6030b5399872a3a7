"""Entry point: declares the ``blobs`` detector to autobiopsy.

The config and the factory are named by ``"module:attr"`` reference: autobiopsy imports
:mod:`autobiopsy_blobs.config` (pydantic only) to validate a profile and
:mod:`autobiopsy_blobs.detector` (OpenCV) only when a run builds the detector.
"""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """The components of this package."""
    return [ComponentSpec(kind="detector", name="blobs",
                          config="autobiopsy_blobs.config:BlobConfig",
                          factory="autobiopsy_blobs.detector:BlobDetector",
                          summary="contour-based bright-blob detector")]
