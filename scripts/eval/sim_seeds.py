"""How far the simulated training scenes move the held-out figures, beside how far the seed does.

    python scripts/eval/sim_seeds.py --compare-sim DIR       # docs/results/sim_seeds.md
    python scripts/eval/sim_seeds.py --compare-sim DIR --seeds 1,2,3,4,5   (~15 min a seed and scene set
                                                               not cached; cached ones take seconds)

The folds, trees (seed 1; the trees do not learn from simulated scenes), PointNet weight and Misc
prior rules of scripts/eval/eval_real.py, and its cache. Each row is the default chain with the
PointNets of one training seed, trained on the real folds, the thesis clusters and one set of
simulated scenes: this simulator's (the default, ``~/.cache/delis/eval_real/sim_<key>``) or the
folder given as ``--compare-sim`` (scenes written by another version of `delis simulate`, say the
one before a change to it). A change to the simulator is only a change to delis's KITTI figures
when it moves them more than the training seed does; the seeds are paired (the same seed trains
on both scene sets).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from delis.experiments import eval_real as er
from delis.experiments.metrics import evaluate, headline_summary
from delis.experiments.recipe import EvalRecipe
from delis.experiments.report import SUMMARY_HEAD, summary_line
from delis.experiments.selection import default_chain
from delis.experiments.training import run_lodo, run_shape_lodo

KEEP = ("objects", "named", "fa_camera_per_scan", "fa_360_per_scan", "car_bev_ap_r40")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--compare-sim", required=True, help="a folder of simulated scenes to compare with this "
                                                         "simulator's")
    ap.add_argument("--compare-label", default=None, help="its name in the table [the folder's name]")
    ap.add_argument("--seeds", default="1,2,3,4,5", help="the PointNet training seeds (comma list)")
    er.add_variant_arguments(ap)
    a = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    seeds = [int(s) for s in a.seeds.split(",")]
    other = Path(a.compare_sim).expanduser()
    if not other.is_dir():
        ap.error(f"--compare-sim {other}: not a folder")
    recipe = EvalRecipe()
    fr, tr = recipe.folds, recipe.train
    sets = [(f"this simulator's ({er.default_sim_dir().name})", None),
            (a.compare_label or other.name, other)]
    rows, summary = [], {"default_seed": tr.seed, "sets": {}}
    for label, sim_dir in sets:
        data = er.load(recipe, a.data, a.cache, sim_dir)
        real, pred = data.real, data.cache / "pred"
        sources = er.training_sources(recipe, data)
        shape = run_shape_lodo(real, fr, tr.seed, data.stage, pred, data.thesis if "thesis" in sources else None,
                               er.log)
        n_folds = len({d.fold for d in real})
        got = {}
        for s in seeds:
            probs = run_lodo(real, data.sim, data.thesis, sources, dataclasses.replace(tr, seed=s), fr, data.stage,
                             pred, "main", er.log)
            got[s] = headline_summary(evaluate(real, default_chain(real, probs, shape), 0.0), n_folds)
            rows.append(summary_line(f"{label}, seed {s}" + (" (the default)" if s == tr.seed else ""), got[s]))
        summary["sets"][label] = {str(s): {k: got[s].get(k) for k in KEEP} for s in seeds}
    names = list(summary["sets"])
    mean = {n: {k: float(np.mean([summary["sets"][n][str(s)][k] for s in seeds])) for k in KEEP} for n in names}
    spread = {n: (min(summary["sets"][n][str(s)]["named"] for s in seeds),
                  max(summary["sets"][n][str(s)]["named"] for s in seeds)) for n in names}
    diff = [summary["sets"][names[0]][str(s)]["named"] - summary["sets"][names[1]][str(s)]["named"] for s in seeds]
    summary["mean"] = mean
    lines = [
        "Held out, leave one place out, every labelled real scan of scripts/eval/eval_real.py, with its trees "
        "(seed 1) and its rules for the PointNet's weight and the Misc prior (each chosen per fold on the other "
        "folds). Each row's PointNets learnt from the real folds, the thesis clusters and one set of "
        f"{tr.sim_scenes} simulated scenes, with one training seed. The other set is the folder given as "
        f"--compare-sim ({other}): scenes that another version of `delis simulate` wrote with eval_real's "
        f"options ({tr.sim_scenes} scenes, seed {tr.sim_seed}); eval_real makes such a folder when it finds none "
        "for its simulator, so checking out that version and running eval_real once makes it again.", "",
        SUMMARY_HEAD.format(what="simulated scenes, PointNet seed"), *rows, "",
        "| simulated scenes | seeds | found and named, mean (range) | false alarms per scan (camera), mean "
        "| (360), mean | Car BEV AP R40, mean |", "|---|---:|---:|---:|---:|---:|"]
    for n in names:
        m = mean[n]
        lines.append(f"| {n} | {len(seeds)} | {m['named']:.1f} of {m['objects']:.0f} ({spread[n][0]}-{spread[n][1]}) "
                     f"| {m['fa_camera_per_scan']:.2f} | {m['fa_360_per_scan']:.2f} | {m['car_bev_ap_r40']:.1f} |")
    lines += ["", f"Seed by seed, this simulator's scenes name {', '.join(f'{d:+d}' for d in diff)} objects against "
              f"the other set's (mean {np.mean(diff):+.1f})."]
    er.report_variant(a, data, "sim_seeds", "Simulated training scenes and the training seed, held out",
                      "\n".join(lines), "scripts/eval/sim_seeds.py", argv, summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
