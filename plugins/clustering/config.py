"""Parameters of this package's clusterers, in a module of their own: ``autobiopsy validate``
imports these without scikit-learn."""

from __future__ import annotations

from pydantic import Field

from autobiopsy.plugins.clustering.common import VoxelConfig


class DbscanConfig(VoxelConfig):
    """Parameters of ``dbscan``.

    Attributes:
        eps_mm: ε, the neighbourhood radius, millimetres. A swept scan images a lesion in
            slices one frame spacing apart, so ε must exceed that spacing (and stay below
            the gap between lesions).
        min_samples: γ, the (weighted) number of points within ε that makes a core point.
        weighted: weight each voxel by the raw points it stands for (False: count voxels).
        voxel_mm: as in :class:`~.common.VoxelConfig`; 2 mm here (ε/3): the work per point
            grows with the number of voxels within ε, and the weighted centroids do not
            depend on the voxel size.
    """

    voxel_mm: float = Field(
        default=2.0, ge=0.0, le=10.0,
        description="voxel edge, mm (0: none). At most 10 mm, half the largest (20 mm) target: "
                    "a coarser grid averages a lesion's points with its surroundings.")

    eps_mm: float = Field(
        default=6.0, gt=0.0, le=50.0,
        description="ε, the neighbourhood radius, mm. At most 50 mm, half the 100 mm agar block "
                    "and 2.5× the largest target: a wider ε joins separate lesions into one.")
    min_samples: int = Field(default=20, ge=1)
    weighted: bool = True


class HdbscanConfig(VoxelConfig):
    """Parameters of ``hdbscan``.

    Attributes:
        min_cluster_size: smallest cluster, in clustered (voxel) points.
        min_samples: neighbours that make a core point (None: ``min_cluster_size``).
        merge_mm: clusters whose nearest points are closer than this are merged, millimetres
            (at least the spacing between scan frames; below the gap between lesions).
        allow_single_cluster: allow the whole set to be one cluster (a scan with one lesion).
        min_probability: cluster members with a lower membership strength become noise.
    """

    min_cluster_size: int = Field(default=15, ge=2)
    min_samples: int | None = Field(default=None, ge=1)
    merge_mm: float = Field(
        default=6.0, ge=0.0, le=50.0,
        description="clusters closer than this are merged, mm. At most 50 mm, half the 100 mm "
                    "agar block: a wider merge distance joins separate lesions into one.")
    allow_single_cluster: bool = True
    min_probability: float = Field(default=0.2, ge=0.0, le=1.0)
