"""The rule that chooses the PointNet's weight in the combination, held out (delis.experiments.selection).

    python scripts/eval/weight_rule.py      # docs/results/weight_rule.md (a minute with eval_real's cache)

eval_real's rule (nested_weights) picks the weights that name the most objects at Misc prior 0
with the false alarms within the budget; on the 22 folds no weight stays within it at prior 0, so
every fold falls back to (0.5, 0.5). joint_weights chooses each fold's weights with the prior that
choose_prior picks for them on the same other folds. Both are followed by the Misc prior chosen per
fold (nested_prior), as in eval_real's default chain.
"""

from __future__ import annotations

import sys

from delis.experiments import eval_real as er
from delis.experiments.metrics import evaluate, headline_summary
from delis.experiments.report import SUMMARY_HEAD, summary_line
from delis.experiments.selection import FA_BUDGET, joint_weights, nested_prior, nested_weights


def main(argv=None) -> int:
    v = er.open_variant(__doc__, argv)
    a, data, held = v.options, v.data, v.held
    real, probs, shape = data.real, held.pointnet, held.trees
    n_folds = len({d.fold for d in real})
    summary = lambda final: headline_summary(evaluate(real, final, 0.0), n_folds)  # noqa: E731
    default, chosen_d, _, _ = nested_weights(real, probs, shape)
    joint, chosen_j, every = joint_weights(real, probs, shape)
    fmt = lambda ch: ", ".join(f"{w}: {sum(v == w for v in ch.values())}" for w in sorted(set(ch.values())))  # noqa: E731
    body = "\n".join([
        "Held out, leave one place out, eval_real's PointNet and trees; each row chooses the weights per fold on the "
        "other folds, then the Misc prior per fold on the other folds (eval_real's default chain). The false-alarm "
        f"budget: {FA_BUDGET['camera']} a scan in the camera's view, {FA_BUDGET['360']} all round.", "",
        SUMMARY_HEAD.format(what="rule"),
        summary_line("most named at prior 0 within the budget (eval_real's)", summary(nested_prior(real, default)[0])),
        summary_line("most named at each weight's own prior within the budget", summary(nested_prior(real, joint)[0])),
        "", f"Weights chosen (near, far: folds): eval_real's rule {fmt(chosen_d)}; the joint rule {fmt(chosen_j)}.", "",
        "On every fold together, each weight at the prior the rule picks for it (in sample, for the reading only):", "",
        "| weights (near, far) | found and named | within the budget | prior |", "|---|---:|---|---:|",
        *(f"| {w[0]:g} / {w[1]:g} | {n} | {'yes' if ok else 'no'} | {b:g} |" for w, (n, ok, b) in every.items())])
    er.report_variant(a, data, "weight_rule", "The PointNet's weight: the rule that chooses it, held out", body,
                      "scripts/eval/weight_rule.py", argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
