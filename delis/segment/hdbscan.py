"""HDBSCAN segmentation (the DELIS thesis's method), through the hdbscan library.

HDBSCAN's cost grows faster than linearly with the number of points, and a LiDAR scan
samples near surfaces far more densely than far ones. With ``voxel > 0`` the points are first
reduced to one mean point per occupied voxel, HDBSCAN clusters those, and every point takes its
voxel's label. Cluster sizes (``min_cluster_size``, ``min_samples``) then count voxels.
"""

from __future__ import annotations

import numpy as np


def voxel_reduce(xyz: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) -> (mean point per occupied voxel (V, 3), voxel index per point (N,))."""
    cells = np.floor((xyz - xyz.min(0)) / size).astype(np.int64)
    dims = cells.max(0) + 1
    key = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    _, inv = np.unique(key, return_inverse=True)
    counts = np.bincount(inv)
    means = np.stack([np.bincount(inv, weights=xyz[:, d]) for d in range(3)], 1) / counts[:, None]
    return means, inv


def hdbscan_labels(xyz: np.ndarray, cfg) -> np.ndarray:
    """(N, 3) -> (N,) int64 labels, -1 = noise. Uses cfg.min_cluster_size, min_samples,
    cluster_selection_epsilon and voxel (see :class:`delis.segment.SegmentConfig`)."""
    import hdbscan

    pts, inv = (voxel_reduce(xyz, cfg.voxel) if cfg.voxel > 0 else (xyz, None))
    if len(pts) < max(cfg.min_cluster_size, 2):
        return np.full(len(xyz), -1, dtype=np.int64)
    clusterer = hdbscan.HDBSCAN(min_cluster_size=cfg.min_cluster_size, min_samples=cfg.min_samples,
                                cluster_selection_epsilon=float(cfg.cluster_selection_epsilon),
                                algorithm="boruvka_kdtree", core_dist_n_jobs=1)
    lab = clusterer.fit_predict(pts).astype(np.int64)
    return lab if inv is None else lab[inv]
