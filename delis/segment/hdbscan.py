"""HDBSCAN segmentation (the DELIS thesis's method), through the hdbscan library."""

from __future__ import annotations

import numpy as np


def hdbscan_labels(xyz: np.ndarray, cfg) -> np.ndarray:
    """(N, 3) -> (N,) int64 labels, -1 = noise. Uses cfg.min_cluster_size, min_samples,
    cluster_selection_epsilon (see :class:`delis.segment.SegmentConfig`)."""
    import hdbscan

    if len(xyz) < max(cfg.min_cluster_size, 2):
        return np.full(len(xyz), -1, dtype=np.int64)
    clusterer = hdbscan.HDBSCAN(min_cluster_size=cfg.min_cluster_size, min_samples=cfg.min_samples,
                                cluster_selection_epsilon=float(cfg.cluster_selection_epsilon),
                                algorithm="boruvka_kdtree", core_dist_n_jobs=1)
    return clusterer.fit_predict(xyz).astype(np.int64)
