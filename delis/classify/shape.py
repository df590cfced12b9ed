"""The shape classifier: gradient-boosted trees on a cluster's size, shape and scan context.

The PointNet sees a cluster's 128 points; this second classifier sees a few numbers about it
(its box, how its points spread and stack, where it stands in the scan) and was trained on the
real segments and the ground-truth crops of the labelled real scans, and on the DELIS thesis's
Car, Pedestrian and Cyclist clusters at a quarter of the weight, with what needs a scan missing
(:func:`cluster_file_features`; no simulated scenes). The two err differently: on held-out real drives
the PointNet finds more objects, the trees take far fewer background segments for one.
:func:`combine` takes their geometric mean, weighted by range (:func:`pointnet_weights`: the
PointNet weighs more near the sensor, where a cluster has the points to show its shape), and
``delis classify``/``run`` use it by default (``--no-shape-model`` for the PointNet alone). See ``docs/results/real-scans.md`` for the real-data figures (``scripts/eval/eval_real.py``).

The trees are scikit-learn's :class:`~sklearn.ensemble.HistGradientBoostingClassifier`, trained
by ``scripts/build/train_shape.py`` and exported to plain arrays (``delis/classify/weights/shape_gb.npz``):
inference is a compiled walk over them (``delis._native.tree_raw``), with no scikit-learn import.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

BUNDLED_SHAPE_MODEL = Path(__file__).resolve().parent / "weights" / "shape_gb.npz"

#: The columns of :func:`shape_features`.
SHAPE_FEATURES: tuple[str, ...] = (
    "width", "length", "height", "bottom_z", "log_points",
    "occluded", "bottom_above_ground", "rings", "azimuth_span", "range", "centroid_z",
    "sd_major", "sd_minor", "sd_vertical_or_least", "ratio_2_1", "ratio_3_1",
    "z_q25", "z_q50", "z_q75", "z_q90", "z_sd", "bev_spread_mean", "bev_spread_max",
)


def shape_features(boxes: np.ndarray, n_points: np.ndarray, context: np.ndarray | None, centroids: np.ndarray,
                   raw_points: np.ndarray) -> np.ndarray:
    """(K, len(SHAPE_FEATURES)) float64 features of K clusters.

    boxes: (K, 7) boxes fitted to the points (``x y z l w h yaw``, before completion);
    n_points: (K,) points in the scan; context: (K, 7) :mod:`delis.context` features (None or
    ``has_context`` 0: missing, NaN in the columns taken from it, which the trees handle);
    centroids: (K, 3); raw_points: (K, P, 3) the resampled points in metres.
    """
    b = np.asarray(boxes, np.float64).reshape(-1, 7)
    K = len(b)
    if K == 0:
        return np.zeros((0, len(SHAPE_FEATURES)))
    ctx = np.full((K, 5), np.nan)
    if context is not None:
        c = np.asarray(context, np.float64).reshape(K, -1)
        have = c[:, 0] > 0
        ctx[have] = c[have, 1:6]
    r = np.ascontiguousarray(np.asarray(raw_points, np.float64).reshape(K, -1, 3))
    # d = r - r.mean(1, keepdims=True) and cov = np.einsum("kni,knj->kij", d, d) / P, the sums in
    # numpy's order (delis.native.reference.shape_moments), in one compiled pass
    from .._native import shape_moments

    d, cov = np.empty_like(r), np.empty((K, 3, 3))
    shape_moments(r, d, cov)
    cov /= r.shape[1]
    ev = np.sort(np.linalg.eigvalsh(cov), 1)[:, ::-1] + 1e-9
    zr = r[:, :, 2] - r[:, :, 2].min(1, keepdims=True)
    q = np.sort(zr, 1)
    n = zr.shape[1]
    # the quantiles by linear interpolation (numpy's default), on the sorted heights
    qs = []
    for f in (0.25, 0.5, 0.75, 0.9):
        pos = f * (n - 1)
        lo = int(np.floor(pos))
        hi = min(lo + 1, n - 1)
        qs.append(q[:, lo] + (q[:, hi] - q[:, lo]) * (pos - lo))
    bev = np.hypot(d[:, :, 0], d[:, :, 1])
    lw = np.sort(b[:, 3:5], 1)
    cols = [lw[:, 0], lw[:, 1], b[:, 5], b[:, 2] - b[:, 5] / 2, np.log1p(np.asarray(n_points, np.float64)),
            *ctx.T, np.asarray(centroids, np.float64).reshape(K, 3)[:, 2],
            *np.sqrt(ev).T, ev[:, 1] / ev[:, 0], ev[:, 2] / ev[:, 0], *qs, zr.std(1), bev.mean(1), bev.max(1)]
    return np.stack(cols, 1)


class ShapeModel:
    """Exported gradient-boosted trees: ``ShapeModel.load(path)``, ``predict_proba(X)``.

    Attributes: classes (names, in the output's column order), features (SHAPE_FEATURES it was
    trained on), meta (training data, parameters, scikit-learn version, and ``pointnet_weight``:
    the PointNet's weight in :func:`combine` by range, :func:`pointnet_weights`).
    """

    def __init__(self, arrays: dict, meta: dict, path: str = ""):
        self.arrays = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
        self.meta = meta
        self.classes = tuple(meta["classes"])
        self.features = tuple(meta["features"])
        self.path = path

    @classmethod
    def load(cls, path: str | os.PathLike = BUNDLED_SHAPE_MODEL) -> "ShapeModel":
        from ..errors import ModelError

        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files if k != "meta"}
                meta = json.loads(str(z["meta"]))
        except (OSError, ValueError, KeyError) as e:
            raise ModelError(f"not a delis shape model ({e.__class__.__name__}: {e})", os.fspath(path)) from None
        need = {"feature", "threshold", "left", "right", "missing_left", "is_leaf", "value", "roots", "tree_class",
                "baseline"}
        if not need <= set(arrays) or "classes" not in meta or "features" not in meta:
            raise ModelError("not a delis shape model (arrays or meta missing)", os.fspath(path))
        if tuple(meta["features"]) != SHAPE_FEATURES:
            raise ModelError("shape model made for other features than this delis computes", os.fspath(path))
        return cls(arrays, meta, os.fspath(path))

    @classmethod
    def from_sklearn(cls, clf, meta: dict | None = None) -> "ShapeModel":
        """Export a fitted HistGradientBoostingClassifier (numerical features, more than 2 classes)."""
        if clf.n_trees_per_iteration_ < 2:
            raise ValueError("export needs a multiclass model (one tree per class per iteration)")
        feats, thr, left, right, mleft, leaf, val, roots, tcls = [], [], [], [], [], [], [], [], []
        off = 0
        for it in clf._predictors:
            for k, pred in enumerate(it):
                nd = pred.nodes
                if nd["is_categorical"].any():
                    raise ValueError("categorical splits are not supported")
                roots.append(off)
                tcls.append(k)
                feats.append(nd["feature_idx"].astype(np.int64))
                thr.append(nd["num_threshold"].astype(np.float64))
                left.append(nd["left"].astype(np.int64) + off)
                right.append(nd["right"].astype(np.int64) + off)
                mleft.append(nd["missing_go_to_left"].astype(np.uint8))
                leaf.append(nd["is_leaf"].astype(np.uint8))
                val.append(nd["value"].astype(np.float64))
                off += len(nd)
        arrays = {"feature": np.concatenate(feats), "threshold": np.concatenate(thr), "left": np.concatenate(left),
                  "right": np.concatenate(right), "missing_left": np.concatenate(mleft),
                  "is_leaf": np.concatenate(leaf), "value": np.concatenate(val),
                  "roots": np.array(roots, np.int64), "tree_class": np.array(tcls, np.int64),
                  "baseline": np.asarray(clf._baseline_prediction, np.float64).ravel()}
        m = {"features": list(SHAPE_FEATURES)} | dict(meta or {})
        m.setdefault("classes", [str(c) for c in clf.classes_])
        return cls(arrays, m)

    def save(self, path: str | os.PathLike) -> None:
        from ..io.writers import atomic_write

        meta = np.array(json.dumps(self.meta))
        atomic_write(Path(path), lambda f: np.savez_compressed(f, meta=meta, **self.arrays), overwrite=True)

    def raw(self, X: np.ndarray) -> np.ndarray:
        """(K, C) raw scores (log-odds) of features X (K, F)."""
        from .._native import tree_raw

        X = np.ascontiguousarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != len(self.features):
            raise ValueError(f"expected (K, {len(self.features)}) features, got {X.shape}")
        a = self.arrays
        out = np.repeat(a["baseline"][None, :].astype(np.float64), len(X), axis=0)
        tree_raw(X, a["feature"], a["threshold"], a["left"], a["right"], a["missing_left"], a["is_leaf"], a["value"],
                 a["roots"], a["tree_class"], out)
        return out

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """(K, C) class probabilities (softmax of the raw scores)."""
        z = self.raw(X)
        z -= z.max(1, keepdims=True) if len(z) else 0.0
        e = np.exp(z)
        return e / e.sum(1, keepdims=True)


def combine(pointnet: np.ndarray, shape: np.ndarray, weight: float | np.ndarray = 0.5) -> np.ndarray:
    """The weighted geometric mean ``pointnet^w * shape^(1 - w)`` of two (K, C) probability tables,
    renormalised; weight: the PointNet's weight w, one for all rows or (K,) one per row (0.5: the
    plain geometric mean)."""
    w = np.asarray(weight, np.float64)
    w = w.reshape(-1, 1) if w.ndim else w
    e = np.exp(w * np.log(np.maximum(pointnet, 1e-12)) + (1 - w) * np.log(np.maximum(shape, 1e-12)))
    return e / e.sum(1, keepdims=True)


#: The PointNet's weight in :func:`combine` when a shape model does not say: the plain geometric mean.
EQUAL_WEIGHTS = {"near": 0.5, "far": 0.5, "near_range": 20.0}


def pointnet_weights(centroids: np.ndarray, weights: dict | None = None) -> np.ndarray:
    """(K,) the PointNet's weight in :func:`combine` for clusters with these centroids (K, >=2):
    ``weights["near"]`` within ``weights["near_range"]`` metres of the sensor (bird's-eye view),
    ``weights["far"]`` beyond (None: :data:`EQUAL_WEIGHTS`). Near the sensor a cluster has the
    points for the PointNet to see its shape; far away its box and context say as much."""
    w = EQUAL_WEIGHTS if weights is None else weights
    c = np.asarray(centroids, np.float64)
    r = np.hypot(c[:, 0], c[:, 1]) if len(c) else np.zeros(0)
    return np.where(r < float(w["near_range"]), float(w["near"]), float(w["far"]))


def load_shape_model(path: str | os.PathLike | None = None) -> ShapeModel | None:
    """The shape model at ``path``, or the bundled one (None when delis ships none)."""
    if path is None:
        return ShapeModel.load(BUNDLED_SHAPE_MODEL) if BUNDLED_SHAPE_MODEL.exists() else None
    return ShapeModel.load(path)
