"""Online naming rules for tracks, compared held out (``scripts/eval/online_rules.py``).

``delis track`` names a cluster online by its track's scans so far (:func:`delis.track.tracker.
online_classes`). Here a family of rules is run on the same recorded tracks, read from ``delis
track`` outputs made with each sequence's own fold models (:mod:`.heldout_tracking`), and one rule is
chosen per sequence on the *other* sequences (:func:`nested_choice`). A rule sees, view by view in
time order, the view's class probabilities and point count, and keeps what it likes per track; it
returns the view's class. Nothing here is on the shipped path; the shipped rule is one of the family
(:data:`SHIPPED` names it), chosen on the three labelled sequences together on 2026-12-24.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np

from ..evaluate.tracking import CLASSES, found_and_named, track_namings

#: a rule: (the track's state dict, the view's probabilities (C,), its point count, Misc's index) -> class
Rule = Callable[[dict, np.ndarray, int, int], int]


def single(state: dict, p: np.ndarray, n: int, misc: int) -> int:
    """The view alone."""
    return int(p.argmax())


def _mean_so_far(state: dict, p: np.ndarray, n: int) -> np.ndarray:
    """Add this view to the track's :func:`~delis.track.tracker.view_weight`-weighted sum of
    probabilities (``state``) and return the mean so far, this view counted."""
    from ..track.tracker import view_weight

    w = float(view_weight(n))
    state["w"] = state.get("w", 0.0) + w
    state["p"] = state.get("p", 0.0) + w * p
    return state["p"] / state["w"]


def track_mean(state: dict, p: np.ndarray, n: int, misc: int) -> int:
    """The track's ``sqrt(n)``-weighted mean probability so far, without the view's own half."""
    return int(_mean_so_far(state, p, n).argmax())


def _kept_name(state: dict, p: np.ndarray, misc: int, tau: float, k: int) -> int | None:
    """The class a track keeps once ``k`` of its views so far named Car, Pedestrian or Cyclist with
    probability >= ``tau`` (the class with most such views; a sure view as
    :func:`delis.track.tracker.sure_classes` finds it), counting this view; None before."""
    from ..track.tracker import sure_classes

    count = state.setdefault("count", np.zeros(len(p)))
    c = int(sure_classes(p[None], misc, tau)[0])
    if c >= 0:
        count[c] += 1
    return int(count.argmax()) if count.max() >= k else None


def sticky(tau: float, k: int) -> Rule:
    """A track keeps Car, Pedestrian or Cyclist once ``k`` of its views so far named that class with
    probability >= ``tau`` (the class with most such views); before that, the view alone."""
    def rule(state, p, n, misc):
        c = _kept_name(state, p, misc, tau, k)
        return int(p.argmax()) if c is None else c
    return rule


def half_and_half(state: dict, p: np.ndarray, n: int, misc: int) -> int:
    """:func:`delis.track.tracker.online_probs` (half the track's ``sqrt(n)``-weighted mean so far,
    half the view): ``delis track``'s online rule until 2026-12-24."""
    from ..track.tracker import online_probs

    return int(online_probs(_mean_so_far(state, p, n), p).argmax())


def sticky_while_plausible(tau: float, k: int, floor: float) -> Rule:
    """:func:`sticky`, but before a name is kept :func:`half_and_half` instead of the view alone, and
    a kept name holds only while the view itself gives that class a probability of at least
    ``floor``; a view that rules the class out (a car's track that has passed on to a pole, say) is
    named by :func:`half_and_half`, and the name comes back with the next plausible view. With
    ``delis track``'s settings (:class:`~delis.track.tracker.TrackConfig`'s ``keep_prob`` and
    ``keep_floor``, one view) it is the shipped rule."""
    def rule(state, p, n, misc):
        half = half_and_half(state, p, n, misc)   # every view joins the track's mean
        c = _kept_name(state, p, misc, tau, k)
        return half if c is None or p[c] < floor else c
    return rule


def sticky_else_half(tau: float, k: int) -> Rule:
    """:func:`sticky`, but before a name is kept :func:`half_and_half` instead of the view alone (a
    kept name holds for every view: :func:`sticky_while_plausible` with no floor)."""
    return sticky_while_plausible(tau, k, 0.0)


def vote(tau: float, misc_tau: float) -> Rule:
    """Confident views vote: a view whose top class reaches ``tau`` (Misc: ``misc_tau``) gives that
    class a vote; the track takes the class with most votes so far, the view alone until the first."""
    def rule(state, p, n, misc):
        votes = state.setdefault("votes", np.zeros(len(p)))
        c = int(p.argmax())
        if p[c] >= (misc_tau if c == misc else tau):
            votes[c] += 1
        return int(votes.argmax()) if votes.max() > 0 else c
    return rule


def _sticky_name(tau: float, k: int, tail: str = "") -> str:
    return f"sticky: {k} view{'s' if k > 1 else ''} >= {tau:g}{tail}"


def _while_name(tau: float, k: int, floor: float) -> str:
    return _sticky_name(tau, k, f", else half and half, while the view gives it >= {floor:g}")


def _shipped_name() -> str:
    from ..track.tracker import TrackConfig

    c = TrackConfig()
    return f"shipped ({_while_name(c.keep_prob, 1, c.keep_floor)})"


SHIPPED = _shipped_name()
HALF = "half and half (the track's mean so far and the view; shipped until 2026-12-24)"


