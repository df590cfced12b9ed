"""Resample a cluster to a fixed number of points and normalise it for the classifier.

The same functions serve clusters cut by ``delis segment`` and pre-cut cluster files
(``delis classify CLUSTERS.npz``), so one model serves both.

Normalisation (:func:`normalize`): the points are centred on their mean (the DELIS centroid)
and divided by the radius of the farthest point, so they fill the unit sphere. Scaling to
the unit sphere throws away absolute size, which tells a pedestrian from a car; the size is
kept apart in :func:`shape_features` (metres), which the classifier takes as extra input.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SampleConfig:
    """How clusters become network input.

    n_points: points per cluster after resampling (128, as in DELIS).
    min_points: clusters with fewer points are dropped (DELIS dropped everything under 128;
        most real objects beyond 20 m have fewer, so we duplicate points down to this).
    method: ``"random"`` (a draw without replacement) or ``"fps"`` (farthest-point sampling).
    """

    n_points: int = 128
    min_points: int = 10
    method: str = "random"


def farthest_point_sample(points: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """Indices (k,) of a farthest-point sample of points (n, 3), n >= k, random start."""
    n = len(points)
    idx = np.empty(k, dtype=np.int64)
    idx[0] = rng.integers(n)
    d = np.sum((points - points[idx[0]]) ** 2, axis=1)
    for i in range(1, k):
        idx[i] = int(np.argmax(d))
        d = np.minimum(d, np.sum((points - points[idx[i]]) ** 2, axis=1))
    return idx


def resample_indices(n: int, cfg: SampleConfig, rng: np.random.Generator,
                     points: np.ndarray | None = None) -> np.ndarray | None:
    """Indices (cfg.n_points,) into a cluster of n points, or None when n < cfg.min_points.

    n >= n_points: drawn without replacement (or by FPS when ``cfg.method == "fps"``, which
    needs ``points``). n < n_points: every point once, then random duplicates to fill.
    """
    k = cfg.n_points
    if n < max(cfg.min_points, 1):
        return None
    if n >= k:
        if cfg.method == "fps":
            return farthest_point_sample(np.asarray(points)[:, :3], k, rng)
        return rng.choice(n, size=k, replace=False)
    return np.concatenate([rng.permutation(n), rng.integers(0, n, size=k - n)])


def _centred(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points)[..., :3]
    if p.dtype != np.float32:
        p = p.astype(np.float32)
    return p - p.mean(axis=-2, keepdims=True, dtype=np.float64).astype(np.float32)


def _radius(c: np.ndarray) -> np.ndarray:
    """Largest distance from the mean: (..., k, 3) centred -> (...,)."""
    return np.sqrt(np.einsum("...i,...i->...", c, c).max(axis=-1))


def normalize(points: np.ndarray) -> np.ndarray:
    """Centre (k, 3) points on their mean and scale them into the unit sphere. float32.

    Also works on a stack (..., k, 3); computed in float32 (the mean in float64). A stack of
    clusters (K, k, 3) goes through one compiled pass (:func:`_compiled`), the same bits.
    """
    fast = _compiled(points, features=False)
    if fast is not None:
        return fast[0]
    return normalize_numpy(points)


def normalize_numpy(points: np.ndarray) -> np.ndarray:
    """:func:`normalize` in numpy: the definition the compiled pass follows."""
    c = _centred(points)
    r = _radius(c)[..., None, None]
    return c / np.maximum(r, np.float32(1e-6))


def _features(c: np.ndarray, r: np.ndarray | None = None) -> np.ndarray:
    xy = c[..., :2]
    n = max(c.shape[-2], 1)
    # the 2x2 BEV covariance [[a, b], [b, d]] and its principal axis in closed form
    # (the same axes np.linalg.eigh finds, without a LAPACK call per cluster)
    a = np.einsum("...n,...n->...", xy[..., 0], xy[..., 0]) / n
    d = np.einsum("...n,...n->...", xy[..., 1], xy[..., 1]) / n
    b = np.einsum("...n,...n->...", xy[..., 0], xy[..., 1]) / n
    theta = 0.5 * np.arctan2(2 * b, a - d)
    cs, sn = np.cos(theta)[..., None], np.sin(theta)[..., None]
    major = xy[..., 0] * cs + xy[..., 1] * sn
    minor = xy[..., 1] * cs - xy[..., 0] * sn
    length = major.max(-1) - major.min(-1)
    width = minor.max(-1) - minor.min(-1)
    height = c[..., 2].max(-1) - c[..., 2].min(-1)
    return np.stack([length, width, height, _radius(c) if r is None else r], axis=-1).astype(np.float32)


def shape_features(points: np.ndarray) -> np.ndarray:
    """Absolute size of clusters in metres: (..., k, 3) -> (..., 4) float32.

    ``[length, width, height, radius]``: the BEV extents along and across the principal
    axis (the eigenvector of the largest eigenvalue of the BEV covariance), the z extent,
    and the largest distance from the mean. Rotation about z does not change them.
    """
    fast = _compiled(points, features=True)
    if fast is not None:
        return fast[1]
    return _features(_centred(points))


def normalize_with_features(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(normalize(points), shape_features(points))`` sharing one centring pass:
    (..., k, 3) -> ((..., k, 3) float32, (..., 4) float32)."""
    fast = _compiled(points, features=True)
    if fast is not None:
        return fast
    return normalize_with_features_numpy(points)


def normalize_with_features_numpy(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`normalize_with_features` in numpy: the definition the compiled pass follows."""
    c = _centred(points)
    r = _radius(c)
    return c / np.maximum(r, np.float32(1e-6))[..., None, None], _features(c, r)


def _compiled(points, features: bool):
    """(normalized, features or None) of a stack of clusters (K, k >= 1, >= 3) by the compiled
    pass (``delis._native.centre_points``, then ``bev_extents`` for the features): numpy's
    arithmetic in numpy's order, to the bit (tests/stages/test_native.py), some 5x as fast. None
    for any other shape, which numpy does."""
    p = np.asarray(points)
    if p.ndim != 3 or p.shape[1] < 1 or p.shape[2] < 3:
        return None
    from ._native import bev_extents, centre_points

    p = np.ascontiguousarray(p[..., :3], dtype=np.float32)
    k, n = p.shape[:2]
    c, norm = np.empty_like(p), np.empty_like(p)
    r, sums = np.empty(k, np.float32), np.empty((k, 4), np.float32)
    centre_points(p, c, norm, r, sums)
    if not features:
        return norm, None
    # the principal axis in numpy, per cluster (its arctan2, cos and sin are numpy's own)
    a, d, b = sums[:, 0] / n, sums[:, 1] / n, sums[:, 2] / n
    theta = 0.5 * np.arctan2(2 * b, a - d)
    ext = np.empty((k, 2), np.float32)
    bev_extents(c, np.ascontiguousarray(np.cos(theta)), np.ascontiguousarray(np.sin(theta)), ext)
    return norm, np.stack([ext[:, 0], ext[:, 1], sums[:, 3], r], axis=-1).astype(np.float32)
