"""Tracking held out: ``delis track`` on each labelled sequence, with models that never saw its place.

eval_real's folds give every 5th scan of a sequence its held-out probabilities; a tracker needs
every scan. For each fold that holds a sequence (the raw drive, each tracking sequence),
:func:`fold_models` trains the fold's PointNet and trees as eval_real's fold does (the same
training set, recipe and seed: :func:`.training.training_set`, :func:`.training.shape_training`),
checks them against eval_real's cached predictions of the fold's scans, and writes them as a
checkpoint and a shape-model file that ``delis track --model`` reads, with the combination's
PointNet weight and Misc prior that eval_real's rules chose for that fold on the *other* folds
(:func:`.selection.nested_weights`, :func:`.selection.nested_prior`). The sequences are then
tracked by the command itself and scored by :func:`delis.evaluate.tracking.evaluate_tracking`
(what ``delis eval`` prints), so the figures are those of the shipped code path.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..evaluate.tracking import false_alarm_cells, naming_cells
from . import _lib as L
from .data import Layout, data_root
from .folds import kept_out
from .training import (predict, scan_shape_features, scenes_digest, shape_training, thesis_shape_rows, train_fold,
                       training_set)


def sequence_inputs(real, root=None) -> dict[str, list[str]]:
    """{fold: the ``delis track`` inputs of its sequences}: the raw drive's folder, and
    ``tracking/training#SSSS`` for each tracking sequence, of the prepared scans ``real``."""
    lay = Layout(data_root(root))
    out: dict[str, list[str]] = {}
    for d in real:
        if d.source == "raw":
            name = str(lay.raw)
        elif d.source == "tracking":
            name = f"{lay.tracking}#{d.dataset.sequence_of(d.index)}"
        else:
            continue
        if name not in out.setdefault(d.fold, []):
            out[d.fold].append(name)
    return {f: sorted(v) for f, v in sorted(out.items())}


@dataclass(frozen=True)
class FoldModels:
    """A fold's files for ``delis track --model``: the checkpoint (its meta names the trees beside
    it) and how far their predictions of the fold's scans are from eval_real's cached ones."""

    fold: str
    checkpoint: Path
    weights: tuple[float, float]
    prior: float
    pointnet_diff: float
    trees_diff: float


def _largest_diff(pairs) -> float:
    return max((float(np.abs(a - b).max()) for a, b in pairs if len(a)), default=0.0)


def fold_models(data, recipe, sources: set[str], fold: str, weights: tuple[float, float], prior: float,
                probs: dict, shape: dict, folder: Path, log=None) -> FoldModels:
    """Train (or read from ``folder``) fold ``fold``'s PointNet and trees as eval_real's run does,
    with the combination's ``weights`` (near, far) and Misc ``prior`` in the trees' meta; ``probs``
    and ``shape``: eval_real's out-of-fold predictions, which the new models must reproduce."""
    log = log or (lambda m: None)
    real, fr, tr = data.real, recipe.folds, recipe.train
    thesis = data.thesis if "thesis" in sources else None
    spec = {"r": tr.as_dict(), "s": sorted(sources), "stage": data.stage, "folds": sorted({d.fold for d in real}),
            "fold": fold, "w": list(weights), "prior": prior, "p": L.SHAPE_PARAMS, "thesis": thesis is not None,
            "sim": scenes_digest(data.sim) if "sim" in sources else ""}
    key = hashlib.sha1(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:10]
    out = Path(folder) / f"{fold}_{key}"
    ckpt, trees_file, check_file = out / "pointnet.pt", out / "trees.npz", out / "check.json"
    mine = [d for d in real if d.fold == fold]
    if not (ckpt.exists() and trees_file.exists() and check_file.exists()):
        t = time.time()
        held = kept_out(real, [fold], fr.train_drives, tr.seed)
        model, hist = train_fold(training_set(real, data.sim, held, sources, data.thesis, tr), tr)
        X, y, w = shape_training(real, held, extra=thesis_shape_rows(thesis))
        meta = {"held_out_fold": fold, "misc_logit_bias": float(prior),
                "pointnet_weight": {"near": float(weights[0]), "far": float(weights[1]), "near_range": 20.0},
                "made_by": "delis.experiments.heldout_tracking.fold_models"}
        trees = L.train_shape_model(X, y, L.CLASSES, seed=tr.seed, meta=meta, sample_weight=w)
        check = {"pointnet": _largest_diff((predict(model, d), probs[d.key]) for d in mine),
                 "trees": _largest_diff((trees.predict_proba(scan_shape_features(d)), shape[d.key]) for d in mine)}
        out.mkdir(parents=True, exist_ok=True)
        trees.save(trees_file)
        L.save_checkpoint(ckpt, model, L.CLASSES, 128, meta={"held_out_fold": fold, "shape_model": trees_file.name,
                                                             "best_epoch": hist["best_epoch"]})
        L.atomic_write(check_file, lambda f: f.write(json.dumps(check)), overwrite=True, mode="w")
        log(f"tracking: fold {fold}: models in {time.time() - t:.0f} s; largest difference from eval_real's "
            f"predictions: PointNet {check['pointnet']:.2g}, trees {check['trees']:.2g}")
    check = json.loads(check_file.read_text())
    return FoldModels(fold, ckpt, tuple(weights), float(prior), check["pointnet"], check["trees"])


