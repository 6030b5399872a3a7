"""Entry point: declares the ``blobs`` detector to autobiopsy."""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec
from autobiopsy_blobs.detector import BlobConfig, BlobDetector


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """The components of this package."""
    return [ComponentSpec(kind="detector", name="blobs", config=BlobConfig,
                          factory=BlobDetector, summary="contour-based bright-blob detector")]
