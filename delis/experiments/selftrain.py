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


def _trees_key(real, fr, seed: int, stage: str, extra, weight: float, **more) -> str:
    """The cache key of a fold-by-fold run of student trees."""
    spec = {"p": L.SHAPE_PARAMS, "f": L.SHAPE_FEATURES, "g": fr.group_folds, "seed": seed, "stage": stage,
            "folds": sorted({d.fold for d in real}), "w": weight, "thesis": extra is not None} | more
    return hashlib.sha1(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:10]


def _teacher(real, group, fr, seed: int, extra):
    """(held-out folds, X, y, w, trees) of a fold group: the labelled rows and the trees they train
    (the teacher, as :func:`.training.run_shape_lodo`'s)."""
    held = kept_out(real, group, fr.train_drives, seed)
    X, y, w = shape_training(real, held, extra=extra)
    return held, X, y, w, L.train_shape_model(X, y, L.CLASSES, seed=seed, sample_weight=w)


def run_selftrain_lodo(real, fr, seed: int, stage: str, pred_cache: Path, thesis=None, log=None,
                       variants=VARIANTS, weight: float = PSEUDO_WEIGHT) -> dict[tuple, dict[str, np.ndarray]]:
    """{variant: {source/frame: the student's probabilities}} for every real scan (steps 1-3 above),
    each from trees that never saw its fold; the teacher is :func:`.training.run_shape_lodo`'s."""
    log = log or (lambda m: None)
    extra = thesis_shape_rows(thesis)
    key = _trees_key(real, fr, seed, stage, extra, weight, variants=[list(v) for v in variants])

    def fit(group):
        t = time.time()
        held, X, y, w, teacher = _teacher(real, group, fr, seed, extra)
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
        held, _, _, _, teacher = _teacher(real, group, fr, r.seed, extra)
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


#: Track pseudo-labels, fixed before their figure was seen: a track of at least TRACK_MIN_VIEWS
#: scans whose views the teacher names one object class (Car, Pedestrian or Cyclist) in at least
#: TRACK_AGREE of them lends that class to its unlabelled views (the segments outside the camera's
#: view), each at PSEUDO_WEIGHT. Misc tracks lend nothing (the confidence variants showed Misc
#: pseudo-labels cost named objects).
TRACK_MIN_VIEWS = 5
TRACK_AGREE = 0.8


def sequence_scans(real_all) -> dict[str, list]:
    """{sequence: its prepared scans in time order} of the raw drive and tracking sources."""
    seqs: dict[str, list] = {}
    for d in real_all:
        if d.source == "raw":
            seqs.setdefault(d.drive, []).append(d)
        elif d.source == "tracking":
            seqs.setdefault(f"tracking_{d.dataset.sequence_of(d.index)}", []).append(d)
    return {k: sorted(v, key=lambda d: d.index) for k, v in seqs.items()}


def sequence_views(seqs: dict[str, list]) -> list[tuple]:
    """What tracking a sequence's segments needs, made once for every fold: per sequence of
    ``seqs`` (:func:`sequence_scans`), (its fold, its scans' shape features (n, F) stacked, the
    offsets of each scan's rows, and per scan the tracker's inputs: centres (K, 2) in the tracking
    frame (oxts poses where the drive has them, else the sensor frame), point counts, box sizes and
    ranges), and whether each row is unlabelled (n,)."""
    out = []
    for scans in seqs.values():
        pose = L.oxts_poses(scans[0].dataset)
        F, steps, unl = [], [], []
        for d in scans:
            b = np.asarray(d.boxes, np.float64).reshape(-1, 7)
            F.append(scan_shape_features(d))
            steps.append((L.world_xy(pose(d.index) if pose else None, b[:, :3]), d.n_points, b[:, 3:6],
                          np.hypot(b[:, 0], b[:, 1])))
            unl.append(d.labels_kind == L.UNLABELLED)
        off = np.cumsum([0] + [len(f) for f in F])
        out.append((scans[0].fold, np.concatenate(F), off, steps, np.concatenate(unl)))
    return out


