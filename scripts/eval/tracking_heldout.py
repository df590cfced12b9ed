"""`delis track` held out on every labelled sequence (delis.experiments.heldout_tracking).

    python scripts/eval/tracking_heldout.py     # docs/results/tracking_heldout.md (~5 min with eval_real's cache)

For each fold of scripts/eval/eval_real.py that holds a sequence (raw drive 0001, tracking 0000 and
0006), that fold's PointNet and trees are trained again as eval_real trains them (checked against
its cached predictions), with the PointNet weight and Misc prior its rules chose for the fold on the
other folds, and `delis track` runs on every scan of the sequence with them, online and --offline,
with --odometry auto (oxts, else the clusters' odometry); where the sequence has no oxts also with
--odometry none (the sensor frame) and kiss-icp (where it is installed). The figures
are `delis eval`'s: found and named per view with the three namings, false alarms per scan, and
TrackEval's HOTA, MOTA and IDF1 per class.
"""

from __future__ import annotations

import importlib.util
import shutil
import sys
import tempfile
from pathlib import Path

from delis.experiments import _lib as L
from delis.experiments import eval_real as er
from delis.experiments.heldout_tracking import (evaluate, motion_label, naming_table, sequence_label,
                                                 sequence_models, track)

MATCHING = {"centre_2m": "centre 2 m", "bev_iou": "BEV IoU 0.5"}


def class_rows(rows) -> list[str]:
    out = ["| sequence | class | views | found | single | online | offline |", "|---|---|" + "---:|" * 5]
    for name, _, rep in rows:
        out += [f"| {name} | {c} | {L.naming_cells(d)} |" for c, d in rep["found_named"]["per_class"].items()]
    return out


def mot_rows(rows) -> list[str]:
    out = ["| sequence | naming | class | matching | HOTA | DetA | AssA | MOTA | IDF1 | ID sw. | per track | GT tracks "
           "| TP | FN | FP |", "|---|---|---|---|" + "---:|" * 11]
    for name, naming, rep in rows:
        for kind, title in MATCHING.items():
            out += [f"| {name} | {naming} | {c} | {title} | {L.mot_cells(m, counts=False)} |"
                    for c, m in rep["mot"].get(kind, {}).items() if m is not None]
    return out


def main(argv=None) -> int:
    def extra(ap):
        ap.add_argument("--no-kiss-icp", dest="kiss", action="store_false", help="skip the KISS-ICP rows")
        ap.add_argument("--track-option", action="append", default=[], metavar="OPT",
                        help="an option for every `delis track` run, e.g. --track-option=--resplit=0.5 (a variant: "
                             "give --no-results or --results elsewhere)")

    v = er.open_variant(__doc__, argv, extra)
    a, recipe, data, held = v.options, v.recipe, v.data, v.held
    if a.track_option and not a.no_results and a.results is None:
        sys.exit("tracking_heldout: --track-option measures a variant; give --no-results or --results DIR")
    kiss = a.kiss and importlib.util.find_spec("kiss_icp") is not None
    naming, mot, checks, seconds = [], [], [], []
    work = Path(tempfile.mkdtemp(prefix="delis_track_heldout_"))
    try:
        for m, inputs in sequence_models(recipe, data, held, a.data, er.log):
            checks.append(f"| {m.fold} | {m.pointnet_diff:.2g} | {m.trees_diff:.2g} |")
            for src in inputs:
                runs = [("auto", False), ("auto", True)]
                if "#" in src:   # no oxts: auto is the clusters' odometry; also the sensor frame and KISS-ICP
                    runs.append(("none", False))
                    if kiss:
                        runs.append(("kiss-icp", False))
                for odo, offline in runs:
                    out = work / f"{len(seconds)}"
                    s = track(m, src, out, offline, odo, tuple(a.track_option))
                    rep = evaluate(src, out)["sequences"]
                    (seq_rep,) = rep.values()
                    name = f"{sequence_label(src)} ({motion_label(src, odo)})"
                    seconds.append(f"{name}{', offline' if offline else ''}: {s:.0f} s")
                    er.log(seconds[-1])
                    if not offline:
                        naming.append((name, m, seq_rep))
                    mot.append((name, "offline" if offline else "online", seq_rep))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    body = "\n".join([
        "Every scan of each labelled sequence, tracked by `delis track` with the models of its own fold of "
        "`scripts/eval/eval_real.py` (trained on the other folds, as that script trains them) and the PointNet "
        "weight and Misc prior that its rules chose for the fold on the other folds; scored as `delis eval` scores "
        "a tracking run. The ego motion in brackets: the raw drive's oxts; for the tracking sequences, which have "
        "none, `--odometry auto`'s clusters, the sensor frame (`--odometry none`) and KISS-ICP. Objects of >= 20 points within 40 m in the camera's view; found: the best cluster's "
        "point IoU >= 0.5; named: that cluster has the object's class (single scan, the track online, the track "
        "offline: one online run gives all three). False alarms: background clusters in the camera's view within "
        "40 m named Car, Pedestrian or Cyclist. Nothing in the tracker was chosen on these figures "
        "(docs/results/tracking.md says how its settings were set), but the online naming rule was: its two "
        "settings (`TrackConfig.keep_prob`, `keep_floor`) were chosen on these three sequences together on "
        "2026-12-24, so the online columns are in sample. Held out, each sequence's rule chosen on the other two: "
        "docs/results/online_rules.md." + (f" A variant: every `delis track` run with {' '.join(a.track_option)}."
                                           if a.track_option else ""), "",
        *naming_table([(n, m, r['found_named']) for n, m, r in naming]), "", "By class:", "", *class_rows(naming), "",
        "Multi-object tracking (TrackEval), confirmed named tracks against the labelled tracks; Van (for Car), "
        "DontCare boxes and objects under 20 points or beyond 40 m are ignored regions; ID switches per track = "
        "ID switches / ground-truth tracks:", "", *mot_rows(mot), "",
        "The fold's models reproduce eval_real's held-out predictions of the fold's every-5th scans (largest "
        "difference in a class probability):", "", "| fold | PointNet | trees |", "|---|---:|---:|", *checks, "",
        "Time of each `delis track` run (the whole command, start-up and writing included, on the shared "
        "machine; not a benchmark): " + "; ".join(seconds) + "."])
    er.report_variant(a, data, "tracking_heldout", "Tracking, held out: `delis track` with each sequence's fold "
                      "models", body, "scripts/eval/tracking_heldout.py", argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
