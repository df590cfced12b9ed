"""The leave-one-place-out evaluation of delis on every labelled real scan (:func:`run`).

Folds: one per place (a raw drive, or the drives that see one place; :mod:`.data`): the KITTI
object frames grouped by the raw drive their SOURCES.md lists, every ``raw_step``-th scan of the
raw drive 2011_09_26_drive_0001 (objects counted per view and per track), and the SemanticKITTI
sequence 00 (one fold, labelled all round). Each fold's PointNet and shape model train on the
other folds (:mod:`.training`); the combination's weights and the Misc prior are chosen per fold on
the other folds (:mod:`.selection`); the figures are :mod:`.metrics`'; the records
:class:`.records.OOFRecords` (``oof_clusters.npz``) and every figure printed (``report.json``) go
to ``out``. Preparation, and each fold group's predictions per recipe, are cached under ``cache``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from . import _lib as L
from .data import LOCKED_DRIVES, cache_dir, clusters_dir, data_root, locked_folds, real_scans
from .heldout_tracking import naming_table, sequence_naming
from .metrics import evaluate, headline_summary, summary_row
from .prepare import load_prepared, prepare_sim, simulator_key, stage_key
from .recipe import EvalRecipe
from .records import OOFRecords
from .report import command_line, pct, tables, write_results
from .selection import FA_BUDGET, NEAR_RANGE, PRIOR_GRID, WEIGHT_GRID, nested_prior, nested_weights, scan_weights
from .training import run_lodo, run_shape_lodo


def log(msg: str) -> None:
    print(f"[eval_real] {msg}", file=sys.stderr, flush=True)


def default_cache() -> Path:
    return cache_dir("eval_real") / "cache"


def default_sim_dir() -> Path:
    """``~/.cache/delis/eval_real/sim_<simulator_key>``: scenes of this simulator."""
    return cache_dir("eval_real") / f"sim_{simulator_key()}"


def default_out(recipe: EvalRecipe) -> Path:
    """``~/.cache/delis/eval_real`` (its ``train_drives_K/`` for a learning-curve run)."""
    k = recipe.folds.train_drives
    return cache_dir("eval_real") / (f"train_drives_{k}" if k else "")


@dataclasses.dataclass
class Loaded:
    """The data of a run: the prepared real and simulated scans, the thesis clusters (or None)."""

    real: list
    sim: list
    thesis: object
    stage: str
    cache: Path


def load(recipe: EvalRecipe, root=None, cache: Path | None = None, sim_dir: Path | None = None) -> Loaded:
    """Prepare (or read from the cache) every real scan of the data root and the simulated scenes."""
    pcfg = L.PipelineConfig()
    key = stage_key(pcfg)
    cache = Path(cache or default_cache()) / key
    cache.mkdir(parents=True, exist_ok=True)
    fr, tr = recipe.folds, recipe.train
    locked = "in" if recipe.report_locked else "out"
    real = load_prepared(real_scans(root, fr.raw_step, fr.by, log, locked=locked), cache / "real", pcfg,
                         fr.min_points, "real", log)
    sim = prepare_sim(Path(sim_dir or default_sim_dir()), tr.sim_scenes, tr.sim_seed, cache, pcfg, fr.min_points, log)
    tfile = clusters_dir(root) / "train.npz"
    thesis = L.load_cluster_file(tfile) if tfile.exists() else None
    if thesis is None:
        log(f"{tfile} missing: the thesis clusters are left out")
    log(f"{len(real)} real scans in {len({d.fold for d in real})} folds, {len(sim)} simulated scans")
    return Loaded(real, sim, thesis, key, cache)


def training_sources(recipe: EvalRecipe, data: Loaded) -> set[str]:
    """The recipe's training sources that the data has (the thesis clusters may be missing)."""
    return set(recipe.train.sources) - (set() if data.thesis is not None else {"thesis"})


def add_variant_arguments(ap) -> None:
    """The options of every script that compares variants on this run's folds (an argparse parser)."""
    ap.add_argument("--data", default=None, help="the shared KITTI folder (default: $DELIS_DATA, ../shared/kitti)")
    ap.add_argument("--cache", default=None, help="eval_real's cache")
    ap.add_argument("--results", default=None, help="folder of the result file [docs/results]")
    ap.add_argument("--no-results", action="store_true")


@dataclasses.dataclass
class Predictions:
    """The default run's held-out predictions ({source/frame: probabilities}), from its cache: the
    training sources, the thesis clusters the trees train on (or None), the PointNet's, the trees'."""

    sources: set
    thesis: object
    pointnet: dict
    trees: dict


