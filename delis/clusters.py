"""From per-point labels to one record per cluster: centroid, box, resampled network input.

:func:`build_segments` makes a :class:`~delis.io.segments.Segments` (the plain record of a scan's
clusters, defined in ``io/``), which mirrors the ``<out>/<frame>.npz``
that ``delis segment`` writes, so what a later stage reads is what this one made.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .geometry import fit_boxes
from .sample import SampleConfig, normalize, resample_indices

if TYPE_CHECKING:
    from .io.segments import Segments


def build_segments(points: np.ndarray, labels: np.ndarray, cfg: SampleConfig, seed: int = 0) -> Segments:
    """Cluster records from per-point labels.

    points: (N, >=3) the scan; labels: (N,) int32 with clusters 0..K-1 and -1 for none.
    Clusters too small to resample (``cfg.min_points``) are dropped and their points set to -1;
    the rest are renumbered 0..K'-1, keeping their order. The same seed gives the same
    resampled points, and a cluster's draw depends only on the seed and its own points (random
    sampling: :func:`cluster_keys`), not on the other clusters of the scan.
    """
    from .io.segments import Segments   # the record lives with its files; this stage only fills it

    rng = np.random.default_rng(seed)
    labels = np.asarray(labels, dtype=np.int32)
    k = int(labels.max()) + 1 if len(labels) and labels.max() >= 0 else 0
    valid = labels >= 0
    counts = np.bincount(labels[valid], minlength=k)
    keep = counts >= max(cfg.min_points, 1)
    new_id = np.full(max(k, 1), -1, dtype=np.int32)
    new_id[keep] = np.arange(int(keep.sum()), dtype=np.int32)
    labels = np.where(valid, new_id[np.maximum(labels, 0)], -1).astype(np.int32)
    K = int(keep.sum())
    counts = counts[keep]
    idx = np.flatnonzero(labels >= 0)
    q = np.asarray(points[idx, :3], dtype=np.float64)  # only the clustered points
    lv = labels[idx]
    # float64 even when no point is clustered (np.bincount of nothing is int64)
    cents = np.stack([np.bincount(lv, weights=q[:, d], minlength=K) for d in range(3)], 1).astype(np.float64)
    cents /= np.maximum(counts, 1)[:, None]
    boxes = fit_boxes(q, lv, K)
    raw = q[_resample_all(lv, counts, cfg, rng, q)].astype(np.float32).reshape(K, cfg.n_points, 3)
    return Segments(
        labels=labels,
        centroids=cents.astype(np.float32),
        n_points=counts.astype(np.int32),
        boxes=boxes.astype(np.float32).reshape(K, 7),
        raw_points=raw,
        points=normalize(raw) if K else np.zeros((0, cfg.n_points, 3), np.float32),
    )


def _resample_all(lv: np.ndarray, counts: np.ndarray, cfg: SampleConfig, rng: np.random.Generator,
                  q: np.ndarray) -> np.ndarray:
    """(K, P) indices into the clustered points: each cluster resampled as
    :func:`delis.sample.resample_indices` does, all clusters in one sort for random sampling."""
    K, P = len(counts), cfg.n_points
    if cfg.method == "fps" or K == 0:
        order = np.argsort(lv, kind="stable")
        first = np.r_[0, np.cumsum(counts)]
        out = np.empty((K, P), dtype=np.int64)
        for c in range(K):
            members = order[first[c]:first[c + 1]]
            out[c] = members[resample_indices(len(members), cfg, rng, q[members])]
        return out
    # a random key per point, sorted within each cluster: the first P are a draw without replacement
    # (np.lexsort((keys, lv)), compiled: a counting sort by cluster, then a small sort in each)
    from ._native import lexsort_groups

    seed = int(rng.integers(0, 2 ** 63))
    order = np.empty(len(lv), dtype=np.int64)
    lexsort_groups(np.ascontiguousarray(lv, dtype=np.int64), cluster_keys(lv, counts, seed), K, order)
    first = np.r_[0, np.cumsum(counts)[:-1]]
    j = np.arange(P)[None, :]
    n = counts[:, None]
    # below P: all, then duplicates drawn the same way (keys P.. of the cluster's stream)
    dup = (_stream(seed, np.repeat(counts, P), np.tile(np.arange(P, 2 * P), K)) >> np.uint64(11)).reshape(K, P)
    pos = np.where(j < n, j, dup.astype(np.int64) % n)
    return order[first[:, None] + pos]


_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser on uint64 arrays (wrapping arithmetic): a bijection that scatters
    nearby inputs over all 64 bits."""
    with np.errstate(over="ignore"):
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def _stream(seed: int, n: np.ndarray, i: np.ndarray) -> np.ndarray:
    """(M,) uint64: item i of the random stream of a cluster of n points under ``seed``."""
    with np.errstate(over="ignore"):
        base = _mix(np.uint64(seed) ^ _mix(n.astype(np.uint64) * _GOLDEN))
        return _mix(base + i.astype(np.uint64) * _GOLDEN)


def cluster_keys(lv: np.ndarray, counts: np.ndarray, seed: int) -> np.ndarray:
    """(N,) float64 random keys in [0, 1) of the clustered points (cluster ids lv, 0..K-1; counts
    (K,) its sizes): point r of a cluster of n points (r in point order) gets item r of the
    stream of (seed, n) (:func:`_stream`). So a cluster's draw depends on its own size and point
    order only: the same cluster in a scan with one more or one fewer other object is resampled
    to the same points, and named alike (one shared generator made every cluster after a change
    draw anew)."""
    lv = np.asarray(lv, dtype=np.int64)
    by = np.argsort(lv.astype(np.int16) if len(counts) < 2 ** 15 else lv, kind="stable")
    first = np.r_[0, np.cumsum(counts)[:-1]].astype(np.int64)
    rank = np.empty(len(lv), np.int64)
    rank[by] = np.arange(len(lv)) - first[lv[by]]
    return (_stream(seed, np.asarray(counts)[lv], rank) >> np.uint64(11)).astype(np.float64) * (2.0 ** -53)
