"""Online multi-object tracking of delis's clusters, scan by scan in time order.

Every cluster of every scan gets a track id. The rule, per scan:

1. **Predict** every live track with a constant-velocity Kalman filter (:mod:`delis.track.kalman`)
   in the tracking frame: the world frame where the scans' poses are known (oxts, or LiDAR
   odometry), otherwise the sensor frame (then a parked car moves at the ego car's speed, which a
   constant-velocity model follows as long as the ego car does not turn sharply).
2. **Match** clusters to tracks on their bird's-eye box centres: the cost is the pair's negative
   log-likelihood under the track's predicted position (the squared Mahalanobis distance plus
   ``log det S``, :func:`delis.track.kalman.gated_pairs`); pairs beyond the gate (chi-square on
   the Mahalanobis distance, 2 degrees of freedom, :attr:`TrackConfig.gate`) or farther than
   :attr:`TrackConfig.max_distance` metres are not allowed; the assignment that minimises the
   sum is :func:`scipy.optimize.linear_sum_assignment`'s.
3. **Birth**: every cluster left unmatched starts a track. A track is *confirmed* once it has
   been matched in :attr:`TrackConfig.min_hits` scans; only confirmed tracks go to the KITTI
   tracking files (every cluster still carries its track id in the npz and JSON Lines).
4. **Death**: a track missed in more than :attr:`TrackConfig.max_age` consecutive scans is
   ended; its id is never used again.

Naming by the track: each view adds its class probabilities to the track, weighted by
``sqrt(n_points)`` (a near, dense view counts more than a far sparse one). Online (what a car
driving would know), a track **keeps a sure name**: once one of its views so far named Car,
Pedestrian or Cyclist with probability >= :attr:`TrackConfig.keep_prob` (the class with most such
views), its later views take that name, while each gives it at least :attr:`TrackConfig.keep_floor`
(a view that rules it out, a car's track that has passed on to a pole, is named as below). Before
that, or for such a view, the class comes from the track's weighted mean probabilities so far
averaged half and half with the view's own (:func:`online_probs`). :func:`online_classes` is the
rule; ``delis eval`` applies the same one to recorded tracks. Offline
(:meth:`Tracker.offline_classes`) the class comes from the weighted mean over the whole track.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kalman


def view_weight(n_points) -> np.ndarray:
    """(K,) weight of each view in its track's naming: ``sqrt(n_points)``."""
    return np.sqrt(np.maximum(np.asarray(n_points, np.float64), 1.0))


def online_probs(track_mean: np.ndarray, view_probs: np.ndarray) -> np.ndarray:
    """(K, C) each view's online probabilities where its track keeps no sure name (see
    :func:`online_classes`): the mean of its track's probabilities so far (this view included,
    :func:`view_weight`-weighted) and the view's own, half and half. Chosen on tracking sequence 0000
    among seven rules (docs/results/tracking.md); the track's mean alone lets a long far, sparse
    start (named Misc) hold a near object's name back for many scans."""
    return 0.5 * (np.asarray(track_mean, np.float64) + np.asarray(view_probs, np.float64))


def sure_classes(probs: np.ndarray, misc: int | None, keep_prob: float) -> np.ndarray:
    """(K,) the class each view names surely enough for its track to keep (its most probable class
    other than ``misc``, where that reaches ``keep_prob``), or -1."""
    if not len(probs):
        return np.zeros(0, np.int64)
    q = np.array(probs, np.float64, copy=True).reshape(len(probs), -1)
    if misc is not None and q.shape[1] > 1:
        q[:, misc] = -1.0
    c = q.argmax(1)
    return np.where(q[np.arange(len(q)), c] >= keep_prob, c, -1).astype(np.int64)


def online_classes(mix: np.ndarray, probs: np.ndarray, sure_counts: np.ndarray, sure_sums: np.ndarray,
                   keep_floor: float) -> tuple[np.ndarray, np.ndarray]:
    """The online names of K views: ``mix`` (K, C) :func:`online_probs`, ``probs`` (K, C) the views'
    own, ``sure_counts`` / ``sure_sums`` (K, C) each view's track's count of sure views per class so
    far (this view counted) and the sum of their probabilities of it. A track with a sure view keeps
    the class with most of them, with the mean probability those views gave it as the score, while
    the view gives it >= ``keep_floor``; otherwise the class and score are ``mix``'s.
    Returns (class ids (K,), scores (K,))."""
    K = len(mix)
    rows = np.arange(K)
    cls = mix.argmax(1) if K else np.zeros(0, np.int64)
    score = mix[rows, cls] if K else np.zeros(0)
    if K:
        kept = sure_counts.argmax(1)
        keep = (sure_counts[rows, kept] >= 1) & (probs[rows, kept] >= keep_floor)
        cls = np.where(keep, kept, cls)
        score = np.where(keep, sure_sums[rows, kept] / np.maximum(sure_counts[rows, kept], 1), score)
    return cls.astype(np.int64), score


