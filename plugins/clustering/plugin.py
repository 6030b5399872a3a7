"""Registers this package's components with autobiopsy (entry point ``autobiopsy.plugins``)."""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec
from autobiopsy.plugins.clustering.dbscan import DbscanClusterer, DbscanConfig
from autobiopsy.plugins.clustering.hdbscan import HdbscanClusterer, HdbscanConfig


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """This package's components: the ``dbscan`` (paper) and ``hdbscan`` clusterers."""
    return [
        ComponentSpec(kind="clusterer", name="dbscan", config=DbscanConfig,
                      factory=DbscanClusterer,
                      summary="DBSCAN (eps in mm, min samples) on voxel-averaged points"),
        ComponentSpec(kind="clusterer", name="hdbscan", config=HdbscanConfig,
                      factory=HdbscanClusterer,
                      summary="scikit-learn HDBSCAN on voxel-averaged points"),
    ]
