"""Tracking on classified :class:`~delis.clusters.Segments`: one :class:`SequenceTracker` per sequence.

``add(segments, pose)`` once per scan in time order returns the segments with ``track_ids`` set,
``class_ids``/``scores`` the track's (online) and the scan's own in ``single_class_ids`` /
``single_scores``. Boxes follow the track's class: a cluster whose track is named otherwise than
the scan named it gets that class's box (:func:`delis.boxes.fit_named_boxes`); a named track keeps
the box size of its densest view that the scan named so; and a track that moves (world frame, so
only with poses) takes its heading from its motion: the L-shape heading where it agrees within 30
degrees (its sense turned to the motion's), otherwise the motion's own.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..geometry import wrap_angle
from .ego import world_xy
from .tracker import Tracker, TrackConfig

#: classes that get named boxes and go to the KITTI tracking files
NAMED = ("Car", "Pedestrian", "Cyclist")


def rename(segs, class_ids: np.ndarray, scores: np.ndarray):
    """A copy of classified ``segs`` named ``class_ids`` (K,) with ``scores`` (K,): boxes of the
    clusters whose class changed are made again for the new class. The scan's own classes and
    scores are kept in ``single_class_ids``/``single_scores`` (the first time)."""
    out = dataclasses.replace(segs)
    if out.single_class_ids is None:
        out.single_class_ids = np.asarray(segs.class_ids, np.int32).copy()
        out.single_scores = np.asarray(segs.scores, np.float32).copy()
    class_ids = np.asarray(class_ids, np.int32)
    changed = np.flatnonzero(class_ids != np.asarray(segs.class_ids))
    boxes = np.asarray(segs.boxes, np.float32).reshape(-1, 7).copy()
    if len(changed) and segs.fitted_boxes is not None:
        from ..boxes import BoxConfig, cluster_ground, fit_named_boxes

        names = [str(segs.class_names[c]) for c in class_ids[changed]]
        fitted = np.asarray(segs.fitted_boxes, np.float32)[changed]
        ctx = None if segs.context is None else np.asarray(segs.context)[changed]
        ground = cluster_ground(ctx, fitted)
        boxes[changed] = fit_named_boxes(np.asarray(segs.raw_points, np.float32)[changed], fitted, names,
                                         BoxConfig(), ground)
    out.class_ids = class_ids
    out.scores = np.asarray(scores, np.float32)
    out.boxes = boxes
    return out


class SequenceTracker:
    """Tracks the clusters of one sequence (see the module docstring)."""

    def __init__(self, cfg: TrackConfig = TrackConfig()):
        self.cfg = cfg
        self.tracker: Tracker | None = None
        self.class_names: list[str] | None = None
        self.is_named: np.ndarray | None = None   # (C,) bool: the class is one of NAMED
        self.rows: list[tuple] = []   # (frame number, track id, box (7,), class id, score, confirmed)

    def add(self, segs, pose: np.ndarray | None = None, frame_number: int | None = None):
        """Track one scan's classified segments; ``pose`` (4, 4) Velodyne -> world or None."""
        if segs.class_scores is None:
            raise ValueError("tracking needs classified segments (class_scores)")
        if self.tracker is None:
            self.class_names = [str(c) for c in segs.class_names]
            self.is_named = np.array([c in NAMED for c in self.class_names], bool)
            misc = self.class_names.index("Misc") if "Misc" in self.class_names else None
            self.tracker = Tracker(len(self.class_names), self.cfg, misc)
        boxes = np.asarray(segs.boxes, np.float64).reshape(-1, 7)
        centres = world_xy(pose, boxes[:, :3])
        # a box's size is of the class the scan named it (Car, Pedestrian, Cyclist); a Misc cluster's
        # fitted box is no car's size
        own = np.asarray(segs.class_ids, np.int64)
        sized = self.is_named[own]
        res = self.tracker.step(centres, segs.n_points, segs.class_scores, boxes[:, 3:6],
                                np.hypot(boxes[:, 0], boxes[:, 1]), np.where(sized, own, -1))
        out = rename(segs, res["class_ids"], res["scores"])
        out.track_ids = res["track_ids"].astype(np.int64)
        out.pose = None if pose is None else np.asarray(pose, np.float64)
        b = np.asarray(out.boxes, np.float64)
        named = self.is_named[np.asarray(out.class_ids, np.int64)]
        # size from the track's densest view named its class
        big = named & (res["best_size"][:, 0] > 0)
        b[big, 3:6] = res["best_size"][big]
        # heading from the motion, where the track moves (world frame only)
        if pose is not None:
            v = np.column_stack([res["velocity"], np.zeros(len(b))]) @ pose[:3, :3]   # world -> Velodyne
            speed = np.hypot(v[:, 0], v[:, 1])
            moving = named & (speed > self.cfg.moving_speed) & (res["hits"] >= 4)
            for k in np.flatnonzero(moving):
                ym = np.arctan2(v[k, 1], v[k, 0])
                cands = np.array([b[k, 6], b[k, 6] + np.pi])
                diff = np.abs(wrap_angle(cands - ym))
                j = int(diff.argmin())
                b[k, 6] = wrap_angle(cands[j] if diff[j] < np.radians(30) else ym)
        out.boxes = b.astype(np.float32)
        if frame_number is not None:
            for k in range(len(out)):
                self.rows.append((int(frame_number), int(out.track_ids[k]), b[k].copy(), int(out.class_ids[k]),
                                  float(out.scores[k]), bool(res["confirmed"][k])))
        return out

    def offline_classes(self) -> dict[int, tuple[int, float]]:
        """track id -> (class id, score) over the whole track (after the last scan)."""
        return {} if self.tracker is None else self.tracker.offline_classes()

    def kitti_rows(self, calib, offline: bool = False) -> list:
        """The KITTI tracking rows (frame, track id, KittiObject) of the confirmed named tracks whose
        boxes project into the image (camera frame, through ``calib``)."""
        from ..io.kitti import velo_boxes_to_objects

        if calib is None or not self.rows:
            return []
        final = self.offline_classes() if offline else {}
        keep = []
        for f, t, box, c, s, conf in self.rows:
            if offline and t in final:
                c, s = final[t]
            if conf and self.class_names[c] in NAMED:
                keep.append((f, t, box, self.class_names[c], s))
        if not keep:
            return []
        objs = velo_boxes_to_objects(np.array([r[2] for r in keep]), calib, [r[3] for r in keep],
                                     [r[4] for r in keep])
        return [(r[0], r[1], o) for r, o in zip(keep, objs) if o.bbox[2] > o.bbox[0] and o.bbox[3] > o.bbox[1]]
