"""Self-training of the shape trees on the clusters nobody labelled, measured held out.

Every raw drive, tracking sequence and object frame is labelled only in the camera's view; the
segments outside it (``UNLABELLED`` in :mod:`delis.evaluate.labelling`) are thousands of clusters
with no class. For each held-out fold group, :func:`run_selftrain_lodo`:

1. trains the fold's trees as :func:`.training.run_shape_lodo` does (the teacher);
2. names the unlabelled segments of the fold's *training* scans with them, and keeps those named
   with a probability of at least ``tau`` (the pseudo-labels; never a segment of the held-out fold);
3. trains the trees again on the labelled rows and the pseudo-labelled ones (each of ``weight``),
   and predicts the held-out fold with them (the student).

One run gives the student's out-of-fold predictions for every variant of :data:`VARIANTS`; the
variant of a held-out fold is then chosen on the other folds only (:func:`.selection.nested_choice`,
the rule of the PointNet's weights), "no self-training" among the choices.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import numpy as np

from . import _lib as L
from .folds import kept_out, per_fold_group
from .prepare import split_points
from .training import (predict, scan_shape_features, scenes_digest, shape_training, thesis_shape_rows, train_fold,
                       training_set)

#: The variants tried: (the teacher's class probability a pseudo-label needs, whether segments
#: named Misc are pseudo-labelled too), and the weight of a pseudo-labelled row against a labelled
#: one. The first three and the weight were fixed before any figure was seen (0.95-0.8 spans what
#: self-training papers use; the weight halves the pull of rows that may be wrong); the fourth was
#: added after them, when nine in ten of their pseudo-labels were Misc and the pedestrians and
#: cyclists named fell (docs/results/self_training.md).
VARIANTS = ((0.95, True), (0.9, True), (0.8, True), (0.9, False))
PSEUDO_WEIGHT = 0.5


def variant_name(v) -> str:
    """A variant's name in the tables: its threshold, and "objects only" without Misc pseudo-labels."""
    tau, misc = v
    return f"{tau}" + ("" if misc else " objects only")


def unlabelled_rows(real, hold_out: set[str]) -> np.ndarray:
    """(n, F) shape features of the unlabelled segments of the scans outside ``hold_out``."""
    X = [scan_shape_features(d)[d.labels_kind == L.UNLABELLED] for d in real if d.fold not in hold_out]
    return np.concatenate(X) if X else np.zeros((0, len(L.SHAPE_FEATURES)))


