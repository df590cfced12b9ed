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

    method: ``"adaptive"`` (default: a radius graph whose neighbourhood is an ellipsoid, taller
        than wide, that grows with range; :mod:`delis.segment.adaptive`), ``"radius"`` (the
        thesis's radius-neighbour graph: points closer than ``radius`` share a cluster) or
        ``"hdbscan"``.
    radius: the radius graph's r, metres.
    backend: for ``"radius"`` and ``"adaptive"``: ``"grid"`` (compiled grid union-find, fast) or
        ``"kdtree"`` (scipy cKDTree pairs + connected components, the reference). Same clusters.
    adaptive_radius: for ``"adaptive"``: horizontal reach near the sensor, metres.
    adaptive_z_radius: for ``"adaptive"``: vertical reach near the sensor, metres.
    adaptive_reach_range: for ``"adaptive"``: beyond this BEV range both reaches grow in
        proportion to range, metres.
    adaptive_max_scale: for ``"adaptive"``: the reaches grow at most this many times.
    adaptive_absorb_points, adaptive_absorb_reach: for ``"adaptive"``: a cluster of fewer than
        ``absorb_points`` points joins its nearest cluster when that lies within
        ``absorb_reach`` times the reach (0 = off); see :func:`delis.segment.adaptive.absorb_fragments`.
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

    method: str = "adaptive"
    radius: float = 0.35
    backend: str = "grid"
    adaptive_radius: float = 0.3
    adaptive_z_radius: float = 0.35
    adaptive_reach_range: float = 10.0
    adaptive_max_scale: float = 3.0
    adaptive_absorb_points: int = 10
    adaptive_absorb_reach: float = 2.5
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
    return filter_clusters(xyz, segment_unfiltered(xyz, cfg), cfg)


def segment_unfiltered(xyz: np.ndarray, cfg: SegmentConfig = SegmentConfig()) -> np.ndarray:
    """(N, 3) float64 -> (N,) int64 cluster id per point (-1 = noise) before the size filters."""
    if len(xyz) == 0:
        return np.zeros(0, dtype=np.int64)
    if cfg.method == "radius":
        from .radius_graph import radius_labels

        raw = radius_labels(xyz, cfg.radius, backend=cfg.backend)
    elif cfg.method == "adaptive":
        from .adaptive import adaptive_labels

        from .adaptive import absorb_fragments

        geo = (cfg.adaptive_radius, cfg.adaptive_z_radius, cfg.adaptive_reach_range, cfg.adaptive_max_scale)
        raw = adaptive_labels(xyz, *geo, backend=cfg.backend)
        raw = absorb_fragments(xyz, raw, *geo, cfg.adaptive_absorb_points, cfg.adaptive_absorb_reach)
    elif cfg.method == "hdbscan":
        from .hdbscan import hdbscan_labels

        raw = hdbscan_labels(xyz, cfg)
    else:
        raise ValueError(f"unknown segmentation method {cfg.method!r} (expected adaptive, radius or hdbscan)")
    return raw


def filter_clusters(xyz: np.ndarray, labels: np.ndarray, cfg: SegmentConfig) -> np.ndarray:
    """Drop clusters outside the point-count and extent bounds; renumber the rest 0..K-1.

    Ids with gaps are first renumbered in order (as ``np.unique`` would). Counts and bounds come
    from one compiled pass (``delis._native.cluster_bounds``)."""
    from .._native import cluster_bounds

    valid = labels >= 0
    if not valid.any():
        return np.full(len(labels), -1, dtype=np.int32)
    lab = np.ascontiguousarray(labels, dtype=np.int64)
    k = int(lab.max()) + 1
    counts, lo, hi = np.empty(k, np.int64), np.empty((k, 3)), np.empty((k, 3))
    cluster_bounds(np.ascontiguousarray(xyz[:, :3], dtype=np.float64), lab, counts, lo, hi)
    if not counts.all():  # ids with gaps (hdbscan's are 0..k-1 too, but be safe): renumber
        present = counts > 0
        lab = np.where(valid, (np.cumsum(present) - 1)[np.maximum(lab, 0)], -1)
        counts, lo, hi = counts[present], lo[present], hi[present]
        k = len(counts)
    ext = hi - lo
    keep = ((counts >= cfg.min_points) & (counts <= cfg.max_points) & (ext.max(1) >= cfg.min_extent)
            & (ext[:, :2].max(1) <= cfg.max_extent) & (ext[:, 2] <= cfg.max_height))
    new_id = np.full(k, -1, dtype=np.int32)
    new_id[keep] = np.arange(int(keep.sum()), dtype=np.int32)
    out = np.full(len(labels), -1, dtype=np.int32)
    out[valid] = new_id[lab[valid]]
    return out
