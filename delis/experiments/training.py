"""The models of a fold and their out-of-fold predictions: the PointNet and the shape trees.

Each fold trains a classifier on the other folds' real data (their segments labelled by overlap
with the ground truth and their ground-truth crops as augmentation), the thesis training clusters
and simulated scenes, with one fixed recipe (nothing is chosen on the held-out fold; the epoch is
chosen by early stopping on 15% of the fold's own training objects). The shape model trains on
the other folds' real segments and crops and the thesis's Car, Pedestrian and Cyclist clusters at a
quarter weight (:func:`thesis_shape_rows`).
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import numpy as np

from . import _lib as L
from .folds import kept_out, per_fold_group
from .prepare import Prepared, split_points
from .recipe import FoldRecipe, TrainRecipe


def hard_negatives(d: Prepared) -> np.ndarray:
    """(K,) bool: background segments of the kind most often taken for an object: the size of a
    pedestrian or cyclist (0.8-2.2 m tall, under 2 m long) or of a car (1-2.2 m tall, 2.5-6 m
    long), or, on SemanticKITTI, mostly pole, trunk, traffic sign, vegetation, fence or wall."""
    b = d.boxes.reshape(-1, 7)
    ln, h = np.maximum(b[:, 3], b[:, 4]), b[:, 5]
    sized = ((h >= 0.8) & (h <= 2.2) & (ln < 2.0)) | ((h >= 1.0) & (h <= 2.2) & (ln >= 2.5) & (ln <= 6.0))
    return (d.labels_kind == L.BACKGROUND) & (sized | np.isin(d.semantic, L.SEMANTIC_HARD))


def scan_sets(d: Prepared, rng: np.random.Generator, max_background: int, group: str, hard_repeat: int = 1):
    """(segments ClusterSet, crops ClusterSet) of one prepared scan; hard negatives
    (:func:`hard_negatives`) are listed ``hard_repeat`` times (each gets its own draws)."""
    kind, lab = d.labels_kind, d.labels_label
    pts = split_points(d.cl_points, d.cl_offsets)
    obj = np.flatnonzero(kind == L.OBJECT)
    bg = np.flatnonzero(kind == L.BACKGROUND)
    if max_background and len(bg) > max_background:
        bg = np.sort(rng.choice(bg, max_background, replace=False))
    idx = np.r_[obj, bg].astype(np.int64)
    if hard_repeat > 1:
        hard = np.flatnonzero(hard_negatives(d)[bg])
        idx = np.r_[idx, np.tile(bg[hard], hard_repeat - 1)].astype(np.int64)
    seg = L.ClusterSet([pts[i] for i in idx], lab[idx].astype(np.int64), np.array([group] * len(idx), dtype=object),
                       np.array(["segment"] * len(idx), dtype=object), d.context[idx].astype(np.float32))
    cp = split_points(d.crop_points, d.crop_offsets)
    crops = L.ClusterSet(cp, d.crop_class.astype(np.int64), np.array([group] * len(cp), dtype=object),
                         np.array(["gt"] * len(cp), dtype=object), d.crop_context.astype(np.float32))
    return seg, crops


def training_set(real, sim, hold_out: set[str], sources: set[str], thesis, r: TrainRecipe):
    """The PointNet's training set (ClusterSet) of a fold: the sources' data outside ``hold_out``."""
    rng = np.random.default_rng(r.seed)
    parts = []
    for d in real:
        if d.fold in hold_out:
            continue
        seg, crops = scan_sets(d, rng, r.max_background, f"{d.source}:{d.frame}", r.hard_repeat)
        if "real" in sources:
            parts.append(seg)
        if "crops" in sources:
            parts.append(crops)
    if "sim" in sources:
        for d in sim:
            seg, crops = scan_sets(d, rng, r.sim_background, f"sim:{d.frame}")
            parts += [seg, crops]
    if "thesis" in sources:
        parts.append(thesis)
    return L.ClusterSet.concat(parts)


def train_fold(train, r: TrainRecipe, threads: int = 1, validation=None, progress: bool = False, log=None):
    """(model, history) of a PointNet trained on ``train`` with recipe ``r``."""
    mcfg = L.PointNetConfig(n_classes=len(L.CLASSES), width=r.width, tnet_width=r.tnet_width,
                            context_features=L.N_CONTEXT if r.context else 0)
    tcfg = L.TrainConfig(epochs=r.epochs, patience=r.patience, threads=threads, seed=r.seed)
    return L.train_model(train, validation, mcfg, tcfg, progress=progress, log=log)


def predict(model, d: Prepared) -> np.ndarray:
    """Class probabilities (K, 4) of a prepared scan's clusters (no Misc prior)."""
    import torch

    raw = d.raw_points
    if len(raw) == 0:
        return np.zeros((0, 4), np.float32)
    x, e = L.inputs_from_raw(raw)
    net = L.FastPointNet(model)
    c = torch.from_numpy(d.context.astype(np.float32)) if model.cfg.context_features else None
    logits = net(torch.from_numpy(x), torch.from_numpy(e), c) if c is not None else net(torch.from_numpy(x),
                                                                                          torch.from_numpy(e))
    return torch.softmax(logits, 1).numpy()


