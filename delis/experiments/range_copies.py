"""Range copies: near labelled objects seen again as a farther sensor would see them, for the trees.

Held out, 92% of the objects at 20-40 m are found but 59% named; far cyclists are found 96% of
the time and named 22%. The trees learn far objects from the few the other folds hold (about 20
cyclists beyond 25 m in all the data). :func:`far_copy` makes more from the near ones: a labelled
object's points (its ground-truth crop) moved out along the ray of its centroid by a factor, and
kept as the HDL-64E would sample them there:

1. one point per cell of the sensor's angular grid (:data:`AZIMUTH_DEG` x :data:`ELEVATION_DEG`,
   the grid's phase drawn at random), the nearest; that alone keeps about 1/k^2 of the points;
2. then, with ``match_counts``, a random subset of the size that real objects of the class have at
   the new range against the old one (:class:`CountCurve`, fitted on the fold's own training
   segments): real KITTI objects lose points faster than the grid says (a car of 158 points at
   20-25 m has 37 at 35-40 m, where 1/k^2 gives 62), from returns that never come back.

An earlier, one-off range augmentation (docs/negative-results.md, before the 22 folds) kept the grid
alone and held about twice the points of real cars at that range. Here both kinds are measured, each
fold trained on the other folds only (:func:`run_range_copy_lodo`), and the variant is chosen per fold
on the other folds ("none" among the choices), as the self-training variants are.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import _lib as L
from .folds import kept_out, per_fold_group
from .prepare import split_points
from .training import scan_shape_features, shape_training, thesis_shape_rows

#: The sensor's angular grid: the HDL-64E's azimuth step at 10 Hz and its mean beam spacing.
AZIMUTH_DEG = 360.0 / 2048
ELEVATION_DEG = 0.4
#: The copies, fixed before any figure was seen: each labelled Car, Pedestrian or Cyclist crop of
#: at least MIN_SOURCE_POINTS points, moved out by each factor that leaves it within MAX_RANGE m;
#: a copy of fewer than MIN_COPY_POINTS points is dropped; each weighs COPY_WEIGHT against a
#: labelled row (they are made-up views).
FACTORS = (1.5, 2.0)
MAX_RANGE = 40.0
MIN_SOURCE_POINTS = 40
MIN_COPY_POINTS = 10
COPY_WEIGHT = 0.5
#: The variants measured: whether the copies' point counts follow the real count curve, or the grid alone.
VARIANTS = ("matched counts", "grid only")
OBJECT_CLASSES = ("Car", "Pedestrian", "Cyclist")


@dataclass(frozen=True)
class CountCurve:
    """log(points) = a[class] + b1 u + b2 u^2 with u = log(range): how many points real objects of
    a class return at a range, one shape for every class (the few pedestrians and cyclists lend
    only their level)."""

    a: tuple[float, ...]
    b1: float
    b2: float

    def ratio(self, r_from: np.ndarray, r_to: np.ndarray) -> np.ndarray:
        """The points an object returns at ``r_to`` against ``r_from`` (the class level cancels)."""
        u, v = np.log(r_from), np.log(r_to)
        return np.exp(self.b1 * (v - u) + self.b2 * (v * v - u * u))

    @classmethod
    def fit(cls, classes: np.ndarray, ranges: np.ndarray, counts: np.ndarray, n_classes: int) -> "CountCurve":
        """Least squares on the objects' (class, range, point count)."""
        u = np.log(ranges)
        A = np.c_[np.eye(n_classes)[classes], u, u * u]
        present = A[:, :n_classes].any(0)
        coef = np.linalg.lstsq(A[:, np.r_[present, True, True]], np.log(counts), rcond=None)[0]
        a = np.zeros(n_classes)
        a[present] = coef[:-2]
        return cls(tuple(a), float(coef[-2]), float(coef[-1]))


def count_curve(real, hold_out: set[str]) -> CountCurve:
    """The :class:`CountCurve` of the object segments (Car, Pedestrian, Cyclist; 10 points or more,
    beyond 3 m) of the real scans outside ``hold_out``."""
    cls, rng, n = [], [], []
    obj = [L.CLASSES.index(c) for c in OBJECT_CLASSES]
    for d in real:
        if d.fold in hold_out:
            continue
        b = np.asarray(d.boxes, np.float64).reshape(-1, 7)
        r = np.hypot(b[:, 0], b[:, 1])
        keep = (d.labels_kind == L.OBJECT) & np.isin(d.labels_label, obj) & (d.n_points >= 10) & (r > 3)
        cls.append(d.labels_label[keep]), rng.append(r[keep]), n.append(d.n_points[keep])
    return CountCurve.fit(np.concatenate(cls).astype(np.int64), np.concatenate(rng), np.concatenate(n).astype(float),
                          len(L.CLASSES))


