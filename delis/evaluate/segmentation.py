"""Segmentation quality: for each ground-truth object, its best cluster by point IoU.

Ground-truth points of an object are its SemanticKITTI instance points where the scan has
them, else the scan's points inside its KITTI box. A cluster is a set of points with one
predicted label. For each object:

- ``iou``: the largest |object ∩ cluster| / |object ∪ cluster| over the clusters;
- found: iou >= ``iou_threshold`` (0.5);
- otherwise one of three reasons, in this order:
  ``merged``: the cluster holding most of the object's clustered points has most of
  its own points outside the object; ``split``: two or more clusters that lie mostly
  inside the object share its points; ``missed``: neither (removed as ground, cropped,
  filtered by size, or too sparse).

Figures are given per class (KITTI types as labelled) and per distance band of the object's
centre (BEV range).

Where the ground truth labels every point (SemanticKITTI), the over- and under-segmentation
entropies of TRAVEL (Oh et al., RA-L 2022) are computed too, with the ground-truth clusters as
that paper's evaluation builds them (see :func:`entropy_gt_clusters`, :func:`segmentation_entropy`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

BANDS = ((0.0, 20.0, "0-20m"), (20.0, 40.0, "20-40m"), (40.0, np.inf, "40m+"))


@dataclass(frozen=True)
class SegEvalConfig:
    """iou_threshold: found when the best cluster's point IoU reaches this.
    min_gt_points: objects with fewer points in the scan are left out (too sparse to judge).
    box_margin: metres added around KITTI boxes when collecting their points."""

    iou_threshold: float = 0.5
    min_gt_points: int = 20
    box_margin: float = 0.0


def band_of(r: float) -> str:
    for lo, hi, name in BANDS:
        if lo <= r < hi:
            return name
    return BANDS[-1][2]


def object_point_sets(scan, margin: float = 0.0) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """[(type, point indices, box (7,))] for the labelled objects of a scan: the points of its
    instance where the scan has per-point labels (SemanticKITTI; ``delis simulate``'s scans,
    :func:`delis.io.objects.label_instances`), else the points inside its box."""
    from ..geometry import points_in_boxes

    if scan.gt_boxes is None or not len(scan.gt_boxes):
        return []
    ids = scan.extra.get("gt_instance_ids")   # a simulated scan: each object's own points
    if ids is not None and scan.instance is not None:
        return [(t, np.flatnonzero(scan.instance == i), b) for t, i, b in zip(scan.gt_types, ids, scan.gt_boxes)]
    keys = scan.extra.get("gt_instance_keys")
    if keys is not None and scan.instance is not None:
        k = (scan.semantic.astype(np.int64) << 16) | scan.instance.astype(np.int64)
        return [(t, np.flatnonzero(k == key), b) for t, key, b in zip(scan.gt_types, keys, scan.gt_boxes)]
    inside = points_in_boxes(scan.points, scan.gt_boxes, margin)
    return [(t, np.flatnonzero(m), b) for t, m, b in zip(scan.gt_types, inside, scan.gt_boxes)]


def match_objects(labels: np.ndarray, objects, cfg: SegEvalConfig = SegEvalConfig()) -> list[dict]:
    """Per-object match records for one scan.

    labels: (N,) int32 predicted cluster per point (-1 none); objects from :func:`object_point_sets`.
    """
    valid = labels >= 0
    sizes = np.bincount(labels[valid], minlength=int(labels.max()) + 1 if valid.any() else 0)
    out = []
    for typ, idx, box in objects:
        n = len(idx)
        rec = {"type": typ, "n_points": int(n), "range": float(np.hypot(box[0], box[1])), "iou": 0.0,
               "cluster": -1, "status": "missed"}
        if n < cfg.min_gt_points:
            rec["status"] = "sparse"
            out.append(rec)
            continue
        lab = labels[idx]
        lab = lab[lab >= 0]
        if len(lab):
            ids, inter = np.unique(lab, return_counts=True)
            iou = inter / (n + sizes[ids] - inter)
            best = int(np.argmax(iou))
            rec["iou"], rec["cluster"] = float(iou[best]), int(ids[best])
            if iou[best] >= cfg.iou_threshold:
                rec["status"] = "found"
            else:
                top = int(np.argmax(inter))
                inside_share = inter / sizes[ids]
                if inter[top] >= 0.5 * len(lab) and inside_share[top] < 0.5:
                    rec["status"] = "merged"
                elif (inside_share >= 0.5).sum() >= 2:
                    rec["status"] = "split"
        out.append(rec)
    return out


def summarize(records: list[dict], max_range: float | None = None) -> dict:
    """Aggregate match records: {class: {band|"all": {n, found, recall, split, merged, missed, mean_iou}}}."""
    table: dict[str, dict[str, dict]] = {}

    def add(cls, band, r):
        d = table.setdefault(cls, {}).setdefault(band, {"n": 0, "found": 0, "split": 0, "merged": 0, "missed": 0,
                                                        "iou_sum": 0.0})
        d["n"] += 1
        d[r["status"]] += 1
        d["iou_sum"] += r["iou"]

    for r in records:
        if r["status"] == "sparse" or (max_range is not None and r["range"] >= max_range):
            continue
        for cls in (r["type"], "All"):
            add(cls, band_of(r["range"]), r)
            add(cls, "all", r)
    for cls in table.values():
        for d in cls.values():
            d["recall"] = 100.0 * d["found"] / d["n"] if d["n"] else None
            d["mean_iou"] = d.pop("iou_sum") / d["n"] if d["n"] else None
    return table


#: SemanticKITTI classes that are no object for OSE/USE: unlabeled, and the ground classes
#: (road, parking, sidewalk, other-ground, lane-marking, terrain), as in TRAVEL's evaluation.
ENTROPY_IGNORED_CLASSES = (0, 40, 44, 48, 49, 60, 72)


def entropy_gt_clusters(points: np.ndarray, semantic: np.ndarray, instance: np.ndarray, max_distance: float = 1.0,
                        min_size: int = 10) -> np.ndarray:
    """The ground-truth clusters of TRAVEL's OSE/USE: (N,) int64, 0 = none.

    Points of one semantic class and one instance id that are closer than ``max_distance``
    (1.0 m) are joined (a Euclidean clustering conditioned on the labels, so the many
    instance-less "building" or "vegetation" points fall into their connected pieces);
    pieces of fewer than ``min_size`` (10) points, and every point of an ignored class
    (:data:`ENTROPY_IGNORED_CLASSES`), get 0. These are the values the TRAVEL authors gave for
    their evaluation (url-kaist/TRAVEL issue 6, as used by UniBwTAS/continuous_clustering).
    """
    from ..segment.radius_graph import radius_labels

    key = (semantic.astype(np.int64) << 16) | instance.astype(np.int64)
    out = np.zeros(len(key), dtype=np.int64)
    use = ~np.isin(semantic, ENTROPY_IGNORED_CLASSES)
    xyz = np.ascontiguousarray(points[:, :3], dtype=np.float64)
    nxt = 1
    for k in np.unique(key[use]):
        idx = np.flatnonzero(key == k)
        lab = radius_labels(xyz[idx], max_distance)
        counts = np.bincount(lab)
        big = np.flatnonzero(counts >= min_size)
        ids = np.zeros(len(counts), dtype=np.int64)
        ids[big] = np.arange(nxt, nxt + len(big))
        nxt += len(big)
        out[idx] = ids[lab]
    return out


def _entropy_of_groups(groups: np.ndarray, values: np.ndarray, skip_pure_zero: bool) -> float:
    """Sum over the groups (ids > 0) of the entropy (natural log) of ``values`` inside the group.
    With ``skip_pure_zero``, groups whose values are all 0 are left out."""
    sel = groups > 0
    g, v = groups[sel], values[sel]
    if not len(g):
        return 0.0
    pairs, counts = np.unique(np.stack([g, v]), axis=1, return_counts=True)
    gid = pairs[0]
    size = np.zeros(int(gid.max()) + 1)
    np.add.at(size, gid, counts)
    frac = counts / size[gid]
    h = -frac * np.log(frac)
    if skip_pure_zero:
        nonzero = np.zeros(len(size), dtype=bool)
        nonzero[gid[pairs[1] != 0]] = True
        h = h[nonzero[gid]]
    return float(h.sum())


def segmentation_entropy(gt: np.ndarray, pred: np.ndarray) -> tuple[float, float]:
    """TRAVEL's (OSE, USE) for one scan; gt from :func:`entropy_gt_clusters` (0 = none), pred the
    predicted cluster per point (-1 = none).

    OSE = sum over ground-truth clusters of the entropy of the predicted labels of its points
    ("none" counts as one label); USE = sum over predicted clusters that hold any ground-truth
    cluster point of the entropy of the ground-truth labels of its points ("none" counts as one).
    Both are sums per scan, not means per cluster; lower is better.
    """
    p = np.where(pred >= 0, pred.astype(np.int64) + 1, 0)
    return _entropy_of_groups(gt, p, False), _entropy_of_groups(p, gt, True)


def _load_frame(item):
    """(scan, segments, prediction path) of a (dataset, index, prediction path) item; no segments
    (None) for a frame without ground truth (its prediction is not read)."""
    from ..io.segments import read_segments

    ds, i, pred = item
    scan = ds[i]
    if scan.gt_boxes is None:
        return scan, None, pred
    return scan, read_segments(pred), pred


class FrameMatch:
    """The per-frame work of :func:`evaluate_segmentation` (picklable; runs in a worker with
    ``jobs``): (scan, segments, prediction path) -> (frame, match records, entropy record or
    None), or None for a frame without ground truth."""

    def __init__(self, cfg: SegEvalConfig):
        self.cfg = cfg

    def setup(self) -> None:
        pass

    def __call__(self, payload):
        scan, segs, pred = payload
        if segs is None:
            return None
        if len(segs.labels) != len(scan.points):
            raise InputError(f"{len(segs.labels)} labels for a scan of {len(scan.points)} points "
                             f"({scan.path}); segmented from another scan?", pred)
        records = match_objects(segs.labels, object_point_sets(scan, self.cfg.box_margin), self.cfg)
        for r in records:
            r["frame"] = scan.frame
        entropy = None
        if scan.semantic is not None and scan.instance is not None:
            ose, use = segmentation_entropy(entropy_gt_clusters(scan.points, scan.semantic, scan.instance),
                                            segs.labels)
            entropy = {"frame": scan.frame, "ose": ose, "use": use}
        return scan.frame, records, entropy


def evaluate_segmentation(gt_inputs, pred_dir: str, cfg: SegEvalConfig = SegEvalConfig(), jobs: int | None = None,
                          progress: bool = False) -> dict:
    """Segment outputs in ``pred_dir`` (``<frame>.npz``) against the ground truth of ``gt_inputs``.

    Returns {"config", "frames", "frames_without_prediction", "objects": [records],
    "table": summarize(all), "table_40m": summarize(within 40 m)}. Ground-truth frames with no
    prediction are skipped and listed (so a run on part of a data set can be scored); no match
    at all is an error. ``jobs``: worker processes for the per-frame work (reading, matching,
    entropy; 0 = every core; the report is the same whatever the number); ``progress``: a bar
    over the frames on a terminal.
    """
    from ..io.readers import open_inputs
    from ..parallel import map_in_order

    if isinstance(gt_inputs, (str, os.PathLike)):
        gt_inputs = [os.fspath(gt_inputs)]
    items, unpredicted = [], []
    for ds in open_inputs(gt_inputs):
        for i in range(len(ds)):
            pred = os.path.join(pred_dir, f"{ds.frames[i]}.npz")
            if not os.path.exists(pred):
                unpredicted.append(ds.frames[i])
            else:
                items.append((ds, i, pred))
    records, frames, entropy = [], [], []
    for res in map_in_order(FrameMatch(cfg), items, _load_frame, jobs,
                            dict(desc="segmentation", unit="frame") if progress else None):
        if res is None:
            continue
        frame, recs, ent = res
        records.extend(recs)
        frames.append(frame)
        if ent is not None:
            entropy.append(ent)
    if not frames:
        raise InputError("no predicted <frame>.npz matches a ground-truth frame", pred_dir)
    out = {"config": {"iou_threshold": cfg.iou_threshold, "min_gt_points": cfg.min_gt_points},
           "frames": frames, "frames_without_prediction": unpredicted, "objects": records, "table": summarize(records),
           "table_40m": summarize(records, max_range=40.0)}
    if entropy:
        ose, use = np.array([e["ose"] for e in entropy]), np.array([e["use"] for e in entropy])
        out["entropy"] = {"frames": len(entropy), "ose_mean": float(ose.mean()), "ose_std": float(ose.std()),
                          "use_mean": float(use.mean()), "use_std": float(use.std()), "per_frame": entropy}
    return out


def format_segmentation(report: dict) -> str:
    """A table a person reads: recall and failure counts per class and distance band."""
    cfg = report["config"]
    lines = [f"Segmentation: {len(report['frames'])} frames; objects with >= {cfg['min_gt_points']} points; "
             f"found = best cluster point IoU >= {cfg['iou_threshold']}",
             f"{'class':<15}{'band':<8}{'objects':>8}{'recall%':>9}{'split':>7}{'merged':>8}{'missed':>8}"
             f"{'meanIoU':>9}"]
    bands = [b[2] for b in BANDS] + ["all"]
    table = report["table"]
    for cls in sorted(table, key=lambda c: (c == "All", c)):
        for band in bands:
            d = table[cls].get(band)
            if not d:
                continue
            lines.append(f"{cls:<15}{band:<8}{d['n']:>8}{d['recall']:>9.1f}{d['split']:>7}{d['merged']:>8}"
                         f"{d['missed']:>8}{d['mean_iou']:>9.2f}")
    if report.get("frames_without_prediction"):
        lines.append(f"({len(report['frames_without_prediction'])} ground-truth frames have no prediction "
                     "and are not counted)")
    t40 = report["table_40m"].get("All", {}).get("all")
    if t40:
        lines.append(f"Within 40 m: {t40['found']}/{t40['n']} found, recall {t40['recall']:.1f}%")
    e = report.get("entropy")
    if e:
        lines.append(f"Over-/under-segmentation entropy (TRAVEL's OSE/USE, per scan, lower is better; "
                     f"{e['frames']} scans with per-point labels): OSE {e['ose_mean']:.1f} ± {e['ose_std']:.1f}, "
                     f"USE {e['use_mean']:.1f} ± {e['use_std']:.1f}")
    return "\n".join(lines)


#: The failure modes of :func:`diagnose_objects`, in the order they are tested.
FAILURE_MODES = ("found", "ground", "cropped", "filtered", "merged_object", "merged_background",
                 "split_vertical", "split_other", "other")


def diagnose_objects(points: np.ndarray, labels: np.ndarray, unfiltered: np.ndarray, ground: np.ndarray,
                     kept: np.ndarray, objects, cfg: SegEvalConfig = SegEvalConfig()) -> list[dict]:
    """Why each object is or is not found: :func:`match_objects` records with a ``mode``.

    points: (N, >=3) the scan; labels: (N,) final cluster per point (-1 none); unfiltered: (N,) the segmenter's clusters
    before the size/extent filters (-1 for ground, cropped or noise); ground: (N,) bool, removed
    as ground; kept: (N,) bool, left to the segmenter (not ground, not cropped).

    ``mode`` is the first that applies: ``found`` (best final cluster IoU >= threshold);
    ``ground`` (under half of the object's points survive ground removal, so no cluster can
    reach IoU 0.5); ``cropped`` (the same after the crop); ``filtered`` (an unfiltered cluster
    reaches the threshold but the size/extent filters dropped it); ``merged_object`` /
    ``merged_background`` (the unfiltered cluster holding most of the object's points is mostly
    outside it, and those outside points are mostly another labelled object / not); ``split_vertical``
    (its two largest pieces, clusters mostly inside the object, are stacked in z: their height
    ranges overlap by less than a third of the smaller one's); ``split_other`` (two or more such
    pieces side by side); ``other`` (none of these: e.g. part of it in a cluster mostly outside it
    that holds under half of it, the rest in one piece).
    """
    recs = match_objects(labels, objects, cfg)
    owner = np.full(len(labels), -1, dtype=np.int64)
    for j, (_, idx, _) in enumerate(objects):
        owner[idx] = j
    valid = unfiltered >= 0
    sizes = np.bincount(unfiltered[valid]) if valid.any() else np.zeros(0, dtype=np.int64)
    for j, (rec, (_, idx, _)) in enumerate(zip(recs, objects)):
        if rec["status"] == "sparse":
            rec["mode"] = "sparse"
            continue
        if rec["status"] == "found":
            rec["mode"] = "found"
            continue
        n = len(idx)
        if n - ground[idx].sum() < cfg.iou_threshold * n:
            rec["mode"] = "ground"
            continue
        if kept[idx].sum() < cfg.iou_threshold * n:
            rec["mode"] = "cropped"
            continue
        lab = unfiltered[idx]
        sel = lab >= 0
        ids, inter = np.unique(lab[sel], return_counts=True)
        if not len(ids):
            rec["mode"] = "other"
            continue
        iou = inter / (n + sizes[ids] - inter)
        rec["unfiltered_iou"] = float(iou.max())
        if iou.max() >= cfg.iou_threshold:
            rec["mode"] = "filtered"
            continue
        top = int(np.argmax(inter))
        share = inter / sizes[ids]
        if inter[top] >= 0.5 * sel.sum() and share[top] < 0.5:
            members = np.flatnonzero(unfiltered == ids[top])
            others = owner[members]
            outside = others[others != j]
            rec["mode"] = "merged_object" if (outside >= 0).mean() >= 0.5 else "merged_background"
            rec["merged_size"] = int(sizes[ids[top]])
            continue
        pieces = np.flatnonzero(share >= 0.5)
        if len(pieces) >= 2:
            a, b = pieces[np.argsort(-inter[pieces])[:2]]
            za, zb = points[unfiltered == ids[a], 2], points[unfiltered == ids[b], 2]
            ha, hb = (float(za.min()), float(za.max())), (float(zb.min()), float(zb.max()))
            overlap = max(0.0, min(ha[1], hb[1]) - max(ha[0], hb[0]))
            smaller = min(ha[1] - ha[0], hb[1] - hb[0])
            rec["mode"] = "split_vertical" if overlap < smaller / 3 + 1e-6 else "split_other"
            rec["pieces"] = int(len(pieces))
            continue
        rec["mode"] = "other"
    return recs

