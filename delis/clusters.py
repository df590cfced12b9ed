"""From per-point labels to one record per cluster: centroid, box, resampled network input.

:func:`build_segments` makes a :class:`~delis.io.segments.Segments` (the plain record of a scan's
clusters, defined in ``io/``), which mirrors the ``<out>/<frame>.npz``
that ``delis segment`` writes, so what a later stage reads is what this one made.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .geometry import fit_boxes, float32_rows, xyz_rows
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
    if keep.all() and (not len(labels) or labels.min() >= -1):
        labels = labels.copy()  # the segmenter's filter kept none too small: nothing to renumber
    else:
        new_id = np.full(max(k, 1), -1, dtype=np.int32)
        new_id[keep] = np.arange(int(keep.sum()), dtype=np.int32)
        labels = np.where(valid, new_id[np.maximum(labels, 0)], -1).astype(np.int32)
    K = int(keep.sum())
    counts = counts[keep]
    q, lv = _clustered(points, labels)
    # the means as np.bincount(lv, weights=q[:, d], minlength=K) / max(counts, 1) sum them, in one
    # compiled pass (delis.native.reference.cluster_means)
    from ._native import cluster_means

    cents = np.empty((K, 3))
    cluster_means(np.ascontiguousarray(q), lv, np.ascontiguousarray(counts, dtype=np.int64), cents)
    boxes = fit_boxes(q, lv, K)
    raw = np.take(q, _resample_all(lv, counts, cfg, rng, q), axis=0).astype(np.float32).reshape(K, cfg.n_points, 3)
    return Segments(
        labels=labels,
        centroids=cents.astype(np.float32),
        n_points=counts.astype(np.int32),
        boxes=boxes.astype(np.float32).reshape(K, 7),
        raw_points=raw,
        points=normalize(raw) if K else np.zeros((0, cfg.n_points, 3), np.float32),
    )


def _clustered(points: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The clustered points (labels (N,) int32 >= 0): their x y z (M, 3) float64 and labels (M,)
    int64, in point order. One compiled pass for float32 points (``delis._native.cluster_rows``);
    :func:`_clustered_numpy` is its definition."""
    p = np.asarray(points)
    if float32_rows(p):
        from ._native import cluster_rows

        q, lv = np.empty((len(p), 3)), np.empty(len(p), np.int64)
        m = cluster_rows(p, labels, q, lv)
        return q[:m], lv[:m]
    return _clustered_numpy(p, labels)


def _clustered_numpy(points: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_clustered` in numpy."""
    idx = np.flatnonzero(labels >= 0)
    return xyz_rows(points, idx, np.float64), labels[idx].astype(np.int64)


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
    # (only each cluster's first P in key order are read: the kernel sorts no more of it)
    lexsort_groups(np.ascontiguousarray(lv, dtype=np.int64), cluster_keys(lv, counts, seed), K, order, P)
    first = np.r_[0, np.cumsum(counts)[:-1]]
    j = np.arange(P)[None, :]
    n = counts[:, None]
    # below P: all, then duplicates drawn the same way (keys P.. of the cluster's stream)
    dup = _draws(np.repeat(np.arange(K), P), counts, seed, P).reshape(K, P)
    pos = np.where(j < n, j, dup % n)
    return order[first[:, None] + pos]


def cluster_keys(lv: np.ndarray, counts: np.ndarray, seed: int) -> np.ndarray:
    """(N,) float64 random keys in [0, 1) of the clustered points (cluster ids lv, 0..K-1; counts
    (K,) its sizes): point r of a cluster of n points (r in point order) gets item r of the
    stream of (seed, n). So a cluster's draw depends on its own size and point order only: the
    same cluster in a scan with one more or one fewer other object is resampled to the same
    points, and named alike (one shared generator made every cluster after a change draw anew).
    Compiled (``delis._native.stream_draws``, one pass); the numpy reference, with the stream
    written out, is :func:`delis.native.reference.cluster_keys`."""
    return _draws(lv, counts, seed, 0).astype(np.float64) * (2.0 ** -53)


def _draws(groups: np.ndarray, counts: np.ndarray, seed: int, first: int) -> np.ndarray:
    """(N,) int64 53-bit draws: items first, first + 1, ... of each group's stream, in order."""
    from ._native import stream_draws

    out = np.empty(len(groups), np.int64)
    stream_draws(np.ascontiguousarray(groups, dtype=np.int64), np.ascontiguousarray(counts, dtype=np.int64),
                 int(seed), int(first), out)
    return out
