"""Nested selection: a held-out fold's setting is chosen on the other folds only, by a fixed rule.

Two choices are nested: the Misc prior (:func:`nested_prior`) and the PointNet's weight in its
combination with the shape model (:func:`nested_weights`). Each rule and grid was fixed before the
figures it selects were seen (see each constant).
"""

from __future__ import annotations

import numpy as np

from . import _lib as L
from .folds import on_folds
from .metrics import evaluate

#: The Misc priors the nested choice tries, and its rule: the lowest prior (the most objects named)
#: whose false alarms per scan stay within these budgets on the folds it is chosen on (the
#: issue's targets, 0.5 in the camera's view and 2 all round, with a fifth kept in hand). Fixed
#: before any figure of the combined model was seen at a prior other than 0 and 1.
PRIOR_GRID = tuple(float(b) for b in np.round(np.arange(-2.0, 1.01, 0.25), 2))
FA_BUDGET = {"camera": 0.4, "360": 1.6}

#: The PointNet's weights in the combination that the nested choice tries, (near, far) of
#: :func:`delis.classify.shape.pointnet_weights` with ``near_range`` NEAR_RANGE, and its rule: the most
#: objects found and named at Misc prior 0 with the false alarms within :data:`FA_BUDGET` on the
#: folds it is chosen on (the first in this order on a tie). Set after seeing, on these folds, the
#: trees veto near objects that the PointNet named right. On the 22 folds of 2026-12-23 no weight
#: keeps the false alarms within the budget at prior 0, so the rule falls back to (0.5, 0.5) on
#: every fold; :func:`joint_weights` is the rule that chooses with each weight's own prior
#: (docs/results/weight_rule.md).
WEIGHT_GRID = tuple((n, f) for n in (0.5, 0.6, 0.7, 0.8, 0.9) for f in (0.4, 0.5, 0.6))
NEAR_RANGE = 20.0


def within_budget(rep: dict) -> bool:
    """Whether a report's false alarms per scan stay within :data:`FA_BUDGET` in every view."""
    ok = True
    for group, budget in FA_BUDGET.items():
        n = rep["scans"].get(group, 0)
        fa = sum(v for k, v in rep["false_alarms"].items() if k.startswith(group + "/"))
        ok &= not n or fa / n <= budget
    return ok


def choose_prior(real, probs: dict, folds: set[str]) -> float:
    """The prior of :data:`PRIOR_GRID` that the rule (:data:`FA_BUDGET`) picks on these folds' scans."""
    sub = on_folds(real, probs, folds)
    for b in PRIOR_GRID:
        if within_budget(evaluate(real, sub, b, ap=False)):
            return b
    return PRIOR_GRID[-1]


def nested_prior(real, probs: dict) -> tuple[dict, dict[str, float], float]:
    """(probabilities with each fold's own prior applied, {fold: prior}, the prior chosen on every fold):
    each fold's prior is chosen by :func:`choose_prior` on the other folds' scans only."""
    folds = sorted({d.fold for d in real if d.key in probs})
    chosen = {f: choose_prior(real, probs, set(folds) - {f}) for f in folds}
    out = {d.key: L.with_misc_prior(probs[d.key], L.CLASSES, chosen[d.fold]) for d in real if d.key in probs}
    return out, chosen, choose_prior(real, probs, set(folds))


def scan_weights(d, near: float, far: float) -> np.ndarray:
    """(K,) the PointNet's weight for each cluster of prepared scan d (:func:`delis.classify.shape.pointnet_weights`)."""
    return L.pointnet_weights(d.centroids, {"near": near, "far": far, "near_range": NEAR_RANGE})


def weighted(real, probs: dict, shape: dict, near: float, far: float) -> dict:
    """{scan: PointNet and shape probabilities combined with these range weights}."""
    return {d.key: L.combine(probs[d.key], shape[d.key], scan_weights(d, near, far))
            for d in real if d.key in probs and d.key in shape}


def named_at(real, probs: dict, folds: set[str], prior: float) -> tuple[int, bool]:
    """(objects found and named, whether the false alarms stay within :data:`FA_BUDGET`) of these
    probabilities on these folds' scans at this Misc prior."""
    rep = evaluate(real, on_folds(real, probs, folds), prior, ap=False)
    return sum(o["named"] for o in rep["objects"]), within_budget(rep)


