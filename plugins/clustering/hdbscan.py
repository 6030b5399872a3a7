"""``hdbscan``: scikit-learn's HDBSCAN, a density clusterer without a global ε.

Works on the same voxel-averaged points as ``dbscan`` (HDBSCAN takes no sample weights, so
``min_cluster_size`` counts voxels). Membership strength is HDBSCAN's ``probabilities_``;
HDBSCAN attaches sparse outliers near a cluster to it with a low strength, so points below
``min_probability`` are reported as noise (they would otherwise stretch the lesion's extent).

A swept scan images each lesion in slices one frame spacing apart, and HDBSCAN tends to return
each slice as a cluster of its own; clusters whose nearest points are within ``merge_mm`` are
therefore merged afterwards (:func:`autobiopsy.clustering.merge_close_clusters`). (scikit-learn
1.9's own ``cluster_selection_epsilon`` fails with numpy 2.4 — "only 0-dimensional arrays can be
converted to Python scalars" — so it is not used.)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from sklearn.cluster import HDBSCAN

from autobiopsy.clustering import Downsampled, merge_close_clusters
from autobiopsy.plugins.clustering.common import VoxelClusterer
from autobiopsy.plugins.clustering.config import HdbscanConfig


class HdbscanClusterer(VoxelClusterer):
    """HDBSCAN on voxel-averaged target points."""

    config: HdbscanConfig

    def _label(self, ds: Downsampled) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        cfg = self.config
        n = len(ds)
        if n < max(cfg.min_cluster_size, cfg.min_samples or 0, 2):
            return np.full(n, -1, dtype=np.int64), np.zeros(n)
        model = HDBSCAN(min_cluster_size=cfg.min_cluster_size, min_samples=cfg.min_samples,
                        allow_single_cluster=cfg.allow_single_cluster, copy=True)
        labels = model.fit_predict(ds.points).astype(np.int64)
        probs = np.asarray(model.probabilities_, dtype=np.float64)
        weak = probs < cfg.min_probability
        labels[weak] = -1
        probs[weak] = 0.0
        return merge_close_clusters(ds.points, labels, cfg.merge_mm / 1000.0), probs
