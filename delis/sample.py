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

    Also works on a stack (..., k, 3); computed in float32 (the mean in float64).
    """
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
    return _features(_centred(points))


def normalize_with_features(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(normalize(points), shape_features(points))`` sharing one centring pass:
    (..., k, 3) -> ((..., k, 3) float32, (..., 4) float32)."""
    c = _centred(points)
    r = _radius(c)
    return c / np.maximum(r, np.float32(1e-6))[..., None, None], _features(c, r)