def most_named(real, combos: dict, folds: set[str], fallback=None, prior=None):
    """The key of ``combos`` ({key: {scan: probabilities}}) whose probabilities find and name the most
    objects on these folds' scans with the false alarms within :data:`FA_BUDGET` (the first in
    ``combos``' order on a tie; ``fallback`` when none stays within it), at Misc prior 0 or, with
    ``prior``, at ``prior(probabilities, folds)``."""
    best, best_n = fallback, -1
    for key, probs in combos.items():
        n, ok = named_at(real, probs, folds, 0.0 if prior is None else prior(probs, folds))
        if ok and n > best_n:
            best, best_n = key, n
    return best


def nested_choice(real, combos: dict, fallback=None) -> tuple[dict, dict, object]:
    """(probabilities with each fold's own choice, {fold: choice}, the choice on every fold): each
    fold's key of ``combos`` is chosen by :func:`most_named` on the other folds' scans only."""
    first = next(iter(combos.values()))
    folds = sorted({d.fold for d in real if d.key in first})
    chosen = {f: most_named(real, combos, set(folds) - {f}, fallback) for f in folds}
    out = {d.key: combos[chosen[d.fold]][d.key] for d in real if d.key in first}
    return out, chosen, most_named(real, combos, set(folds), fallback)


def choose_weights(real, combos: dict, folds: set[str]) -> tuple[float, float]:
    """The (near, far) of :data:`WEIGHT_GRID` that the rule picks on these folds' scans."""
    return most_named(real, {w: combos[w] for w in WEIGHT_GRID}, folds, (0.5, 0.5))


def nested_weights(real, probs: dict, shape: dict):
    """(combined probabilities with each fold's own weights, {fold: (near, far)}, the weights chosen
    on every fold, {scan: (K,) PointNet weight per cluster}): each fold's weights are chosen by
    :func:`choose_weights` on the other folds' scans only."""
    combos = {w: weighted(real, probs, shape, *w) for w in WEIGHT_GRID}
    folds = sorted({d.fold for d in real if d.key in combos[WEIGHT_GRID[0]]})
    chosen = {f: choose_weights(real, combos, set(folds) - {f}) for f in folds}
    out, per_cluster = {}, {}
    for d in real:
        if d.key in combos[WEIGHT_GRID[0]]:
            w = chosen[d.fold]
            out[d.key] = combos[w][d.key]
            per_cluster[d.key] = scan_weights(d, *w)
    return out, chosen, choose_weights(real, combos, set(folds)), per_cluster


def default_chain_steps(real, probs: dict, shape: dict) -> tuple[dict, dict]:
    """({scan: probabilities} after the first step, after both) of eval_real's default chain from
    the PointNet's ``probs`` and the trees' ``shape``: the PointNet's weight chosen per fold on the
    other folds (:func:`nested_weights`), then the Misc prior chosen per fold on the other folds
    (:func:`nested_prior`). Evaluate the second at prior 0; the first at fixed priors is the
    chain's trade."""
    weighted = nested_weights(real, probs, shape)[0]
    return weighted, nested_prior(real, weighted)[0]


def default_chain(real, probs: dict, shape: dict) -> dict:
    """{scan: probabilities} of eval_real's default chain (:func:`default_chain_steps`' second)."""
    return default_chain_steps(real, probs, shape)[1]


def joint_weights(real, probs: dict, shape: dict):
    """(combined probabilities with each fold's own weights, {fold: (near, far)}, {(near, far): (named,
    within the budget, prior) on every fold}): the weights of :data:`WEIGHT_GRID` chosen per fold on
    the other folds by the most objects found and named at the prior :func:`choose_prior` picks for
    those weights on the same folds, with the false alarms within :data:`FA_BUDGET` (the first in
    the grid's order on a tie; (0.5, 0.5) when none stays within it)."""
    combos = {w: weighted(real, probs, shape, *w) for w in WEIGHT_GRID}
    folds = sorted({d.fold for d in real if d.key in combos[WEIGHT_GRID[0]]})

    def prior(p, fs):
        return choose_prior(real, p, fs)

    chosen = {f: most_named(real, combos, set(folds) - {f}, (0.5, 0.5), prior) for f in folds}
    out = {d.key: combos[chosen[d.fold]][d.key] for d in real if d.key in combos[WEIGHT_GRID[0]]}
    every = {}
    for w in WEIGHT_GRID:
        b = prior(combos[w], set(folds))
        every[w] = (*named_at(real, combos[w], set(folds), b), b)
    return out, chosen, every
