"""What averaging several seeds' PointNets adds to the default chain, held out, and what it costs.

    python scripts/eval/ensemble.py               # docs/results/ensemble.md (~15 min a seed not cached)
    python scripts/eval/eval_real.py --seed 2 --no-results --out /tmp/s2   # fills the cache of one seed

The folds, trees (seed 1), weight and Misc prior rules of scripts/eval/eval_real.py, and its cache.
Each row is the default chain (PointNet weights chosen per fold on the other folds, then the Misc
prior chosen per fold) with the PointNet probabilities of that row: one seed's, or the geometric
mean of the seeds'. The cost: the bundled numpy PointNet's time on the clusters of each object
frame (one thread; a second and third network cost that again).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np

from delis.experiments import _lib as L
from delis.experiments import eval_real as er
from delis.experiments.metrics import evaluate, headline_summary
from delis.experiments.recipe import EvalRecipe
from delis.experiments.report import SUMMARY_HEAD, summary_line
from delis.experiments.selection import default_chain
from delis.experiments.training import run_lodo, run_shape_lodo


def geometric_mean(parts: list[np.ndarray]) -> np.ndarray:
    """(K, C) the normalised geometric mean of several (K, C) probability arrays."""
    logp = np.mean([np.log(np.clip(p, 1e-9, 1.0)) for p in parts], axis=0)
    e = np.exp(logp - logp.max(1, keepdims=True))
    return (e / e.sum(1, keepdims=True)).astype(np.float32)


def pointnet_ms(real) -> float:
    """Median ms of the bundled numpy PointNet on the clusters of each object frame (one thread)."""
    clf = L.Classifier(threads=1, shape_model=False)
    times = []
    for d in real:
        if d.source != "object" or not len(d.raw_points):
            continue
        raw, ctx = np.asarray(d.raw_points, np.float32), d.context.astype(np.float32)
        best = np.inf
        for _ in range(5):
            t = time.perf_counter()
            clf.predict_raw(raw, context=ctx, misc_bias=0.0)
            best = min(best, time.perf_counter() - t)
        times.append(best * 1e3)
    return float(np.median(times))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="1,2,3", help="the PointNet training seeds (comma list; the first alone "
                                                     "is eval_real.py's default)")
    er.add_variant_arguments(ap)
    a = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    seeds = [int(s) for s in a.seeds.split(",")]
    recipe = EvalRecipe()
    data = er.load(recipe, a.data, a.cache)
    sources = er.training_sources(recipe, data)
    real, fr, tr, pred = data.real, recipe.folds, recipe.train, data.cache / "pred"
    per_seed = {s: run_lodo(real, data.sim, data.thesis, sources, dataclasses.replace(tr, seed=s), fr, data.stage,
                            pred, "main", er.log) for s in seeds}
    shape = run_shape_lodo(real, fr, tr.seed, data.stage, pred, data.thesis if "thesis" in sources else None, er.log)
    n_folds = len({d.fold for d in real})
    variants = [(f"seed {s} alone" + (" (the default)" if s == tr.seed else ""), p) for s, p in per_seed.items()]
    variants.append((f"geometric mean of seeds {', '.join(map(str, seeds))}",
                     {k: geometric_mean([per_seed[s][k] for s in seeds]) for k in per_seed[seeds[0]]}))
    lines, summaries = [], []
    for name, probs in variants:
        s = headline_summary(evaluate(real, default_chain(real, probs, shape), 0.0), n_folds)
        lines.append(summary_line(name, s))
        summaries.append(s)
    keep = ("objects", "named", "fa_camera_per_scan", "car_bev_ap_r40")
    # the seeds' spread, which the README's headline shows beside the default seed's figures
    summary = {"default_seed": tr.seed, "seeds": {str(s): {k: summaries[i].get(k) for k in keep}
                                                  for i, s in enumerate(seeds)}}
    ms = pointnet_ms(real)
    body = "\n".join([
        "Held out, leave one place out, every labelled real scan of scripts/eval/eval_real.py, with its trees "
        "(seed 1) and its rules for the PointNet's weight and the Misc prior (each chosen per fold on the other "
        "folds); the PointNet probabilities of each row.", "",
        SUMMARY_HEAD.format(what="PointNet"), *lines, "",
        f"The bundled numpy PointNet takes {ms:.1f} ms on an object frame's clusters (median of "
        f"{sum(d.source == 'object' for d in real)} frames, one thread, best of 5): each network more adds that "
        "to a scan."])
    er.report_variant(a, data, "ensemble", "Several PointNets averaged, held out", body,
                      "scripts/eval/ensemble.py", argv, summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
