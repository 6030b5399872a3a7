"""Registers this package's components with autobiopsy (entry point ``autobiopsy.plugins``).

Configs and factories are named by reference (``"module:attr"``): listing or validating
imports only :mod:`~autobiopsy.plugins.clustering.config`, never scikit-learn.
"""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec

_PKG = "autobiopsy.plugins.clustering"


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """This package's components: the ``dbscan`` (paper) and ``hdbscan`` clusterers."""
    return [
        ComponentSpec(kind="clusterer", name="dbscan", config=f"{_PKG}.config:DbscanConfig",
                      factory=f"{_PKG}.dbscan:DbscanClusterer",
                      summary="DBSCAN (eps in mm, min samples) on voxel-averaged points"),
        ComponentSpec(kind="clusterer", name="hdbscan", config=f"{_PKG}.config:HdbscanConfig",
                      factory=f"{_PKG}.hdbscan:HdbscanClusterer",
                      summary="scikit-learn HDBSCAN on voxel-averaged points"),
    ]
