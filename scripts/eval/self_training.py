"""What self-training on the unlabelled segments adds, held out (delis.experiments.selftrain).

    python scripts/eval/self_training.py          # docs/results/self_training.md (~30 min, less with eval_real's cache)
    python scripts/eval/self_training.py --no-pointnet   # the trees only (~10 min)
    python scripts/eval/self_training.py --seeds 1,2,3,4,5   # and the trees' rows with five PointNet seeds

The same folds, PointNet, weights and Misc prior rules as scripts/eval/eval_real.py (and its
cache). First table: only the trees change. Each row is the default's chain (PointNet weights
chosen per fold, then the Misc prior chosen per fold) with the trees of that row; the last row
chooses the variant per fold on the other folds. Second: the trees taught by tracks over every
consecutive scan of the sequences. Third: the PointNet self-trained too, at one variant.
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from delis.experiments import _lib as L
from delis.experiments import eval_real as er
from delis.experiments.data import real_scans
from delis.experiments.metrics import evaluate, headline_summary, summary_row
from delis.experiments.prepare import load_prepared
from delis.experiments.report import SUMMARY_HEAD, summary_line, trade_head, trade_row, trade_rows
from delis.experiments.selection import default_chain, default_chain_steps, nested_choice
from delis.experiments.selftrain import (POINTNET_VARIANT, PSEUDO_WEIGHT, TRACK_AGREE, TRACK_MIN_VIEWS, VARIANTS,
                                         run_selftrain_lodo, run_selftrain_pointnet_lodo, run_track_selftrain_lodo,
                                         sequence_scans, variant_name)
from delis.experiments.training import run_lodo


def name(choice) -> str:
    return "none" if choice is None else variant_name(choice)


def seed_table(real, data, sources, tr, fr, teacher, students, seeds: str) -> list[str]:
    """Lines of a table: with the PointNets of each training seed (eval_real's run, seed changed),
    found and named and false alarms per scan (camera / all round) of the default chain with the
    labelled trees ``teacher``, with each variant's trees, and with the variant chosen per fold."""
    variants = [None, *students]
    head = ["labelled only", *(variant_name(v) for v in students), "chosen per fold"]
    cell = lambda r: f"{r['named']}, {r['fa_camera_per_scan']:.2f} / {r['fa_360_per_scan']:.2f}"  # noqa: E731
    rows, gains = [], []
    for s in (int(x) for x in seeds.split(",")):
        pn = run_lodo(real, data.sim, data.thesis, sources, dataclasses.replace(tr, seed=s), fr, data.stage,
                      data.cache / "pred", "main", er.log)
        finals = {v: default_chain(real, pn, held) for v, held in
                  zip(variants, [teacher, *students.values()])}
        got = [summary_row(evaluate(real, finals[v], 0.0, ap=False)) for v in variants]
        got.append(summary_row(evaluate(real, nested_choice(real, finals)[0], 0.0, ap=False)))
        gains.append([g["named"] - got[0]["named"] for g in got[1:]])
        rows.append(f"| {s} | " + " | ".join(cell(g) for g in got) + " |")
    mean = np.mean(gains, 0)
    return ["With the PointNets of each training seed (the trees do not depend on it); found and named, false "
            "alarms per scan in the camera's view / all round:", "",
            "| seed | " + " | ".join(head) + " |", "|---|" + "---:|" * len(head), *rows,
            "| mean named, against labelled only | | " + " | ".join(f"{g:+.1f}" for g in mean) + " |", ""]


def main(argv=None) -> int:
    def options(ap):
        ap.add_argument("--no-pointnet", dest="pointnet", action="store_false",
                        help="the trees only (the PointNet's self-training trains a PointNet a fold, ~15 min)")
        ap.add_argument("--seeds", default="", help="also the trees' rows with the PointNets of these training seeds "
                                                    "(comma list; ~15 min a seed not in eval_real's cache)")

    v = er.open_variant(__doc__, argv, options)
    a, recipe, data, held = v.options, v.recipe, v.data, v.held
    sources, thesis, probs, teacher = held.sources, held.thesis, held.pointnet, held.trees
    real, fr, tr, pred = data.real, recipe.folds, recipe.train, data.cache / "pred"
    students = run_selftrain_lodo(real, fr, tr.seed, data.stage, pred, thesis, er.log)
    n_folds = len({d.fold for d in real})

    summary = lambda final: headline_summary(evaluate(real, final, 0.0), n_folds)  # noqa: E731
    finals = {}
    default_both, finals[None] = default_chain_steps(real, probs, teacher)
    lines = [summary_line("labelled only (the default)", summary(finals[None]))]
    for choice, shape in students.items():
        finals[choice] = default_chain(real, probs, shape)
        lines.append(summary_line(f"+ pseudo-labels at {variant_name(choice)}", summary(finals[choice])))
    default_trade = trade_rows(real, default_both)
    chosen_probs, chosen, overall = nested_choice(real, finals)
    lines.append(summary_line("variant chosen per fold on the other folds", summary(chosen_probs)))
    seed_lines = seed_table(real, data, sources, tr, fr, teacher, students, a.seeds) if a.seeds else []
    # the pseudo-labels of tracks: every consecutive scan of the sequences, prepared as eval_real's
    refs = [r for r in real_scans(a.data, 1, fr.by, er.log) if r.source in ("raw", "tracking")]
    seqs = sequence_scans(load_prepared(refs, data.cache / "real", L.PipelineConfig(), fr.min_points, "sequences",
                                        er.log))
    by_tracks = run_track_selftrain_lodo(real, seqs, fr, tr.seed, data.stage, pred, thesis, er.log)
    both, final = default_chain_steps(real, probs, by_tracks)
    track_line = summary_line("+ the unlabelled views of consistently named tracks", summary(final))
    track_trade = trade_rows(real, both)
    pn_lines, trade = [], []
    if a.pointnet:
        self_pn = run_selftrain_pointnet_lodo(real, data.sim, data.thesis, sources, tr, fr, data.stage, pred, er.log)
        only_pn = default_chain(real, self_pn, teacher)
        both, final = default_chain_steps(real, self_pn, students[POINTNET_VARIANT])
        pn_lines = [summary_line("labelled only, both (the default)", summary(finals[None])),
                    summary_line("PointNet self-trained, trees labelled only", summary(only_pn)),
                    summary_line("both self-trained", summary(final))]
        trade = [("labelled only, both (the default)", default_trade), ("both self-trained", trade_rows(real, both))]
    body = "\n".join([
        "Held out, leave one place out, every labelled real scan of scripts/eval/eval_real.py, with its PointNet, "
        "its rules for the PointNet's weight and the Misc prior (each chosen per fold on the other folds), and "
        "the trees of each row. Pseudo-labels: the unlabelled segments (outside the camera's view) of each "
        "fold's training scans that the fold's own trees (trained on the labelled rows, the teacher) name with a "
        f"probability of at least the threshold, each weighing {PSEUDO_WEIGHT} against a labelled row; the held-out "
        "fold's segments are never among them.", "",
        SUMMARY_HEAD.format(what="trees"), *lines, "",
        "variant per fold: " + ", ".join(f"{f} {name(c)}" for f, c in chosen.items())
        + f"; on every fold: {name(overall)} (grid: none, " + ", ".join(map(variant_name, VARIANTS)) + ")", "",
        *seed_lines,
        f"The variants but the last were fixed before any figure was seen; the last ({variant_name(VARIANTS[-1])}: "
        "no Misc pseudo-labels) was added after them, when nine in ten of their pseudo-labels were Misc and fewer "
        "pedestrians and cyclists were named, so its own row is not a clean held-out figure: the per-fold "
        "choice's row is.", "",
        "### The trees self-trained on tracks (fixed before this row was seen)", "",
        f"Every consecutive scan of the raw drive and the tracking sequences ({sum(map(len, seqs.values()))} scans "
        f"in {len(seqs)} sequences), named by each fold's trees and tracked as `delis track` does; a track of at "
        f"least {TRACK_MIN_VIEWS} scans whose views the trees name one object class in at least "
        f"{TRACK_AGREE:.0%} of them lends that class to its views outside the camera's view, each weighing "
        f"{PSEUDO_WEIGHT} (the sequences of the held-out fold are never among them).", "",
        SUMMARY_HEAD.format(what="trees"), lines[0], track_line, "",
        "At fixed Misc priors (found and named, false alarms per scan in the camera's view / all round):", "",
        *trade_head("trees"),
        trade_row("labelled only (the default)", default_trade, True),
        trade_row("+ the views of tracks", track_trade, True)]
        + (["", f"### The PointNet self-trained ({variant_name(POINTNET_VARIANT)}, fixed before this table was seen)",
            "", "Each fold's PointNet trained as eval_real.py's, on its training set and the pseudo-labelled "
            "segments of its training scans (the teacher: the fold's trees), each a training object like a labelled "
            "one; the default chain after it.", "", SUMMARY_HEAD.format(what="models"), *pn_lines, "",
            "The same at fixed Misc priors (the weights still chosen per fold): found and named, false alarms per "
            "scan in the camera's view. A gain that is only a lower prior shows here as the same curve.", "",
            *trade_head("models"),
            *(trade_row(t, rows) for t, rows in trade)]
           if pn_lines else []))
    er.report_variant(a, data, "self_training", "Self-training on the unlabelled segments, held out", body,
                      "scripts/eval/self_training.py", argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
