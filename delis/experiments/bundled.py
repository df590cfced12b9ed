"""Rebuilding the bundled models from their recipes (scripts/build/train_bundled.py, train_shape.py).

:func:`train_pointnet` trains delis/classify/weights/delis_pointnet.pt (and its numpy export) on every
labelled real scan, the thesis training clusters and simulated scenes, as eval_real's folds do but
on all of them (:class:`~.recipe.BundledRecipe`); :func:`train_shape` trains shape_gb.npz
(:class:`~.recipe.ShapeRecipe`, whose ``pointnet_weight`` it records). Both write their recipe and
inputs into the file's metadata (:func:`.bundle.provenance`). :func:`source_sets` and
:func:`repeat_misc` are the earlier, crop-based training data (scripts/eval/ablation.py).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

from . import _lib as L
from .bundle import provenance
from .data import clusters_dir, data_root, real_scans
from .prepare import load_prepared, prepare_sim, stage_key
from .recipe import BundledRecipe, ShapeRecipe
from .training import (
    THESIS_SHAPE_CLASSES,
    THESIS_SHAPE_WEIGHT,
    shape_training,
    thesis_shape_rows,
    train_fold,
    training_set,
)

WEIGHTS = Path(__file__).resolve().parents[1] / "classify" / "weights"


def log(msg: str) -> None:
    print(f"[bundled] {msg}", file=sys.stderr, flush=True)


def _inputs(root) -> dict:
    r = data_root(root)
    return {"kitti": r, "thesis_train": clusters_dir(root) / "train.npz"}


def train_pointnet(recipe: BundledRecipe, out: str | os.PathLike, command: str, root=None, cache: Path | None = None,
                   sim_dir: Path | None = None) -> dict:
    """Train the bundled PointNet to ``out`` (and ``out`` with .npz, its numpy export); returns the summary."""
    import torch

    from .eval_real import default_cache, default_sim_dir

    torch.set_num_threads(recipe.threads)
    tr = recipe.train
    tfile = clusters_dir(root) / "train.npz"
    if not tfile.exists():
        raise L.DelisError("missing: the bundled model trains on the thesis clusters", tfile)
    t0 = time.time()
    pcfg = L.PipelineConfig()
    key = stage_key(pcfg)
    cache = Path(cache or default_cache()) / key
    real = load_prepared(real_scans(root, recipe.raw_step), cache / "real", pcfg, 20, "real", log)
    sim = prepare_sim(Path(sim_dir or default_sim_dir()), tr.sim_scenes, tr.sim_seed, cache, pcfg, 20, log)
    thesis = L.load_cluster_file(tfile)
    full = training_set(real, sim, set(), set(tr.sources), thesis, tr)
    # early-stopping split first (15% of every class, by object), then the thesis repeat on the
    # training part only, so no copy of a training cluster sits in the early-stopping set
    train, inner = L.split_train_val(full, 0.15, tr.seed)
    if recipe.thesis_repeat > 1:
        th = np.flatnonzero(train.kinds == "cluster")
        train = train.subset(np.r_[np.arange(len(train)), np.tile(th, recipe.thesis_repeat - 1)])
    counts = {k: {c: int(((full.kinds == k) & (full.labels == i)).sum()) for i, c in enumerate(L.CLASSES)}
              for k in sorted(set(full.kinds))}
    log(f"training on {len(train)} objects {train.class_counts()} (by kind {counts})")
    t1 = time.time()
    model, hist = train_fold(train, tr, threads=recipe.threads, validation=inner, progress=True, log=log)
    train_s = time.time() - t1
    val = L.load_cluster_file(clusters_dir(root) / "val.npz")
    fig, fig0, inner_figs = _figures(model, val, inner, recipe.misc_bias)
    log("early-stopping set (training data), with the Misc prior: " + ", ".join(
        f"{k} {100 * v['accuracy']:.1f}%" for k, v in inner_figs.items()))
    meta = {"script": "scripts/build/train_bundled.py",
            "data": {"counts_by_kind": counts, "real_scans": len(real), "sim_scans": len(sim),
                     "segmentation_key": key},
            "val": "delis_clusters/val.npz", "val_figures": fig, "val_figures_without_misc_bias": fig0,
            "best_epoch": hist["best_epoch"], "epochs_run": hist["epochs_run"],
            "selection": "early stopping on 15% of the training objects; thesis val not used",
            "inner_figures": inner_figs, "train_seconds": round(train_s, 1), "torch_threads": recipe.threads,
            "max_background": tr.max_background, "sim_background": tr.sim_background,
            "thesis_repeat": recipe.thesis_repeat, "hard_repeat": tr.hard_repeat, "misc_logit_bias": recipe.misc_bias,
            "context_features": list(L.CONTEXT_NAMES) if tr.context else [],
            "parameters": L.count_parameters(model), "train_config": hist["config"],
            "provenance": provenance(recipe, _inputs(root), command, data_root(root).parent,
                                     {"stage_key": key})}
    L.save_checkpoint(out, model, L.CLASSES, 128, meta=meta)
    L.save_export(Path(out).with_suffix(".npz"), out)
    return {"out": str(out), "size_bytes": os.path.getsize(out), "parameters": meta["parameters"],
            "val_accuracy": fig["accuracy"], "val_per_class": fig["per_class"], "confusion": fig["confusion"],
            "val_accuracy_without_misc_bias": fig0["accuracy"], "inner_accuracy":
            {k: v["accuracy"] for k, v in inner_figs.items()}, "best_epoch": hist["best_epoch"] + 1,
            "epochs_run": hist["epochs_run"], "train_seconds": round(train_s, 1),
            "total_seconds": round(time.time() - t0, 1), "data": meta["data"]}


def _figures(model, val, inner, misc_bias: float):
    """(thesis val figures with the Misc prior, without, {kind: early-stopping set figures})."""
    import torch

    def logits(cs, context: bool):
        x, e = L.make_inputs(cs.points, 128, np.random.default_rng(0))
        c = torch.from_numpy(cs.context_or_missing()) if context else None
        with torch.no_grad():
            return model(torch.from_numpy(x), torch.from_numpy(e), c)[0]

    misc = L.CLASSES.index("Misc")
    inner_figs = {}
    for k in ("cluster", "segment", "gt"):
        if (inner.kinds == k).any():
            cs = inner.subset(np.flatnonzero(inner.kinds == k))
            lg = logits(cs, bool(model.cfg.context_features))
            lg[:, misc] += misc_bias
            inner_figs[k] = L.classification_figures(cs.labels, lg.argmax(1).numpy())
    lg = logits(val, False)  # no scan: context missing
    fig0 = L.classification_figures(val.labels, lg.argmax(1).numpy())
    lg[:, misc] += misc_bias
    return L.classification_figures(val.labels, lg.argmax(1).numpy()), fig0, inner_figs


def train_shape(recipe: ShapeRecipe, out: str | os.PathLike, command: str, root=None,
                cache: Path | None = None) -> dict:
    """Train the bundled shape model to ``out``; its meta records the recipe (``pointnet_weight``
    included, from the recipe, never from a cache). Returns the model's meta."""
    from .eval_real import default_cache

    t0 = time.time()
    pcfg = L.PipelineConfig()
    key = stage_key(pcfg)
    real = load_prepared(real_scans(root, recipe.raw_step), Path(cache or default_cache()) / key / "real", pcfg,
                         recipe.min_points, "real", log)
    tfile = clusters_dir(root) / "train.npz"
    if not tfile.exists():
        raise L.DelisError("missing: the bundled trees train on the thesis clusters too", tfile)
    X, y, w = shape_training(real, set(), extra=thesis_shape_rows(L.load_cluster_file(tfile)))
    meta = {"command": command, "scans": len(real), "folds": sorted({d.fold for d in real}), "stage_key": key,
            "misc_logit_bias": float(recipe.misc_bias),
            "thesis_clusters": {"file": "delis_clusters/train.npz", "classes": list(THESIS_SHAPE_CLASSES),
                                "weight": THESIS_SHAPE_WEIGHT, "count": int((w != 1).sum())},
            "pointnet_weight": {"near": float(recipe.pointnet_weight[0]), "far": float(recipe.pointnet_weight[1]),
                                "near_range": float(recipe.near_range)},
            "provenance": provenance(recipe, _inputs(root), command, data_root(root).parent)}
    model = L.train_shape_model(X, y, L.CLASSES, seed=recipe.seed, meta=meta, sample_weight=w)
    model.save(out)
    log(f"shape model: {len(real)} scans, {model.meta['trained_on']}, {len(model.arrays['roots'])} trees, "
        f"{len(model.arrays['feature'])} nodes -> {out} ({time.time() - t0:.0f} s)")
    return model.meta


