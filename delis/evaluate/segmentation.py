"""Segmentation quality: for each ground-truth object, its best cluster by point IoU.

Ground-truth points of an object are its SemanticKITTI instance points where the scan has
them, else the scan's points inside its KITTI box. A cluster is a set of points with one
predicted label. For each object:

- ``iou``: the largest |object ∩ cluster| / |object ∪ cluster| over the clusters;
- found: iou >= ``iou_threshold`` (0.5);
- otherwise one of three reasons, in this order:
  ``under`` (merged): the cluster holding most of the object's clustered points has most of
  its own points outside the object; ``over`` (split): two or more clusters that lie mostly
  inside the object share its points; ``missed``: neither (removed as ground, cropped,
  filtered by size, or too sparse).

Figures are given per class (KITTI types as labelled) and per distance band of the object's
centre (BEV range).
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
    """[(type, point indices, box (7,))] for the labelled objects of a scan."""
    from ..geometry import points_in_boxes

    if scan.gt_boxes is None or not len(scan.gt_boxes):
        return []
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
                    rec["status"] = "under"
                elif (inside_share >= 0.5).sum() >= 2:
                    rec["status"] = "over"
        out.append(rec)
    return out


def summarize(records: list[dict], max_range: float | None = None) -> dict:
    """Aggregate match records: {class: {band|"all": {n, found, recall, over, under, missed, mean_iou}}}."""
    table: dict[str, dict[str, dict]] = {}

    def add(cls, band, r):
        d = table.setdefault(cls, {}).setdefault(band, {"n": 0, "found": 0, "over": 0, "under": 0, "missed": 0,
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


def evaluate_segmentation(gt_inputs, pred_dir: str, cfg: SegEvalConfig = SegEvalConfig()) -> dict:
    """Segment outputs in ``pred_dir`` (``<frame>.npz``) against the ground truth of ``gt_inputs``.

    Returns {"config", "frames", "frames_without_prediction", "objects": [records],
    "table": summarize(all), "table_40m": summarize(within 40 m)}. Ground-truth frames with no
    prediction are skipped and listed (so a run on part of a data set can be scored); no match
    at all is an error.
    """
    from ..io.readers import open_inputs
    from ..io.writers import read_segments

    if isinstance(gt_inputs, (str, os.PathLike)):
        gt_inputs = [os.fspath(gt_inputs)]
    records, frames, unpredicted = [], [], []
    for ds in open_inputs(gt_inputs):
        for i in range(len(ds)):
            pred = os.path.join(pred_dir, f"{ds.frames[i]}.npz")
            if not os.path.exists(pred):
                unpredicted.append(ds.frames[i])
                continue
            scan = ds[i]
            if scan.gt_boxes is None:
                continue
            segs = read_segments(pred)
            if len(segs.labels) != len(scan.points):
                raise InputError(f"{len(segs.labels)} labels for a scan of {len(scan.points)} points "
                                 f"({scan.path}); segmented from another scan?", pred)
            for r in match_objects(segs.labels, object_point_sets(scan, cfg.box_margin), cfg):
                r["frame"] = scan.frame
                records.append(r)
            frames.append(scan.frame)
    if not frames:
        raise InputError("no predicted <frame>.npz matches a ground-truth frame", pred_dir)
    return {"config": {"iou_threshold": cfg.iou_threshold, "min_gt_points": cfg.min_gt_points},
            "frames": frames, "frames_without_prediction": unpredicted, "objects": records, "table": summarize(records),
            "table_40m": summarize(records, max_range=40.0)}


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
            lines.append(f"{cls:<15}{band:<8}{d['n']:>8}{d['recall']:>9.1f}{d['over']:>7}{d['under']:>8}"
                         f"{d['missed']:>8}{d['mean_iou']:>9.2f}")
    if report.get("frames_without_prediction"):
        lines.append(f"({len(report['frames_without_prediction'])} ground-truth frames have no prediction "
                     "and are not counted)")
    t40 = report["table_40m"].get("All", {}).get("all")
    if t40:
        lines.append(f"Within 40 m: {t40['found']}/{t40['n']} found, recall {t40['recall']:.1f}%")
    return "\n".join(lines)