def held_out(recipe: EvalRecipe, data: Loaded) -> Predictions:
    """The PointNet's and the trees' out-of-fold predictions of :func:`main_run` (one torch thread)."""
    import torch

    torch.set_num_threads(1)
    sources = training_sources(recipe, data)
    thesis = data.thesis if "thesis" in sources else None
    fr, tr, pred = recipe.folds, recipe.train, data.cache / "pred"
    probs = run_lodo(data.real, data.sim, data.thesis, sources, tr, fr, data.stage, pred, "main", log)
    shape = run_shape_lodo(data.real, fr, tr.seed, data.stage, pred, thesis, log)
    return Predictions(sources, thesis, probs, shape)


@dataclasses.dataclass
class Variant:
    """What a script that compares variants on this run's folds starts from: its parsed options,
    the default recipe, the run's data and its held-out predictions."""

    options: object
    recipe: EvalRecipe
    data: Loaded
    held: Predictions


def open_variant(doc: str, argv=None, extra=None) -> Variant:
    """Parse a variant script's options (:func:`add_variant_arguments`, and those ``extra(parser)``
    adds), then load the default run's data and held-out predictions (from eval_real's cache)."""
    import argparse

    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_variant_arguments(ap)
    if extra is not None:
        extra(ap)
    options = ap.parse_args(argv)
    recipe = EvalRecipe()
    data = load(recipe, options.data, options.cache)
    return Variant(options, recipe, data, held_out(recipe, data))


def report_variant(options, data: Loaded, name: str, title: str, body: str, script: str, argv,
                   summary: dict | None = None) -> Path | None:
    """Print ``body``, the tables of a script that compares variants on this run's folds, and unless
    ``options.no_results`` (the options of :func:`add_variant_arguments`) write it to
    <options.results>/<name>.md (default docs/results/), headed by its command, the data it read
    (scans, folds, stage key) and the date, with ``summary`` in <name>.json when given. Returns the
    file written, or None."""
    print(body)
    if options.no_results:
        return None
    folds = len({d.fold for d in data.real})
    line = f"{data_root(options.data)} ({len(data.real)} real scans in {folds} folds; stage key {data.stage})"
    md = write_results(name, title, body, command_line(script, argv), line, summary, folder=options.results)
    log(f"tables in {md}")
    return md


def run(recipe: EvalRecipe, command: str, root=None, cache: Path | None = None, out: Path | None = None,
        sim_dir: Path | None = None, emit=print) -> dict:
    """Run the evaluation (or, with ``recipe.ablation``, the ablation): the tables go to ``emit``
    (markdown, one block a call), the records and report.json (ablation.json) to ``out``.
    Returns the report (with ``markdown``: everything emitted)."""
    import torch

    torch.set_num_threads(1)
    shown: list[str] = []

    def say(text: str) -> None:
        shown.append(text)
        emit(text)

    t0 = time.time()
    data = load(recipe, root, cache, sim_dir)
    sources = training_sources(recipe, data)
    out = Path(out) if out else default_out(recipe)
    out.mkdir(parents=True, exist_ok=True)
    headline = None
    if recipe.ablation:
        report = ablation(data, recipe, command, say)
        name = "ablation.json"
    else:
        shut = locked_folds({d.drive: d.fold for d in data.real}) if recipe.report_locked else set()
        rest = dataclasses.replace(data, real=[d for d in data.real if d.fold not in shut])
        report, headline = main_run(rest, recipe, sources, command, say, out, root)
        if recipe.report_locked:
            report["locked"] = locked_run(data, rest, recipe, sources, report, say)
            if headline is not None:  # the README shows it beside the held-out figures
                headline["locked"] = {"folds": report["locked"]["folds"], "scans": report["locked"]["scans"]} | {
                    k: report["locked"][k]["summary"] for k in ("fold", "bundled") if k in report["locked"]}
        name = "report.json"
    report["seconds"] = round(time.time() - t0, 1)
    text = json.dumps(report, indent=1, default=str)
    L.atomic_write(out / name, lambda f: f.write(text), overwrite=True, mode="w")
    log(f"done in {time.time() - t0:.0f} s; " + (f"records in {out / 'oof_clusters.npz'}" if not recipe.ablation
                                                 else f"{out / name}"))
    report["markdown"] = "\n".join(shown)
    report["headline"] = headline  # the default's figures, for the README (not in report.json)
    report["scans"] = len(data.real)
    return report


