"""Parameters of the ``blobs`` detector, in a module of their own: ``autobiopsy validate`` and
``autobiopsy plugins`` import this module and not :mod:`autobiopsy_blobs.detector` (OpenCV)."""

from __future__ import annotations

from pydantic import Field

from autobiopsy.model import Config


class BlobConfig(Config):
    """Parameters of the ``blobs`` detector.

    Attributes:
        blur_px: Gaussian kernel size (odd, pixels).
        percentile: intensity percentile used as the threshold I0.
        min_radius_px, max_radius_px: accepted equivalent-circle radii, pixels.
        min_circularity: 4π·area/perimeter², 1 for a perfect circle.
    """

    blur_px: int = Field(default=9, ge=1)
    percentile: float = Field(default=97.0, gt=0, lt=100)
    min_radius_px: float = Field(default=10.0, gt=0)
    max_radius_px: float = Field(default=60.0, gt=0)
    min_circularity: float = Field(default=0.6, ge=0, le=1)
