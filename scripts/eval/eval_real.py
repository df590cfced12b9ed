"""Leave-one-place-out evaluation of delis on every labelled real scan (delis.experiments.eval_real).

    python scripts/eval/eval_real.py                      # the figures of docs/results/eval_real.md (~10-25 min)
    python scripts/eval/eval_real.py --epochs 4 --folds 2011_09_26_drive_0001 --no-results   # one fold, a look
    python scripts/eval/eval_real.py --ablation           # what each training source adds (4 groups of drives)
    python scripts/eval/eval_real.py --train-drives 3     # the learning curve: each fold trains on 3 other drives

Data: --data, else $DELIS_DATA, else ../shared/kitti beside the repository. Markdown tables go to
stdout and to docs/results/eval_real.md (eval_real_ablation.md, eval_real_train_drives_K.md, and
eval_real_partial.md for --folds, which the README's headline never reads), headed
by this command, the data and the date; the out-of-fold records (delis.experiments.records.OOFRecords,
oof_clusters.npz) and report.json go to --out (default ~/.cache/delis/eval_real or
$XDG_CACHE_HOME/delis/eval_real). Preparation and fold predictions are cached under --cache.
"""

from __future__ import annotations

import argparse
import sys

from delis.experiments import eval_real as er
from delis.experiments.recipe import EvalRecipe, FoldRecipe, TrainRecipe
from delis.experiments.report import command_line, write_results

D, F = TrainRecipe(), FoldRecipe()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=None, help="the shared KITTI folder (default: $DELIS_DATA, ../shared/kitti)")
    ap.add_argument("--cache", default=None, help="per-scan and per-fold cache (outside the repo)")
    ap.add_argument("--out", default=None, help="folder of oof_clusters.npz and report.json")
    ap.add_argument("--sim-dir", default=None, help="simulated scenes (made if missing)")
    ap.add_argument("--results", default=None, help="folder of the result file [docs/results]")
    ap.add_argument("--no-results", action="store_true", help="write no result file (quick looks)")
    ap.add_argument("--sim-scenes", type=int, default=D.sim_scenes)
    ap.add_argument("--sim-seed", type=int, default=D.sim_seed)
    ap.add_argument("--raw-step", type=int, default=F.raw_step, help="every n-th scan of the raw drive")
    ap.add_argument("--min-points", type=int, default=F.min_points)
    ap.add_argument("--sources", default=",".join(D.sources), help="training sources (comma list)")
    ap.add_argument("--no-context", dest="context", action="store_false", help="train without context features")
    ap.add_argument("--width", type=float, default=D.width)
    ap.add_argument("--tnet-width", type=float, default=D.tnet_width)
    ap.add_argument("--epochs", type=int, default=D.epochs)
    ap.add_argument("--patience", type=int, default=D.patience)
    ap.add_argument("--seed", type=int, default=D.seed)
    ap.add_argument("--max-background", type=int, default=D.max_background)
    ap.add_argument("--sim-background", type=int, default=D.sim_background)
    ap.add_argument("--hard-repeat", type=int, default=D.hard_repeat)
    ap.add_argument("--misc-bias", type=float, nargs="*", default=list(EvalRecipe().misc_bias),
                    help="Misc priors to print the tables at")
    ap.add_argument("--folds", default="", help="only these folds (comma list; for quick looks)")
    ap.add_argument("--fold-by", choices=("place", "drive"), default=F.by,
                    help="a fold per place (drives that see one place together) or per raw drive")
    ap.add_argument("--group-folds", type=int, default=0, help="one model per this many groups of folds")
    ap.add_argument("--train-drives", type=int, default=0, help="train each fold on this many other drives")
    ap.add_argument("--no-shape", dest="shape", action="store_false", help="leave out the shape model")
    ap.add_argument("--ablation", action="store_true", help="the training sources' ablation instead")
    ap.add_argument("--no-tracking", dest="tracking", action="store_false",
                    help="leave out the sequences tracked by `delis track` with their folds' models")
    ap.add_argument("--report-locked", action="store_true",
                    help="after the main run, report on the locked drive (left out of every run otherwise): once")
    a = ap.parse_args(argv)
    recipe = EvalRecipe(
        train=TrainRecipe(width=a.width, tnet_width=a.tnet_width, epochs=a.epochs, patience=a.patience, seed=a.seed,
                          max_background=a.max_background, sim_background=a.sim_background,
                          hard_repeat=a.hard_repeat, context=a.context, sources=tuple(a.sources.split(",")),
                          sim_scenes=a.sim_scenes, sim_seed=a.sim_seed),
        folds=FoldRecipe(raw_step=a.raw_step, min_points=a.min_points,
                         folds=tuple(f for f in a.folds.split(",") if f), group_folds=a.group_folds,
                         train_drives=a.train_drives, by=a.fold_by),
        shape=a.shape, misc_bias=tuple(a.misc_bias), ablation=a.ablation, report_locked=a.report_locked,
        tracking=a.tracking)
    command = command_line("scripts/eval/eval_real.py", argv)
    rep = er.run(recipe, command, a.data, a.cache, a.out, a.sim_dir)
    if not a.no_results:
        name = "eval_real" + ("_ablation" if a.ablation else "") + (
            f"_train_drives_{a.train_drives}" if a.train_drives else "") + ("_partial" if a.folds else "")
        summary = rep["headline"]  # the default (weights and prior chosen per fold); None for the ablation
        title = "Real scans, leave one place out" + (": ablation" if a.ablation else "")
        md = write_results(name, title, rep["markdown"], command, er.data_line(rep, a.data), summary,
                           folder=a.results)
        print(f"[eval_real] tables in {md}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