def main_run(data: Loaded, recipe: EvalRecipe, sources: set[str], command: str, say, out: Path, root=None) -> dict:
    real, fr, tr = data.real, recipe.folds, recipe.train
    pred = data.cache / "pred"
    probs = run_lodo(real, data.sim, data.thesis, sources, tr, fr, data.stage, pred, "main", log)
    report = {"command": command, "recipe": recipe.as_dict(), "sources": sorted(sources),
              "folds": sorted({d.fold for d in real}), "stage_key": data.stage}
    shape = weights = None
    runs = [("pointnet", "PointNet alone", probs)]
    headline = headline_summary(evaluate(real, probs, recipe.misc_bias[0]), len({d.fold for d in real if d.key in probs}))
    if recipe.shape:
        shape = run_shape_lodo(real, fr, tr.seed, data.stage, pred, data.thesis if "thesis" in sources else None, log)
        both, chosen_w, overall_w, weights = nested_weights(real, probs, shape)
        report["weights"] = {"per_fold": chosen_w, "all_folds": overall_w, "grid": WEIGHT_GRID,
                             "near_range": NEAR_RANGE}
        equal = {k: L.combine(p, shape[k]) for k, p in probs.items() if k in shape}
        say(f"\nPointNet weight in the combination (near {NEAR_RANGE:g} m, far), chosen per fold on the other "
            f"folds: " + ", ".join(f"{f} {w}" for f, w in chosen_w.items()) + f"; chosen on all the folds together (what delis run uses): {overall_w}")
        runs = [("combined", "PointNet and shape model, weights by range chosen per fold on the other folds "
                             "(the default)", both),
                ("combined_equal", "PointNet and shape model, plain geometric mean", equal)] + runs
    for name, title, pr in runs:
        report[name] = {}
        for mb in recipe.misc_bias:
            rep = evaluate(real, pr, mb)
            say(f"\n### {title}, all sources, leave-one-drive-out, Misc prior {mb}\n")
            say(tables(rep))
            report[name][str(mb)] = {k: v for k, v in rep.items() if k != "objects"} | {"summary": summary_row(rep)}
        if name == "combined":
            nested, chosen, overall = nested_prior(real, pr)
            rep = evaluate(real, nested, 0.0)
            headline = headline_summary(rep, len({d.fold for d in real if d.key in nested}))
            say(f"\n### {title}, all sources, leave-one-drive-out, Misc prior chosen per fold on the other "
                f"folds (the lowest of {PRIOR_GRID[0]}..{PRIOR_GRID[-1]} with false alarms per scan within "
                f"{FA_BUDGET}; chosen on all the folds together, what delis run uses: {overall})\n")
            say("priors per fold: " + ", ".join(f"{f} {b}" for f, b in chosen.items()) + "\n")
            say(tables(rep, prior="chosen per fold (above)"))
            report[name]["nested"] = {k: v for k, v in rep.items() if k != "objects"} | {
                "summary": summary_row(rep), "priors": chosen, "prior_all_folds": overall,
                "grid": PRIOR_GRID, "budget": FA_BUDGET}
    if recipe.tracking and recipe.shape and not fr.group_folds:
        report["tracking"] = tracking_run(data, recipe, Predictions(sources, data.thesis if "thesis" in sources else None,
                                                                     probs, shape), root, say)
    OOFRecords.from_prepared(real, probs, shape, weights).save(out / "oof_clusters.npz")
    return report, headline


def tracking_run(data: Loaded, recipe: EvalRecipe, held: Predictions, root, say) -> dict:
    """Every labelled sequence of the run's folds, tracked scan by scan by ``delis track`` with its
    fold's PointNet and trees (:func:`.heldout_tracking.sequence_naming`): views found and named by
    the scan alone, by the track online and by the track offline, side by side."""
    rows = sequence_naming(recipe, data, held, root, log)
    if not rows:
        return {}
    say("\n### Sequences: every scan tracked by `delis track` with its fold's models, weights and prior (online; "
        "the offline naming from the same tracks)\n")
    say("The online rule's two settings (`TrackConfig.keep_prob`, `keep_floor`) were chosen on these sequences "
        "together, so its column is in sample; held out, each sequence's rule chosen on the other two: "
        "online_rules.md.\n")
    say("\n".join(naming_table(rows)))
    return {name: {"fold": m.fold, "weights": list(m.weights), "prior": m.prior, "found_named": fn}
            for name, m, fn in rows}