def family() -> dict[str, Rule | None]:
    """The rules compared, by name; ``None`` is the shipped rule (:func:`track_namings`)."""
    rules: dict[str, Rule | None] = {SHIPPED: None, "the view alone": single, HALF: half_and_half,
                                     "the track's mean": track_mean}
    for tau, k in itertools.product((0.5, 0.6, 0.7, 0.8, 0.9), (1, 2, 3, 4)):
        rules[_sticky_name(tau, k)] = sticky(tau, k)
    for tau, k in itertools.product((0.5, 0.7, 0.9), (1, 2)):
        rules[_sticky_name(tau, k, ", else half and half")] = sticky_else_half(tau, k)
    for tau, k, floor in itertools.product((0.5, 0.7, 0.9), (1, 2), (0.01, 0.05, 0.1)):
        rules[_while_name(tau, k, floor)] = sticky_while_plausible(tau, k, floor)
    for tau, m in itertools.product((0.5, 0.7, 0.9), (0.5, 0.7, 0.9, 0.99)):
        rules[f"vote: >= {tau:g}, Misc >= {m:g}"] = vote(tau, m)
    return rules


def apply(frames: list[dict], rule: Rule | None) -> dict:
    """:func:`found_and_named` of one sequence's frame records with ``rule`` as the online naming
    (the ``offline`` column is then the shipped offline naming)."""
    track_namings(frames)
    if rule is not None:
        misc = frames[0]["class_names"].index("Misc") if frames else 0
        states: dict[int, dict] = {}
        for f in frames:
            f["online"] = np.array([rule(states.setdefault(int(t), {}), np.asarray(f["class_scores"][j], np.float64),
                                         int(f["n_points"][j]), misc) for j, t in enumerate(f["track_ids"])], np.int64)
    return found_and_named(frames)


def nested_choice(table: dict[tuple[str, str], dict], sequences: list[str], rules: list[str]) -> dict[str, str]:
    """{sequence: the rule chosen for it on the other sequences}: the most views named there among
    the rules with no more false alarms than the view alone there (ties: fewer false alarms, then
    the earlier rule, the shipped one first). ``table[(sequence, rule)]`` is :func:`apply`'s."""
    out = {}
    for s in sequences:
        others = [o for o in sequences if o != s]
        best, key = None, None
        for r in rules:
            named = sum(table[(o, r)]["online"] for o in others)
            fa = sum(table[(o, r)]["false_alarms"]["online"] for o in others)
            budget = sum(table[(o, r)]["false_alarms"]["single"] for o in others)
            if fa <= budget and (key is None or (named, -fa) > key):
                best, key = r, (named, -fa)
        out[s] = best or SHIPPED
    return out


def chosen_on_all(table: dict[tuple[str, str], dict], sequences: list[str], rules: list[str]) -> str:
    """The rule :func:`nested_choice`'s criterion picks on all ``sequences`` together (what
    ``delis track`` ships is chosen so; its held-out figures are :func:`nested_choice`'s)."""
    best, key = SHIPPED, None
    for r in rules:
        named = sum(table[(s, r)]["online"] for s in sequences)
        fa = sum(table[(s, r)]["false_alarms"]["online"] for s in sequences)
        if fa <= sum(table[(s, r)]["false_alarms"]["single"] for s in sequences) and (key is None or (named, -fa) > key):
            best, key = r, (named, -fa)
    return best


def evidence(frames: list[dict], tau: float = 0.9) -> dict:
    """Why track rules trade found objects for false alarms. Of the tracks that hold a found labelled
    object: how many have a view named Misc with probability >= ``tau`` that is denser than every
    view that named the object's class so, and how many also hold a background view (the track
    went from the object to something else, and takes its name along). Of the background tracks
    (no found object; a view in the camera's view within 40 m, as the false alarms count): how many
    have a view named Car, Pedestrian or Cyclist with probability >= ``tau`` anywhere (a name such
    a track keeps when it comes into the counted region)."""
    names = frames[0]["class_names"] if frames else []
    misc = names.index("Misc") if names else 0
    obj: dict[int, str] = {}
    for f in frames:
        for r in f["objects"]:
            if r["status"] == "found" and r["type"] in CLASSES:
                obj.setdefault(int(f["track_ids"][r["cluster"]]), r["type"])
    views: dict[int, list[tuple[int, np.ndarray, bool]]] = {}
    for f in frames:
        for j, t in enumerate(f["track_ids"]):
            views.setdefault(int(t), []).append((int(f["n_points"][j]), np.asarray(f["class_scores"][j]),
                                                 bool(f["background"][j])))
    out = {"object_tracks": 0, "object_tracks_dense_misc": 0, "object_tracks_background": 0, "background_tracks": 0,
           "background_tracks_sure": 0}
    for t, vs in views.items():
        if t in obj:
            c = names.index(obj[t])
            right = max((n for n, p, _ in vs if p[c] >= tau), default=0)
            out["object_tracks"] += 1
            out["object_tracks_dense_misc"] += any(p[misc] >= tau and n > right for n, p, _ in vs)
            out["object_tracks_background"] += any(bg for *_, bg in vs)
        elif any(bg for *_, bg in vs):
            out["background_tracks"] += 1
            out["background_tracks_sure"] += any(np.delete(p, misc).max() >= tau for _, p, _ in vs)
    return out
