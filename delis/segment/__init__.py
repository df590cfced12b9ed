"""Segmentation: one function per method, one signature ``segment(points, cfg) -> labels``.

``points`` is (N, >=3) float (only x y z are used), ``labels`` (N,) int32 with one id per
cluster, 0..K-1, and -1 for points in no (kept) cluster. :func:`segment` dispatches on
``cfg.method`` and applies the size filters of :class:`SegmentConfig` to every method alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SegmentConfig:
    """Segmentation options.

    method: ``"radius"`` (KD-tree radius-neighbour graph: points closer than ``radius``
        share a cluster) or ``"hdbscan"``.
    radius: the radius graph's r, metres.
    backend: for ``"radius"``: ``"grid"`` (compiled grid union-find, fast) or ``"kdtree"``
        (scipy cKDTree.query_pairs + connected components, the reference). Same clusters.
    min_cluster_size, min_samples, cluster_selection_epsilon: passed to hdbscan
        (``min_samples=None`` means min_cluster_size, as in hdbscan).
    voxel: for ``"hdbscan"``: cluster one mean point per voxel of this size, metres (0 = every
        point); then min_cluster_size and min_samples count voxels.
    min_points, max_points: clusters outside this point count are dropped (labels -1).
    min_extent: clusters whose largest axis-aligned extent is smaller are dropped, metres.
    max_extent: clusters with a BEV extent (x or y) larger than this are dropped (buildings,
        walls, hedges), metres.
    max_height: clusters taller than this are dropped, metres.
    """

    method: str = "radius"
    radius: float = 0.35
    backend: str = "grid"
    min_cluster_size: int = 10
    min_samples: int | None = 3
    cluster_selection_epsilon: float = 0.3
    voxel: float = 0.2
    min_points: int = 10
    max_points: int = 20000
    min_extent: float = 0.2
    max_extent: float = 12.0
    max_height: float = 4.5


def segment(points: np.ndarray, cfg: SegmentConfig = SegmentConfig()) -> np.ndarray:
    """(N, >=3) points -> (N,) int32 labels, -1 = none; clusters numbered 0..K-1."""
    xyz = np.ascontiguousarray(points[:, :3], dtype=np.float64)
    if len(xyz) == 0:
        return np.zeros(0, dtype=np.int32)
    if cfg.method == "radius":
        from .radius_graph import radius_labels

        raw = radius_labels(xyz, cfg.radius, backend=cfg.backend)
    elif cfg.method == "hdbscan":
        from .hdbscan import hdbscan_labels

        raw = hdbscan_labels(xyz, cfg)
    else:
        raise ValueError(f"unknown segmentation method {cfg.method!r} (expected radius or hdbscan)")
    return filter_clusters(xyz, raw, cfg)


def filter_clusters(xyz: np.ndarray, labels: np.ndarray, cfg: SegmentConfig) -> np.ndarray:
    """Drop clusters outside the point-count and extent bounds; renumber the rest 0..K-1."""
    valid = labels >= 0
    if not valid.any():
        return np.full(len(labels), -1, dtype=np.int32)
    inv = labels[valid]
    counts = np.bincount(inv)
    if not counts.all():  # ids with gaps (hdbscan's are 0..k-1 too, but be safe): renumber
        _, inv = np.unique(inv, return_inverse=True)
        counts = np.bincount(inv)
    k = len(counts)
    order = np.argsort(inv.astype(np.int16) if k < 2 ** 15 else inv, kind="stable")
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    pts = xyz[valid][order]
    lo = np.minimum.reduceat(pts, starts, axis=0)
    hi = np.maximum.reduceat(pts, starts, axis=0)
    ext = hi - lo
    keep = ((counts >= cfg.min_points) & (counts <= cfg.max_points) & (ext.max(1) >= cfg.min_extent)
            & (ext[:, :2].max(1) <= cfg.max_extent) & (ext[:, 2] <= cfg.max_height))
    new_id = np.full(k, -1, dtype=np.int32)
    new_id[keep] = np.arange(int(keep.sum()), dtype=np.int32)
    out = np.full(len(labels), -1, dtype=np.int32)
    out[valid] = new_id[inv]
    return out