def sequence_models(recipe, data, held, root=None, log=None) -> list[tuple[FoldModels, list[str]]]:
    """[(a fold's models, its sequences' ``delis track`` inputs)] for every fold of eval_real's run
    ``data`` that holds a sequence, with the PointNet weight and Misc prior its rules chose for the
    fold on the other folds; ``held``: the run's held-out predictions (``eval_real.held_out``)."""
    from .selection import nested_prior, nested_weights

    real = data.real
    both, weights, _, _ = nested_weights(real, held.pointnet, held.trees)
    _, priors, _ = nested_prior(real, both)
    return [(fold_models(data, recipe, held.sources, fold, weights[fold], priors[fold], held.pointnet, held.trees,
                         data.cache / "tracking_models", log), inputs)
            for fold, inputs in sequence_inputs(real, root).items()]


def track(models: FoldModels, source: str, out: Path, offline: bool = False, odometry: str = "auto",
          extra: tuple[str, ...] = ()) -> float:
    """Run ``delis track SOURCE --out OUT`` with the fold's models (a fresh ``out``) and the options
    ``extra``; returns its seconds."""
    cmd = [sys.executable, "-m", "delis", "track", source, "--out", str(out), "--no-jsonl", "--model",
           str(models.checkpoint), "--odometry", odometry] + (["--offline"] if offline else []) + list(extra)
    t = time.time()
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if res.returncode:
        raise L.DelisError(f"delis track failed ({res.returncode}): {res.stderr.strip()[-2000:]}", source)
    return time.time() - t


def evaluate(source: str, pred: Path) -> dict:
    """``delis eval``'s tracking report of one sequence's ``delis track`` outputs."""
    return L.evaluate_tracking(source, str(pred))


def sequence_label(source: str) -> str:
    """A sequence's name in the tables: ``raw 0001``, ``tracking 0000``, ..."""
    return f"tracking {source.rsplit('#', 1)[1]}" if "#" in source else "raw " + Path(source).name.split("_")[-2]


def motion_label(source: str, odometry: str = "auto") -> str:
    """Where ``delis track --odometry ODOMETRY`` takes the ego motion of ``source`` from, as the
    command decides it (:func:`delis.track.ego.ego_source`)."""
    from ..io.readers import open_input
    from ..track.ego import ego_source

    kind, _ = ego_source(odometry, open_input(source))
    return "sensor frame" if kind == "none" else kind


def naming_table(rows) -> list[str]:
    """Markdown lines: per sequence, views found and named with single-scan, online and offline track
    naming, and false alarms per scan for each; ``rows``: (name, FoldModels, found_named) with
    :func:`delis.evaluate.tracking.found_and_named`'s dict."""
    out = ["| sequence (ego motion) | fold's weights, prior | scans | views | found | named: single scan | online track "
           "| offline track | false alarms / scan: single | online | offline |", "|---|---|" + "---:|" * 9]
    for name, m, fn in rows:
        out.append(f"| {name} | {m.weights[0]:g} / {m.weights[1]:g}, {m.prior:g} | {fn['scans']} | "
                   f"{naming_cells(fn)} | {false_alarm_cells(fn)} |")
    return out


def sequence_naming(recipe, data, held, root=None, log=None) -> list[tuple[str, FoldModels, dict]]:
    """[(sequence name, its fold's models, found and named)] for every labelled sequence of eval_real's
    run ``data``: one online ``delis track`` run with the fold's models gives the single-scan, online
    and offline namings (:func:`delis.evaluate.tracking.found_and_named`), ego motion as ``auto``."""
    log = log or (lambda m: None)
    rows = []
    with tempfile.TemporaryDirectory(prefix="delis_sequence_naming_") as work:
        for m, inputs in sequence_models(recipe, data, held, root, log):
            for src in inputs:
                out = Path(work) / str(len(rows))
                s = track(m, src, out)
                (rep,) = evaluate(src, out)["sequences"].values()
                rows.append((f"{sequence_label(src)} ({motion_label(src)})", m, rep["found_named"]))
                log(f"tracking: {rows[-1][0]} in {s:.0f} s")
    return rows