def scenes_digest(sim) -> str:
    """A short digest of the prepared simulated scenes' segments (their bytes), for cache keys."""
    return hashlib.sha1(b"".join(np.ascontiguousarray(d.raw_points).tobytes() for d in sim)).hexdigest()[:10]


def run_lodo(real, sim, thesis, sources: set[str], r: TrainRecipe, fr: FoldRecipe, stage: str, pred_cache: Path,
             tag: str, log=None) -> dict[str, np.ndarray]:
    """{source/frame: probs} for every real scan, each from the PointNet of its own fold."""
    log = log or (lambda m: None)
    rec = r.as_dict() | ({"train_drives": fr.train_drives} if fr.train_drives else {})
    # the simulated scenes trained on are part of the key: their segments' bytes
    scenes = scenes_digest(sim) if "sim" in sources and sim else ""
    # and so are the folds there are to train on (the locked drive is one of them, or not)
    key = hashlib.sha1(json.dumps({"r": rec, "s": sorted(sources), "g": fr.group_folds, "stage": stage,
                                   "folds": sorted({d.fold for d in real})}
                                  | ({"sim": scenes} if scenes else {}), sort_keys=True).encode()).hexdigest()[:10]

    def fit(group):
        t = time.time()
        train = training_set(real, sim, kept_out(real, group, fr.train_drives, r.seed), sources, thesis, r)
        model, hist = train_fold(train, r)
        log(f"{tag}: fold {'+'.join(group)}: trained on {len(train)} objects {train.class_counts()} "
            f"({hist['epochs_run']} epochs, best {hist['best_epoch'] + 1}) in {time.time() - t:.0f} s")
        return {d.key: predict(model, d) for d in real if d.fold in group}

    return per_fold_group(real, fr, pred_cache / f"{tag}_{key}", fit, r.seed)


def scan_shape_features(d: Prepared) -> np.ndarray:
    """(K, F) shape-model features of a prepared scan's segments (:func:`delis.classify.shape.shape_features`)."""
    return L.shape_features(d.boxes, d.n_points, d.context, d.centroids, d.raw_points)


def crop_shape_features(d: Prepared) -> np.ndarray:
    """(M, F) shape-model features of a prepared scan's ground-truth crops (their points inside
    each labelled box, ground removed, with their scan context), resampled and boxed as the
    pipeline does its segments (:func:`delis.train.shape.point_set_features`)."""
    return L.point_set_features(d.crop_points, np.diff(d.crop_offsets), d.crop_context)


