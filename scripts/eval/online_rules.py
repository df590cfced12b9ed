"""Online naming rules for tracks, held out (delis.experiments.online_rules).

    python scripts/eval/online_rules.py     # docs/results/online_rules.md (~2 min with eval_real's cache)

Each labelled sequence (raw drive 0001, tracking 0000 and 0006) is tracked once by `delis track`
with its own fold's models (as scripts/eval/tracking_heldout.py runs it, ego motion from oxts or
none); then every rule of the family names the recorded tracks' views online, and one rule is
chosen for each sequence on the other two: the most views named there with no more false alarms
than the view alone there. The table gives every rule on every sequence (a look, not a choice) and
the nested choice's figures (what could be reported).
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path

from delis.evaluate.tracking import read_sequences
from delis.experiments import eval_real as er
from delis.experiments.heldout_tracking import sequence_label, sequence_models, track
from delis.experiments.online_rules import HALF, SHIPPED, apply, chosen_on_all, evidence, family, nested_choice


def cell(fn: dict) -> str:
    return f"{100.0 * fn['online'] / max(fn['objects'], 1):.1f} / {fn['false_alarms']['online'] / max(fn['scans'], 1):.2f}"


def main(argv=None) -> int:
    v = er.open_variant(__doc__, argv)
    a, recipe, data, held = v.options, v.recipe, v.data, v.held
    frames: dict[str, list[dict]] = {}
    work = Path(tempfile.mkdtemp(prefix="delis_online_rules_"))
    try:
        for m, inputs in sequence_models(recipe, data, held, a.data, er.log):
            for src in inputs:
                out = work / str(len(frames))
                s = track(m, src, out)
                er.log(f"{sequence_label(src)}: tracked in {s:.0f} s")
                ((_, fr),) = read_sequences(src, str(out)).values()
                frames[sequence_label(src)] = fr
    finally:
        shutil.rmtree(work, ignore_errors=True)
    rules = family()
    seqs = list(frames)
    table = {(s, r): apply(frames[s], rule) for s in seqs for r, rule in rules.items()}
    chosen = nested_choice(table, seqs, list(rules))
    every = chosen_on_all(table, seqs, [r for r in rules if r != SHIPPED])
    lines = [
        "Each rule names a cluster online from its track's views so far (the view's class probabilities and point "
        "count, in time order), on the tracks that `delis track` made of each sequence with the models of the "
        "sequence's own fold of `scripts/eval/eval_real.py` (trained on the other folds) and the PointNet weight "
        "and Misc prior chosen for the fold on the other folds, as `tracking_heldout.md`. Counted as `delis eval` "
        "counts them: labelled objects of >= 20 points within 40 m in the camera's view, found (point IoU >= 0.5) "
        "and named; false alarms: background clusters there named Car, Pedestrian or Cyclist. Cells: per cent of "
        "the views named / false alarms per scan.", "",
        "Chosen held out: for each sequence, the rule with the most views named on the other two sequences among "
        "those with no more false alarms there than the view alone (ties: fewer false alarms, then the shipped "
        "rule).", "",
        "| sequence | views | scans | rule chosen on the other two | named / false alarms | the view alone "
        "| shipped online rule | the rule before it (half and half) |", "|---|---:|---:|---|---|---|---|---|"]
    for s in seqs:
        fn = table[(s, SHIPPED)]
        lines.append(f"| {s} | {fn['objects']} | {fn['scans']} | {chosen[s]} | {cell(table[(s, chosen[s])])} | "
                     f"{cell(table[(s, 'the view alone')])} | {cell(fn)} | {cell(table[(s, HALF)])} |")
    def total(rule_of) -> str:
        fns = [table[(s, rule_of(s))] for s in seqs]
        return f"{sum(f['online'] for f in fns)} with {sum(f['false_alarms']['online'] for f in fns)} false alarms"

    views = sum(table[(s, SHIPPED)]["objects"] for s in seqs)
    lines += ["", f"All three together, of {views} views: the chosen rules name {total(chosen.get)}, the shipped "
              f"rule {total(lambda s: SHIPPED)}, the rule before it {total(lambda s: HALF)}, the view alone "
              f"{total(lambda s: 'the view alone')}.", "",
              f"The same criterion on all three sequences together picks: {every}"
              + (" (the shipped rule; `delis track`'s `TrackConfig.keep_prob` and `keep_floor` were set so on "
                 "2026-12-24, in sample: the held-out figures are the chosen rules' above)." if
                 table[(seqs[0], every)] == table[(seqs[0], SHIPPED)] and all(
                     table[(s, every)] == table[(s, SHIPPED)] for s in seqs) else
                 " (not the shipped rule).") + " The rules that hold a kept name only while the view gives it "
              "a little probability were added to the family on 2026-12-24, after a look at raw drive 0001's "
              "tracks: of the false alarms that keeping a name added there, most came from one background track "
              "that passed from a car-shaped cluster on to a hedge and a pole, whose views gave Car next to "
              "nothing."]
    lines += ["", "Every rule on every sequence (a look at the reported sequences, not a choice):", "",
              "| rule | " + " | ".join(seqs) + " |", "|---|" + "---|" * len(seqs)]
    lines += [f"| {r} | " + " | ".join(cell(table[(s, r)]) for s in seqs) + " |" for r in rules]
    ev = {s: evidence(frames[s]) for s in seqs}
    lines += ["", "What a rule that keeps a confident name meets, counting views named with probability >= 0.9: "
              "object tracks whose nearer views are surely Misc (a kept name is right there, a later Misc view is "
              "not evidence against it), object tracks that pass on to a background cluster (a kept name goes with "
              "it: a false alarm), and background tracks that are once surely named:", "",
              "| sequence | object tracks | with a Misc view denser than every view that named the object's class "
              "| with a background view | background tracks | with a view named Car, Pedestrian or Cyclist |",
              "|---|---:|---:|---:|---:|---:|"]
    lines += [f"| {s} | {e['object_tracks']} | {e['object_tracks_dense_misc']} | {e['object_tracks_background']} | "
              f"{e['background_tracks']} | "
              f"{e['background_tracks_sure']} |" for s, e in ev.items()]
    er.report_variant(a, data, "online_rules", "Online naming rules for tracks, held out", "\n".join(lines),
                      "scripts/eval/online_rules.py", argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
