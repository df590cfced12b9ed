"""Why pedestrians are lost, and what is called Pedestrian that is not one, from eval_real's held-out records.

    python scripts/eval/pedestrians.py [--records ~/.cache/delis/eval_real/oof_clusters.npz] [--misc-bias 1]

Reads the out-of-fold records of scripts/eval/eval_real.py (delis.experiments.records.OOFRecords:
each cluster's probabilities from the models of its own fold), combines the PointNet and the trees
with the weights chosen per fold, applies one Misc prior, and lists (1) every labelled pedestrian
of >= the minimum points within 40 m: its segmentation status (found, merged, split, missed), the
cluster it is in and what that cluster was named; (2) every background cluster within 40 m named
Pedestrian, with its SemanticKITTI class where it has one. Writes docs/results/pedestrians.md.
"""

from __future__ import annotations

import argparse
import collections
import sys

import numpy as np

from delis.experiments.data import cache_dir
from delis.experiments.records import OOFRecords
from delis.experiments.report import recording

#: SemanticKITTI classes a background cluster's points mostly are (delis.simulate.labels_sem's names)
SEMANTIC = {-1: "no per-point label", 0: "unlabelled", 50: "building", 51: "fence", 52: "other structure",
            70: "vegetation", 71: "trunk", 72: "terrain", 80: "pole", 81: "traffic sign"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--records", default=str(cache_dir("eval_real") / "oof_clusters.npz"))
    ap.add_argument("--misc-bias", type=float, default=1.0,
                    help="the Misc prior (eval_real's nested rule chose 1.0 on 20 of its 22 folds)")
    ap.add_argument("--results", default=None, help="folder of the result file [docs/results]")
    ap.add_argument("--no-results", action="store_true")
    a = ap.parse_args(argv)
    from delis.classify.classifier import with_misc_prior
    from delis.classify.shape import combine

    r = OOFRecords.load(a.records)
    classes = [str(c) for c in r.classes]
    ped = classes.index("Pedestrian")
    p = combine(r.probs.astype(np.float64), r.shape_probs, r.pointnet_weight) if r.shape_probs is not None \
        else r.probs.astype(np.float64)
    p = with_misc_prior(p, classes, a.misc_bias)
    name = p.argmax(1)
    with recording("pedestrians", "Pedestrians, held out: what is lost and what is taken for one",
                   "scripts/eval/pedestrians.py", a.records, argv if argv is not None else sys.argv[1:],
                   folder=False if a.no_results else a.results):
        objs = np.flatnonzero((r.obj_class == ped) & (r.obj_range <= 40) & (r.obj_status != "sparse"))
        print(f"Out-of-fold records {a.records}; PointNet and trees with the weights chosen per fold; Misc prior "
              f"{a.misc_bias:g}.\n")
        print(f"## The {len(objs)} labelled pedestrians (>= the minimum points, within 40 m)\n")
        print("| source | frame | range m | points | segmentation | point IoU | cluster: points, l x w x h m | named |")
        print("|---|---|---:|---:|---|---:|---|---|")
        outcome = collections.Counter()
        for m in objs[np.argsort(r.obj_range[objs])]:
            c = int(r.obj_cluster[m])
            status = str(r.obj_status[m])
            if c >= 0:
                box = " x ".join(f"{v:.1f}" for v in r.box[c][3:6])
                named = f"{classes[name[c]]} {p[c].max():.2f}"
                cl = f"{r.n_points[c]}, {box}"
            else:
                named, cl = "-", "-"
            ok = status == "found" and c >= 0 and name[c] == ped
            outcome["named" if ok else (f"found, named {classes[name[c]]}" if status == "found" else status)] += 1
            print(f"| {r.obj_source[m]} | {r.obj_frame[m]} | {r.obj_range[m]:.1f} | {r.obj_n_points[m]} | {status} | "
                  f"{r.obj_iou[m]:.2f} | {cl} | {named} |")
        print("\n" + ", ".join(f"{k}: {v}" for k, v in outcome.most_common()) + "\n")
        fa = np.flatnonzero((name == ped) & (r.kind == list(r.kind_names).index("background")) & (r.range <= 40))
        print(f"## Background clusters within 40 m named Pedestrian: {len(fa)}\n")
        print("| source | frame | range m | points | l x w x h m | score | in the camera's view | mostly |")
        print("|---|---|---:|---:|---|---:|---|---|")
        for c in fa[np.argsort(r.range[fa])]:
            box = " x ".join(f"{v:.2f}" for v in r.box[c][3:6])
            sem = SEMANTIC.get(int(r.semantic[c]), str(int(r.semantic[c])))
            print(f"| {r.source[c]} | {r.frame[c]} | {r.range[c]:.1f} | {r.n_points[c]} | {box} | {p[c, ped]:.2f} | "
                  f"{'yes' if r.in_region[c] else 'no'} | {sem} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