@dataclass(frozen=True)
class TrackConfig:
    """Tracker settings (the tracking ones chosen a priori, not tuned on a reported drive, see
    docs/results/tracking.md; the two naming ones, last, were chosen on the labelled sequences).

    dt: seconds between scans (KITTI: 10 Hz).
    accel_std: the filter's process noise, m/s^2 of unmodelled acceleration.
    meas_std: box-centre noise near the sensor, metres; ``meas_std_per_m`` is added per metre of range.
    init_vel_std: a new track's velocity uncertainty, m/s (in the sensor frame static objects move
        at the ego car's speed, so this must cover it).
    gate: squared Mahalanobis distance beyond which a cluster may not join a track (9.21: the 99%
        point of chi-square with 2 degrees of freedom).
    max_distance: nor farther than this from the predicted position, metres.
    max_age: a track missed in more than this many consecutive scans dies.
    min_hits: a track is confirmed (written to the KITTI tracking files) once matched this often.
    moving_speed: a track faster than this (m/s, world frame) takes its heading from its motion.
    keep_prob: a view that names a class other than Misc with at least this probability gives its
        track that name to keep, online (see the module docstring).
    keep_floor: a kept name holds for a view that gives it at least this probability.
    Both naming settings were chosen on the three labelled sequences together, among the rules of
    docs/results/online_rules.md (which also gives their figures held out, each sequence's rule
    chosen on the other two).
    """

    dt: float = 0.1
    accel_std: float = 4.0
    meas_std: float = 0.25
    meas_std_per_m: float = 0.01
    init_vel_std: float = 8.0
    gate: float = 9.21
    max_distance: float = 3.0
    max_age: int = 2
    min_hits: int = 2
    moving_speed: float = 2.0
    keep_prob: float = 0.7
    keep_floor: float = 0.01


