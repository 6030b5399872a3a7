"""``hdbscan``: scikit-learn's HDBSCAN, a density clusterer without a global ε.

Works on the same voxel-averaged points as ``dbscan`` (HDBSCAN takes no sample weights, so
``min_cluster_size`` counts voxels). Membership strength is HDBSCAN's ``probabilities_``;
HDBSCAN attaches sparse outliers near a cluster to it with a low strength, so points below
``min_probability`` are reported as noise (they would otherwise stretch the lesion's extent).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from pydantic import Field
from sklearn.cluster import HDBSCAN

from autobiopsy.lesions import Downsampled
from autobiopsy.plugins.clustering.common import VoxelClusterer, VoxelConfig


class HdbscanConfig(VoxelConfig):
    """Parameters of ``hdbscan``.

    Attributes:
        min_cluster_size: smallest cluster, in clustered (voxel) points.
        min_samples: neighbours that make a core point (None: ``min_cluster_size``).
        cluster_selection_epsilon_mm: clusters closer than this are merged, millimetres.
        allow_single_cluster: allow the whole set to be one cluster (a scan with one lesion).
        min_probability: cluster members with a lower membership strength become noise.
    """

    min_cluster_size: int = Field(default=15, ge=2)
    min_samples: int | None = Field(default=None, ge=1)
    cluster_selection_epsilon_mm: float = Field(default=0.0, ge=0.0)
    allow_single_cluster: bool = True
    min_probability: float = Field(default=0.2, ge=0.0, le=1.0)


class HdbscanClusterer(VoxelClusterer):
    """HDBSCAN on voxel-averaged target points."""

    config: HdbscanConfig

    def _label(self, ds: Downsampled) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        cfg = self.config
        n = len(ds)
        if n < max(cfg.min_cluster_size, cfg.min_samples or 0, 2):
            return np.full(n, -1, dtype=np.int64), np.zeros(n)
        model = HDBSCAN(min_cluster_size=cfg.min_cluster_size, min_samples=cfg.min_samples,
                        cluster_selection_epsilon=cfg.cluster_selection_epsilon_mm / 1000.0,
                        allow_single_cluster=cfg.allow_single_cluster, copy=True)
        labels = model.fit_predict(ds.points).astype(np.int64)
        probs = np.asarray(model.probabilities_, dtype=np.float64)
        weak = probs < cfg.min_probability
        labels[weak] = -1
        probs[weak] = 0.0
        return labels, probs
