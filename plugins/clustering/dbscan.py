"""``dbscan``: the paper's clusterer (Section II-D), scikit-learn's DBSCAN with ε and γ.

Points are voxel-averaged first (:class:`~.common.VoxelConfig`); each voxel is weighted by the
raw points it stands for (``sample_weight``), so ``min_samples`` γ keeps counting raw target
points as in the paper. When the point bound forces voxels coarser than ε allows to connect
(edge > ε / 1.5), ε is raised to 1.5 voxel edges so neighbouring voxels stay neighbours. A
lesion's membership strength is 1 for core points and 0.5 for border points.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from sklearn.cluster import DBSCAN

from autobiopsy.clustering import Downsampled
from autobiopsy.plugins.clustering.common import VoxelClusterer
from autobiopsy.plugins.clustering.config import DbscanConfig


class DbscanClusterer(VoxelClusterer):
    """DBSCAN on voxel-averaged target points."""

    config: DbscanConfig

    def _label(self, ds: Downsampled) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        cfg = self.config
        eps = max(cfg.eps_mm / 1000.0, 1.5 * ds.voxel_m)
        model = DBSCAN(eps=eps, min_samples=cfg.min_samples)
        labels = model.fit_predict(ds.points,
                                   sample_weight=ds.weights if cfg.weighted else None)
        probs = np.full(len(ds), 0.5)
        probs[model.core_sample_indices_] = 1.0
        probs[labels < 0] = 0.0
        return labels.astype(np.int64), probs