def pseudo_labels(probs: np.ndarray, tau: float, misc: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(rows kept, their class ids): the rows whose highest class probability reaches ``tau``
    (without ``misc``, only those whose class is not Misc)."""
    probs = np.asarray(probs)
    cls = probs.argmax(1)
    keep = probs.max(1) >= tau
    if not misc:
        keep &= cls != L.CLASSES.index("Misc")
    return np.flatnonzero(keep), cls[keep]


def run_selftrain_lodo(real, fr, seed: int, stage: str, pred_cache: Path, thesis=None, log=None,
                       variants=VARIANTS, weight: float = PSEUDO_WEIGHT) -> dict[tuple, dict[str, np.ndarray]]:
    """{variant: {source/frame: the student's probabilities}} for every real scan (steps 1-3 above),
    each from trees that never saw its fold; the teacher is :func:`.training.run_shape_lodo`'s."""
    log = log or (lambda m: None)
    extra = thesis_shape_rows(thesis)
    spec = {"p": L.SHAPE_PARAMS, "f": L.SHAPE_FEATURES, "g": fr.group_folds, "seed": seed, "stage": stage,
            "folds": sorted({d.fold for d in real}), "variants": [list(v) for v in variants], "w": weight,
            "thesis": extra is not None}
    key = hashlib.sha1(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:10]

    def fit(group):
        t = time.time()
        held = kept_out(real, group, fr.train_drives, seed)
        X, y, w = shape_training(real, held, extra=extra)
        teacher = L.train_shape_model(X, y, L.CLASSES, seed=seed, sample_weight=w)
        U = unlabelled_rows(real, held)
        pu = teacher.predict_proba(U)
        out = {}
        for vi, (tau, misc) in enumerate(variants):
            rows, cls = pseudo_labels(pu, tau, misc)
            student = L.train_shape_model(np.r_[X, U[rows]], np.r_[y, cls], L.CLASSES, seed=seed,
                                          sample_weight=np.r_[w, np.full(len(rows), weight)])
            counts = np.bincount(cls, minlength=len(L.CLASSES))
            log(f"selftrain: fold {'+'.join(group)}: {variant_name((tau, misc))}: {len(rows)} of {len(U)} unlabelled "
                + str({c: int(n) for c, n in zip(L.CLASSES, counts)}))
            out.update({f"{vi}|{d.key}": student.predict_proba(scan_shape_features(d))
                        for d in real if d.fold in group})
        log(f"selftrain: fold {'+'.join(group)} in {time.time() - t:.0f} s")
        return out

    flat = per_fold_group(real, fr, pred_cache / f"selftrain_{key}", fit, seed)
    res: dict[tuple, dict[str, np.ndarray]] = {v: {} for v in variants}
    for k, p in flat.items():
        vi, scan = k.split("|", 1)
        res[variants[int(vi)]][scan] = p
    return res


#: The one variant the PointNet's self-training was measured with, fixed before its figure was seen
#: (the trees' best row, docs/results/self_training.md): pseudo-labels of the three object classes
#: at 0.9, each a training object like a labelled one (the PointNet's loss has class weights only).
POINTNET_VARIANT = (0.9, False)


def pseudo_clusters(real, hold_out: set[str], teacher, tau: float, misc: bool):
    """ClusterSet of the unlabelled segments of the scans outside ``hold_out`` that the trees
    ``teacher`` name with a probability of at least ``tau`` (:func:`pseudo_labels`), labelled so."""
    parts = []
    for d in real:
        if d.fold in hold_out:
            continue
        unl = np.flatnonzero(d.labels_kind == L.UNLABELLED)
        if not len(unl):
            continue
        rows, cls = pseudo_labels(teacher.predict_proba(scan_shape_features(d)[unl]), tau, misc)
        idx = unl[rows]
        pts = split_points(d.cl_points, d.cl_offsets)
        parts.append(L.ClusterSet([pts[i] for i in idx], cls.astype(np.int64),
                                  np.array([f"{d.source}:{d.frame}"] * len(idx), dtype=object),
                                  np.array(["pseudo"] * len(idx), dtype=object), d.context[idx].astype(np.float32)))
    return L.ClusterSet.concat(parts) if parts else None


def run_selftrain_pointnet_lodo(real, sim, thesis, sources: set[str], r, fr, stage: str, pred_cache: Path,
                                log=None, variant=POINTNET_VARIANT) -> dict[str, np.ndarray]:
    """{source/frame: PointNet probabilities} for every real scan, each from a PointNet trained as
    :func:`.training.run_lodo`'s on its fold's training set and the pseudo-labelled segments of the
    fold's training scans (:func:`pseudo_clusters`; the teacher: the fold's trees, as in
    :func:`run_selftrain_lodo`)."""
    log = log or (lambda m: None)
    extra = thesis_shape_rows(thesis if "thesis" in sources else None)
    spec = {"r": r.as_dict(), "s": sorted(sources), "g": fr.group_folds, "stage": stage, "v": list(variant),
            "p": L.SHAPE_PARAMS, "folds": sorted({d.fold for d in real}), "thesis": extra is not None,
            "sim": scenes_digest(sim)}
    key = hashlib.sha1(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:10]

    def fit(group):
        t = time.time()
        held = kept_out(real, group, fr.train_drives, r.seed)
        X, y, w = shape_training(real, held, extra=extra)
        teacher = L.train_shape_model(X, y, L.CLASSES, seed=r.seed, sample_weight=w)
        pseudo = pseudo_clusters(real, held, teacher, *variant)
        train = training_set(real, sim, held, sources, thesis, r)
        if pseudo is not None:
            train = L.ClusterSet.concat([train, pseudo])
        model, hist = train_fold(train, r)
        added = "none" if pseudo is None else f"{len(pseudo)} {pseudo.class_counts()}"
        log(f"selftrain pointnet: fold {'+'.join(group)}: pseudo-labelled {added}; trained on {len(train)} objects "
            f"{train.class_counts()} ({hist['epochs_run']} epochs) in {time.time() - t:.0f} s")
        return {d.key: predict(model, d) for d in real if d.fold in group}

    return per_fold_group(real, fr, pred_cache / f"selftrain_pointnet_{key}", fit, r.seed)