def ensure_sim(sim_dir: Path, scenes: int = 40, seed: int = 100) -> Path:
    """The simulated KITTI folder, generated (deterministically) if it is not there."""
    velo = sim_dir / "velodyne"
    if not (velo.is_dir() and len(list(velo.glob("*.bin"))) >= scenes):
        log(f"simulating {scenes} scenes (seed {seed}) into {sim_dir}")
        L.simulate(str(sim_dir), scenes, seed, overwrite=True, progress=True)
    return sim_dir


def source_sets(cache: Path, sim_dir: Path | None, root=None, kitti: bool = True, background: bool = True,
                max_background: int = 30) -> dict:
    """name -> ClusterSet for every crop-based training source, cached as npz in ``cache``.
    ``max_background``: background segments kept per frame (as Misc)."""
    cache.mkdir(parents=True, exist_ok=True)
    out = {"thesis_train": L.load_cluster_file(clusters_dir(root) / "train.npz")}
    specs = []
    objects = data_root(root) / "object" / "training"
    if kitti and objects.exists():
        specs.append(("kitti", objects))
    if sim_dir is not None:
        specs.append(("sim", sim_dir))
    for name, folder in specs:
        tag = ("_bg" + (str(max_background) if max_background != 30 else "")) if background else ""
        f = cache / f"{name}{tag}.npz"
        if f.exists():
            out[name] = L.ClusterSet.load(f)
        else:
            t = time.time()
            out[name] = L.load_data([str(folder)], background=background, max_background=max_background, seed=0)
            out[name].save(f)
            log(f"{name}: {len(out[name])} objects from {folder} in {time.time() - t:.0f} s")
    return out


def repeat_misc(clusters, times: int):
    """``clusters`` with every Misc object listed ``times`` times (1: unchanged): the thesis's Misc
    objects are real vans and trucks, the ones that border on Car; repeating them shifts the Misc
    class's share of the (class-weighted) loss towards the large vehicles."""
    if times <= 1:
        return clusters
    misc = np.flatnonzero(clusters.labels == L.CLASSES.index("Misc"))
    return clusters.subset(np.concatenate([np.arange(len(clusters))] + [misc] * (times - 1)))