def locked_run(data: Loaded, rest: Loaded, recipe: EvalRecipe, sources: set[str], report: dict, say) -> dict:
    """The locked drive's figures (:data:`delis.experiments.data.LOCKED_DRIVES`), once: its fold's
    PointNet and trees trained on every other fold, with the combination's weights and the Misc
    prior chosen on all of them (``report``'s "on every fold" choices of :func:`main_run`), and the
    bundled models with their defaults, which never trained on it."""
    real, fr, tr = data.real, recipe.folds, recipe.train
    shut = sorted({d.fold for d in real} - {d.fold for d in rest.real})
    if not shut:
        raise L.DelisError("no scan of the locked drives (" + ", ".join(LOCKED_DRIVES) + ") in the data", data_root())
    locked = [d for d in real if d.fold in shut]
    only = dataclasses.replace(fr, folds=tuple(shut))
    pred = data.cache / "pred"
    probs = run_lodo(real, data.sim, data.thesis, sources, tr, only, data.stage, pred, "main", log)
    out: dict = {"folds": shut, "scans": len(locked)}
    runs = []
    if recipe.shape:
        shape = run_shape_lodo(real, only, tr.seed, data.stage, pred, data.thesis if "thesis" in sources else None, log)
        w = tuple(report["weights"]["all_folds"])
        prior = report["combined"]["nested"]["prior_all_folds"]
        mine = {d.key: L.with_misc_prior(L.combine(probs[d.key], shape[d.key], scan_weights(d, *w)), L.CLASSES, prior)
                for d in locked}
        runs.append(("fold", f"the recipe's PointNet and trees trained on the other {len(rest.real)} scans, weights "
                             f"{w} and Misc prior {prior} chosen on them", mine))
    else:
        runs.append(("fold", "the recipe's PointNet trained on the other scans", probs))
    clf = L.Classifier(threads=1)
    bundled = {}
    for d in locked:
        segs = L.segment_scan(d.scan(), L.PipelineConfig())
        if len(segs) != len(d.boxes):
            raise L.DelisError(f"the default pipeline gives {len(segs)} clusters, the prepared scan "
                               f"{len(d.boxes)}: a stale cache", d.key)
        bundled[d.key] = clf.predict_segments(segs) if len(segs) else np.zeros((0, len(L.CLASSES)))
    runs.append(("bundled", f"the bundled models and their defaults (Misc prior {clf.misc_bias:g}), trained "
                            f"before the drive arrived", bundled))
    for name, title, pr in runs:
        rep = evaluate(locked, pr, 0.0)
        say(f"\n### The locked drive ({', '.join(shut)}; {len(locked)} scans), left out of every choice: {title}\n")
        say(tables(rep, prior="as chosen (above)"))
        out[name] = {k: v for k, v in rep.items() if k != "objects"} | {"summary": summary_row(rep)}
    return out


#: the ablation's variants: (name, training sources, changes to the training recipe)
ABLATION = (("real segments only", ("real",), {}), ("+ GT crops", ("real", "crops"), {}),
            ("+ thesis clusters", ("real", "crops", "thesis"), {}),
            ("+ simulated scenes (all)", ("real", "crops", "thesis", "sim"), {}),
            ("all, without context features", ("real", "crops", "thesis", "sim"), {"context": False}),
            ("all, real hard negatives listed twice", ("real", "crops", "thesis", "sim"), {"hard_repeat": 2}))


def ablation(data: Loaded, recipe: EvalRecipe, command: str, say) -> dict:
    """What each training source adds: the same recipe on growing sets of sources, on
    ``group_folds`` (4 unless set) groups of whole folds."""
    g = recipe.folds.group_folds or 4
    fr = dataclasses.replace(recipe.folds, group_folds=g)
    report = {"command": command, "recipe": recipe.as_dict()}
    rows = []
    for name, srcs, change in ABLATION:
        tr = dataclasses.replace(recipe.train, **change)
        p = run_lodo(data.real, data.sim, data.thesis, set(srcs), tr, fr, data.stage, data.cache / "pred",
                     "ablation", log)
        rows.append((name, summary_row(evaluate(data.real, p, recipe.misc_bias[0], ap=True))))
    lines = [f"\n### Ablation ({g} groups of whole drives, Misc prior {recipe.misc_bias[0]})\n",
             "| training data | found and named | false alarms per scan (camera) | (360) | Car BEV AP R40 |",
             "|---|---:|---:|---:|---:|"]
    f = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    for name, r in rows:
        apv = r["car_bev_ap_r40"]
        lines.append(f"| {name} | {pct(r['named'], r['objects'])} | {f(r['fa_camera_per_scan'])} | "
                     f"{f(r['fa_360_per_scan'])} | {'-' if apv is None else f'{apv:.1f}'} |")
    for ln in lines:
        say(ln)
    report["ablation"] = {"group_folds": g, "rows": dict(rows)}
    return report


def data_line(report: dict, root=None) -> str:
    """What a run read, for its result file's header."""
    folds = report.get("folds")
    return (f"{data_root(root)} ({report.get('scans', '?')} real scans"
            + (f" in {len(folds)} folds" if folds else "") + f"; stage key {report.get('stage_key', '?')})")