def track_pseudo_rows(views: list[tuple], hold_out: set[str], teacher):
    """(X, y) shape features and classes of the unlabelled segments that belong to tracks named
    consistently (:data:`TRACK_MIN_VIEWS`, :data:`TRACK_AGREE`) by the trees ``teacher``, over
    every sequence of ``views`` (:func:`sequence_views`) outside ``hold_out``, tracked by
    ``delis track``'s :class:`~delis.track.tracker.Tracker` (in the oxts frame, or the sensor frame
    where a sequence has none: measured so before ``delis track`` took the clusters' ego motion)."""
    objects = [L.CLASSES.index(c) for c in ("Car", "Pedestrian", "Cyclist")]
    X, y = [], []
    for fold, F, off, steps, unlabelled in views:
        if fold in hold_out:
            continue
        probs = teacher.predict_proba(F) if len(F) else np.zeros((0, len(L.CLASSES)))
        tracker = L.Tracker(len(L.CLASSES))
        tid = np.concatenate([tracker.step(c, n, probs[a:b], size, rng)["track_ids"]
                              for (c, n, size, rng), a, b in zip(steps, off[:-1], off[1:])])
        named = probs.argmax(1)
        ids, inv, n = np.unique(tid, return_inverse=True, return_counts=True)
        cls = np.full(len(ids), -1)
        for j in np.flatnonzero(n >= TRACK_MIN_VIEWS):
            votes = np.bincount(named[inv == j], minlength=len(L.CLASSES))
            c = int(votes.argmax())
            if c in objects and votes[c] >= TRACK_AGREE * n[j]:
                cls[j] = c
        lend = cls[inv]
        keep = (lend >= 0) & unlabelled
        X.append(F[keep])
        y.append(lend[keep])
    if not X:
        return np.zeros((0, len(L.SHAPE_FEATURES))), np.zeros(0, np.int64)
    return np.concatenate(X), np.concatenate(y).astype(np.int64)


def run_track_selftrain_lodo(real, seqs: dict[str, list], fr, seed: int, stage: str, pred_cache: Path,
                             thesis=None, log=None, weight: float = PSEUDO_WEIGHT) -> dict[str, np.ndarray]:
    """{source/frame: the student trees' probabilities} for every real scan: :func:`run_selftrain_lodo`
    with the pseudo-labels of :func:`track_pseudo_rows` over the consecutive scans ``seqs``
    (:func:`sequence_scans`) instead of the confident ones."""
    log = log or (lambda m: None)
    extra = thesis_shape_rows(thesis)
    key = _trees_key(real, fr, seed, stage, extra, weight, track=[TRACK_MIN_VIEWS, TRACK_AGREE],
                     seqs={k: len(v) for k, v in sorted(seqs.items())})
    views: list[tuple] = []   # made on the first fold that is not cached

    def fit(group):
        t = time.time()
        held, X, y, w, teacher = _teacher(real, group, fr, seed, extra)
        if not views:
            views.extend(sequence_views(seqs))
        U, cls = track_pseudo_rows(views, held, teacher)
        student = L.train_shape_model(np.r_[X, U], np.r_[y, cls], L.CLASSES, seed=seed,
                                      sample_weight=np.r_[w, np.full(len(cls), weight)])
        counts = np.bincount(cls, minlength=len(L.CLASSES))
        log(f"selftrain tracks: fold {'+'.join(group)}: {len(cls)} unlabelled views of consistent tracks "
            + str({c: int(k) for c, k in zip(L.CLASSES, counts)}) + f" in {time.time() - t:.0f} s")
        return {d.key: student.predict_proba(scan_shape_features(d)) for d in real if d.fold in group}

    return per_fold_group(real, fr, pred_cache / f"selftrain_tracks_{key}", fit, seed)