#: The thesis clusters of these classes also train the shape model (:func:`thesis_shape_rows`),
#: each weighing THESIS_SHAPE_WEIGHT against a real segment or crop. They are real KITTI objects, but
#: fixed 128-point draws of nearer, fuller views, without a scan (their context, height above the
#: sensor and point count are missing); the trees would otherwise see 15-40 real pedestrians a fold.
#: The thesis's Misc is left out: it holds vans and trucks, not background, and taught the trees that
#: a tall car is Misc (KITTI counts neither answer for a van). Chosen among four variants on these
#: folds (docs/results, "Real scans, leave one drive out").
THESIS_SHAPE_CLASSES = ("Car", "Pedestrian", "Cyclist")
THESIS_SHAPE_WEIGHT = 0.25


def thesis_shape_rows(thesis):
    """(X, y, w) of the thesis clusters that train the shape model (:data:`THESIS_SHAPE_CLASSES`),
    or None without them."""
    if thesis is None:
        return None
    keep = np.isin(thesis.labels, [L.CLASSES.index(c) for c in THESIS_SHAPE_CLASSES])
    X = L.cluster_file_features([p for p, k in zip(thesis.points, keep) if k])
    y = np.asarray(thesis.labels, np.int64)[keep]
    return X, y, np.full(len(y), THESIS_SHAPE_WEIGHT)


def shape_training(real, hold_out: set[str], crops: bool = True, extra=None):
    """Features, labels and weights (X, y, w) of what trains the shape model: the object and
    background segments of the real scans outside ``hold_out`` (:mod:`delis.evaluate.labelling`),
    every one of them, with ``crops`` their ground-truth crops (the labelled objects whole, as
    augmentation: about one crop per object segment, and the objects the segmentation splits or
    merges), each of weight 1, and the rows ``extra`` (X, y, w) (:func:`thesis_shape_rows`)."""
    X, y = [], []
    for d in real:
        if d.fold in hold_out:
            continue
        keep = np.isin(d.labels_kind, (L.OBJECT, L.BACKGROUND)) & (d.labels_label >= 0)
        X.append(scan_shape_features(d)[keep])
        y.append(d.labels_label[keep])
        if crops and len(d.crop_class):
            X.append(crop_shape_features(d))
            y.append(d.crop_class.astype(np.int64))
    w = [np.ones(sum(len(v) for v in y))]
    if extra is not None:
        X.append(extra[0]), y.append(extra[1]), w.append(extra[2])
    return np.concatenate(X), np.concatenate(y), np.concatenate(w)


def run_shape_lodo(real, fr: FoldRecipe, seed: int, stage: str, pred_cache: Path, thesis=None,
                   log=None) -> dict[str, np.ndarray]:
    """{source/frame: shape-model probabilities} for every real scan, each from trees trained on
    the real segments of the other folds (the fold groups of :func:`run_lodo`) and the thesis
    clusters (:func:`thesis_shape_rows`; None: without)."""
    log = log or (lambda m: None)
    extra = thesis_shape_rows(thesis)
    spec = {"p": L.SHAPE_PARAMS, "f": L.SHAPE_FEATURES, "g": fr.group_folds, "seed": seed, "stage": stage,
            "crops": True, "folds": sorted({d.fold for d in real})}
    if fr.train_drives:
        spec["train_drives"] = fr.train_drives
    if extra is not None:
        spec["thesis"] = [THESIS_SHAPE_CLASSES, THESIS_SHAPE_WEIGHT]
    key = hashlib.sha1(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:10]

    def fit(group):
        t = time.time()
        X, y, w = shape_training(real, kept_out(real, group, fr.train_drives, seed), extra=extra)
        model = L.train_shape_model(X, y, L.CLASSES, seed=seed, sample_weight=w)
        log(f"shape: fold {'+'.join(group)}: trained on {model.meta['trained_on']} in {time.time() - t:.0f} s")
        return {d.key: model.predict_proba(scan_shape_features(d)) for d in real if d.fold in group}

    return per_fold_group(real, fr, pred_cache / f"shape_{key}", fit, seed)
