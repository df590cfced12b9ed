"""What range copies of the near labelled objects add to the trees, held out (delis.experiments.range_copies).

    python scripts/eval/range_copies.py       # docs/results/range_copies.md (~4 min with eval_real's cache)

The same folds, PointNet, weights and Misc prior rules as scripts/eval/eval_real.py (and its
cache); only the trees change. Each row is the default's chain (PointNet weights chosen per fold,
then the Misc prior chosen per fold) with the trees of that row; the last row chooses the variant
per fold on the other folds.
"""

from __future__ import annotations

import sys

import numpy as np

from delis.experiments import _lib as L
from delis.experiments import eval_real as er
from delis.experiments.metrics import evaluate, headline_summary
from delis.experiments.range_copies import (COPY_WEIGHT, FACTORS, MAX_RANGE, MIN_COPY_POINTS, MIN_SOURCE_POINTS,
                                            VARIANTS, run_range_copy_lodo)
from delis.experiments.report import SUMMARY_HEAD, summary_line, trade_head, trade_row, trade_rows
from delis.experiments.selection import default_chain_steps, nested_choice

#: the range bands of the point-count table
BANDS = ((20, 25), (25, 30), (30, 35), (35, 40))


def counts_table(real, stats: dict) -> list[str]:
    """Median points of the real object segments and of each variant's copies, by class and range band."""
    real_rows = []
    for d in real:
        b = np.asarray(d.boxes, np.float64).reshape(-1, 7)
        keep = (d.labels_kind == L.OBJECT) & (d.labels_label < 3)
        real_rows += [(c, r, n) for c, r, n in zip(d.labels_label[keep], np.hypot(b[keep, 0], b[keep, 1]),
                                                   d.n_points[keep])]
    sets = {"real segments": np.asarray(real_rows, np.float64)} | stats

    def cell(a, c, lo, hi):
        s = (a[:, 0] == c) & (a[:, 1] >= lo) & (a[:, 1] < hi)
        return f"{np.median(a[s, 2]):.0f} ({s.sum()})" if s.any() else "-"

    out = ["| class | band | " + " | ".join(sets) + " |", "|---|---|" + "---:|" * len(sets)]
    for c in range(3):
        out += [f"| {L.CLASSES[c]} | {lo}-{hi} m | " + " | ".join(cell(a, c, lo, hi) for a in sets.values()) + " |"
                for lo, hi in BANDS]
    return out


def class_band(rep: dict) -> str:
    """Found and named by class at 20-40 m: 'Car a/b, Pedestrian c/d, Cyclist e/f'."""
    objs = [o for o in rep["objects"] if o["band"] == "20-40m"]
    return ", ".join(f"{c} {sum(o['named'] for o in objs if o['class'] == c)}/{sum(o['class'] == c for o in objs)}"
                     for c in ("Car", "Pedestrian", "Cyclist"))


def main(argv=None) -> int:
    v = er.open_variant(__doc__, argv)
    a, recipe, data, held = v.options, v.recipe, v.data, v.held
    real, fr, tr, pred = data.real, recipe.folds, recipe.train, data.cache / "pred"
    probs, teacher = held.pointnet, held.trees
    variants, stats = run_range_copy_lodo(real, fr, tr.seed, data.stage, pred, held.thesis, er.log)
    n_folds = len({d.fold for d in real})

    summary = lambda final: headline_summary(evaluate(real, final, 0.0), n_folds)  # noqa: E731
    finals, trades, far = {}, {}, {}
    for name, shape in [(None, teacher), *variants.items()]:
        both, finals[name] = default_chain_steps(real, probs, shape)
        trades[name] = trade_rows(real, both)
        far[name] = class_band(evaluate(real, finals[name], 0.0, ap=False))
    title = {None: "labelled only (the default)"} | {k: f"+ range copies, {k}" for k in variants}
    lines = [summary_line(title[k], summary(f)) for k, f in finals.items()]
    chosen_probs, chosen, overall = nested_choice(real, finals)
    lines.append(summary_line("variant chosen per fold on the other folds", summary(chosen_probs)))
    far["chosen"] = class_band(evaluate(real, chosen_probs, 0.0, ap=False))
    show = lambda c: "none" if c is None else c  # noqa: E731
    body = "\n".join([
        "Held out, leave one place out, every labelled real scan of scripts/eval/eval_real.py, with its PointNet, "
        "its rules for the PointNet's weight and the Misc prior (each chosen per fold on the other folds), and the "
        "trees of each row. Range copies: every labelled Car, Pedestrian and Cyclist crop of the fold's training "
        f"scans with at least {MIN_SOURCE_POINTS} points, moved out along its centroid's ray by each of "
        f"{', '.join(f'{k:g}' for k in FACTORS)} that leaves it within {MAX_RANGE:g} m and sampled on the HDL-64E's "
        "angular grid; with matched counts, then thinned at random to the share of points that the fold's real "
        f"training objects keep at that range. Copies of under {MIN_COPY_POINTS} points are dropped; each copy weighs "
        f"{COPY_WEIGHT} against a labelled row. Everything here was fixed before any figure was seen.", "",
        SUMMARY_HEAD.format(what="trees"), *lines, "",
        "variant per fold: " + ", ".join(f"{f} {show(c)}" for f, c in chosen.items())
        + f"; on every fold: {show(overall)} (grid: none, " + ", ".join(VARIANTS) + ")", "",
        "Found and named at 20-40 m, by class:", "",
        *(f"- {title.get(k, 'variant chosen per fold')}: {s}" for k, s in far.items()), "",
        "At fixed Misc priors (the weights still chosen per fold): found and named, false alarms per scan in the "
        "camera's view / all round. A gain that is only a lower prior shows here as the same curve.", "",
        *trade_head("trees"), *(trade_row(title[k], rows, True) for k, rows in trades.items()), "",
        "Median points (and how many) of the real object segments and of the copies (every fold's, so each object's "
        "copies appear once a training fold), by class and range band:", "",
        *counts_table(real, {f"copies, {k}": s for k, s in stats.items()})])
    er.report_variant(a, data, "range_copies", "Range copies of the near objects in the trees, held out", body,
                      "scripts/eval/range_copies.py", argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