def far_copy(points: np.ndarray, context: np.ndarray, factor: float, rng: np.random.Generator,
             keep: float | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """(points (m, 3), context (7,)) of an object's points ``points`` (n, 3), Velodyne frame, seen
    ``factor`` times farther along the ray of its centroid (steps 1-2 of the module's text);
    ``keep``: the share of the object's points that real objects keep at the new range (None: the
    grid alone). ``context``: the object's own :mod:`delis.context` row, whose occlusion and height
    above the ground the copy keeps; its rings, azimuth span, range and point count are the copy's.
    None when fewer than :data:`MIN_COPY_POINTS` points are left."""
    p = np.asarray(points, np.float64)[:, :3].copy()
    c = p[:, :2].mean(0)
    p[:, :2] += (factor - 1.0) * c
    # angles relative to the centroid's bearing, so that no object straddles the +-180 degree seam
    az = np.degrees(np.arctan2(p[:, 1], p[:, 0]) - np.arctan2(c[1], c[0]))
    az = (az + 180.0) % 360.0 - 180.0
    rho = np.hypot(p[:, 0], p[:, 1])
    el = np.degrees(np.arctan2(p[:, 2], rho))
    col = np.floor(az / AZIMUTH_DEG + rng.random()).astype(np.int64)
    row = np.floor(el / ELEVATION_DEG + rng.random()).astype(np.int64)
    cell = (row - row.min()) * (col.max() - col.min() + 1) + (col - col.min())
    order = np.lexsort((np.hypot(rho, p[:, 2]), cell))       # by cell, nearest first
    first = order[np.r_[True, cell[order][1:] != cell[order][:-1]]]
    if keep is not None:
        want = int(round(len(p) * keep))
        if want < len(first):
            first = rng.choice(first, want, replace=False)
    if len(first) < MIN_COPY_POINTS:
        return None
    q = p[np.sort(first)]
    ctx = np.asarray(context, np.float64).copy()
    r_col, r_row = col[first], row[first]
    ctx[0] = 1.0
    ctx[3] = len(np.unique(r_row))
    ctx[4] = (r_col.max() - r_col.min() + 1) * AZIMUTH_DEG
    ctx[5] = float(np.hypot(*q[:, :2].mean(0)))
    ctx[6] = np.log1p(len(q))
    return q.astype(np.float32), ctx


def copy_rows(real, hold_out: set[str], match_counts: bool, seed: int):
    """(X, y, stats) the shape features and classes of the range copies (:func:`far_copy`) of the
    labelled objects' crops in the real scans outside ``hold_out``; stats: (class, range, points)
    of every copy."""
    rng = np.random.default_rng(seed)
    curve = count_curve(real, hold_out) if match_counts else None
    obj = [L.CLASSES.index(c) for c in OBJECT_CLASSES]
    pts, sizes, ctxs, ys, stats = [], [], [], [], []
    for d in real:
        if d.fold in hold_out or not len(d.crop_class):
            continue
        for p, c, ctx in zip(split_points(d.crop_points, d.crop_offsets), d.crop_class, d.crop_context):
            if int(c) not in obj or len(p) < MIN_SOURCE_POINTS:
                continue
            r = float(np.hypot(*np.asarray(p, np.float64)[:, :2].mean(0)))
            for k in FACTORS:
                if k * r > MAX_RANGE:
                    continue
                keep = float(curve.ratio(np.array(r), np.array(k * r))) if curve else None
                out = far_copy(p, ctx, k, rng, keep)
                if out is None:
                    continue
                pts.append(out[0]), sizes.append(len(out[0])), ctxs.append(out[1]), ys.append(int(c))
                stats.append((int(c), out[1][5], len(out[0])))
    if not ys:
        return np.zeros((0, len(L.SHAPE_FEATURES))), np.zeros(0, np.int64), np.zeros((0, 3))
    X = L.point_set_features(np.concatenate(pts), sizes, np.asarray(ctxs, np.float32))
    return X, np.asarray(ys, np.int64), np.asarray(stats, np.float64)


def run_range_copy_lodo(real, fr, seed: int, stage: str, pred_cache: Path, thesis=None, log=None,
                        variants=VARIANTS, weight: float = COPY_WEIGHT):
    """({variant: {source/frame: probabilities}}, {variant: copies' (class, range, points) of every
    fold, stacked}) of trees trained as :func:`.training.run_shape_lodo`'s, with the range copies of
    each fold's training objects added at ``weight``; never a copy of a held-out fold's object."""
    log = log or (lambda m: None)
    extra = thesis_shape_rows(thesis)
    spec = {"p": L.SHAPE_PARAMS, "f": L.SHAPE_FEATURES, "g": fr.group_folds, "seed": seed, "stage": stage,
            "folds": sorted({d.fold for d in real}), "w": weight, "thesis": extra is not None,
            "copies": [FACTORS, MAX_RANGE, MIN_SOURCE_POINTS, MIN_COPY_POINTS, AZIMUTH_DEG, ELEVATION_DEG],
            "variants": list(variants)}
    key = hashlib.sha1(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:10]

    def fit(group):
        t = time.time()
        held = kept_out(real, group, fr.train_drives, seed)
        X, y, w = shape_training(real, held, extra=extra)
        out = {}
        for vi, v in enumerate(variants):
            C, cy, st = copy_rows(real, held, v == "matched counts", seed)
            trees = L.train_shape_model(np.r_[X, C], np.r_[y, cy], L.CLASSES, seed=seed,
                                        sample_weight=np.r_[w, np.full(len(cy), weight)])
            out.update({f"{vi}|{d.key}": trees.predict_proba(scan_shape_features(d)) for d in real if d.fold in group})
            out[f"{vi}|stats:{'+'.join(group)}"] = st
            log(f"range copies: fold {'+'.join(group)}: {v}: {len(cy)} copies "
                + str({c: int(n) for c, n in zip(L.CLASSES, np.bincount(cy, minlength=len(L.CLASSES)))}))
        log(f"range copies: fold {'+'.join(group)} in {time.time() - t:.0f} s")
        return out

    flat = per_fold_group(real, fr, pred_cache / f"range_copies_{key}", fit, seed)
    probs: dict[str, dict[str, np.ndarray]] = {v: {} for v in variants}
    stats: dict[str, list] = {v: [] for v in variants}
    for k, p in flat.items():
        vi, scan = k.split("|", 1)
        if scan.startswith("stats:"):
            stats[variants[int(vi)]].append(p)
        else:
            probs[variants[int(vi)]][scan] = p
    return probs, {v: np.concatenate(s) if s else np.zeros((0, 3)) for v, s in stats.items()}
