"""An example third-party autobiopsy plugin: a contour-based lesion detector."""