class Tracker:
    """The tracks of one sequence. ``step`` once per scan, in time order.

    n_classes: C, the length of the probability vectors the clusters carry; misc: the index of the
    class a track never keeps as a sure name (Misc), or None.
    """

    def __init__(self, n_classes: int, cfg: TrackConfig = TrackConfig(), misc: int | None = None):
        self.cfg = cfg
        self.C = int(n_classes)
        self.misc = misc
        self.X = np.zeros((0, 4))
        self.P = np.zeros((0, 4, 4))
        self.ids = np.zeros(0, np.int64)
        self.hits = np.zeros(0, np.int64)
        self.misses = np.zeros(0, np.int64)
        self.sum_w = np.zeros(0)
        self.sum_wp = np.zeros((0, self.C))
        self.sure_n = np.zeros((0, self.C))
        self.sure_p = np.zeros((0, self.C))
        self.best_n = np.zeros((0, self.C), np.int64)      # per class: the densest view's points
        self.best_size = np.zeros((0, self.C, 3))          # and its box size
        self.next_id = 0
        self.scans = 0
        #: track id -> (sum of weights, weighted sum of probabilities (C,)), for every track ever
        self.totals: dict[int, tuple[float, np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self.ids)

    def step(self, centres: np.ndarray, n_points: np.ndarray, probs: np.ndarray,
             sizes: np.ndarray | None = None, ranges: np.ndarray | None = None,
             size_classes: np.ndarray | None = None) -> dict:
        """One scan's clusters -> their tracks.

        centres: (K, 2) box centres in the tracking frame; n_points: (K,); probs: (K, C) class
        probabilities; sizes: (K, 3) box ``l w h``, each of the class ``size_classes`` (K,) gives (-1:
        a size of no class, a Misc cluster's fitted box; default: each view's most probable class),
        kept per class from each track's densest view of that class;
        ranges: (K,) distance from the sensor, metres (for the measurement noise; default 0).

        Returns arrays (K,): ``track_ids``, ``class_ids`` (online: the track's class so far),
        ``scores`` (the track's mean probability of that class), ``hits`` (scans the track has
        been matched in, this one included), ``confirmed`` (bool), ``velocity`` (K, 2) the track's
        filtered velocity in the tracking frame, and ``best_size`` (K, 3): the size of the densest view
        of the track named as this cluster now is (zeros where none).
        """
        cfg = self.cfg
        Z = np.asarray(centres, np.float64).reshape(-1, 2)
        K = len(Z)
        n = np.asarray(n_points, np.float64).reshape(K)
        probs = np.asarray(probs, np.float64).reshape(K, self.C)
        sizes = np.zeros((K, 3)) if sizes is None else np.asarray(sizes, np.float64).reshape(K, 3)
        rng = np.zeros(K) if ranges is None else np.asarray(ranges, np.float64).reshape(K)
        r = cfg.meas_std + cfg.meas_std_per_m * rng
        if self.scans:
            self.X, self.P = kalman.predict(self.X, self.P, cfg.dt, cfg.accel_std)
        self.scans += 1
        # association
        rows = cols = np.zeros(0, np.int64)
        if len(self) and K:
            from scipy.optimize import linear_sum_assignment

            ti, mi, nll = kalman.gated_pairs(self.X, self.P, Z, r, cfg.max_distance, cfg.gate)
            if len(ti):
                ur, ir = np.unique(ti, return_inverse=True)
                uc, ic = np.unique(mi, return_inverse=True)
                cost = np.full((len(ur), len(uc)), 1e6)
                cost[ir, ic] = nll
                rr, cc = linear_sum_assignment(cost)
                keep = cost[rr, cc] < 1e6
                rows, cols = ur[rr[keep]], uc[cc[keep]]
        track_of = np.full(K, -1, np.int64)
        track_of[cols] = rows
        # update the matched tracks
        if len(rows):
            Xm, Pm = kalman.update(self.X[rows], self.P[rows], Z[cols], r[cols])
            self.X[rows], self.P[rows] = Xm, Pm
        matched = np.zeros(len(self), bool)
        matched[rows] = True
        self.misses[~matched] += 1
        self.misses[matched] = 0
        self.hits[matched] += 1
        # births
        new = np.flatnonzero(track_of < 0)
        if len(new):
            m = len(new)
            X0 = np.zeros((m, 4))
            X0[:, :2] = Z[new]
            P0 = np.zeros((m, 4, 4))
            P0[:, 0, 0] = P0[:, 1, 1] = r[new] ** 2
            P0[:, 2, 2] = P0[:, 3, 3] = cfg.init_vel_std ** 2
            start = len(self)
            self.X = np.concatenate([self.X, X0])
            self.P = np.concatenate([self.P, P0])
            self.ids = np.concatenate([self.ids, self.next_id + np.arange(m)])
            self.next_id += m
            self.hits = np.concatenate([self.hits, np.ones(m, np.int64)])
            self.misses = np.concatenate([self.misses, np.zeros(m, np.int64)])
            self.sum_w = np.concatenate([self.sum_w, np.zeros(m)])
            self.sum_wp = np.concatenate([self.sum_wp, np.zeros((m, self.C))])
            self.sure_n = np.concatenate([self.sure_n, np.zeros((m, self.C))])
            self.sure_p = np.concatenate([self.sure_p, np.zeros((m, self.C))])
            self.best_n = np.concatenate([self.best_n, np.zeros((m, self.C), np.int64)])
            self.best_size = np.concatenate([self.best_size, np.zeros((m, self.C, 3))])
            track_of[new] = start + np.arange(m)
        # naming: every view adds its probabilities
        w = view_weight(n)
        np.add.at(self.sum_w, track_of, w)
        np.add.at(self.sum_wp, track_of, w[:, None] * probs)
        sc = (probs.argmax(1) if K else np.zeros(0, np.int64)) if size_classes is None else \
            np.asarray(size_classes, np.int64).reshape(K)
        has = sc >= 0
        denser = np.zeros(K, bool)
        denser[has] = n[has] > self.best_n[track_of[has], sc[has]]
        self.best_n[track_of[denser], sc[denser]] = n[denser].astype(np.int64)
        self.best_size[track_of[denser], sc[denser]] = sizes[denser]
        sure = sure_classes(probs, self.misc, cfg.keep_prob)
        s = sure >= 0
        np.add.at(self.sure_n, (track_of[s], sure[s]), 1.0)
        np.add.at(self.sure_p, (track_of[s], sure[s]), probs[s, sure[s]])
        mean = self.sum_wp[track_of] / self.sum_w[track_of][:, None] if K else np.zeros((0, self.C))
        cls, score = online_classes(online_probs(mean, probs), probs, self.sure_n[track_of], self.sure_p[track_of],
                                    cfg.keep_floor)
        out = {"track_ids": self.ids[track_of].copy(), "class_ids": cls.astype(np.int32),
               "scores": score.astype(np.float32),
               "hits": self.hits[track_of].copy(),
               "confirmed": (self.hits[track_of] >= cfg.min_hits) | (self.scans <= cfg.min_hits),
               "velocity": self.X[track_of, 2:4].copy(), "best_size": self.best_size[track_of, cls].copy()}
        for j in np.unique(track_of):
            self.totals[int(self.ids[j])] = (float(self.sum_w[j]), self.sum_wp[j].copy())
        # deaths
        alive = self.misses <= cfg.max_age
        if not alive.all():
            for name in ("X", "P", "ids", "hits", "misses", "sum_w", "sum_wp", "sure_n", "sure_p", "best_n",
                         "best_size"):
                setattr(self, name, getattr(self, name)[alive])
        return out

    def offline_classes(self) -> dict[int, tuple[int, float]]:
        """track id -> (class id, score) over the whole track (call after the last scan)."""
        out = {}
        for tid, (sw, swp) in self.totals.items():
            mean = swp / max(sw, 1e-12)
            c = int(mean.argmax())
            out[tid] = (c, float(mean[c]))
        return out
