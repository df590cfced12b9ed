"""The figures of a leave-one-out run, from its out-of-fold predictions.

Objects of at least the minimum points within :data:`MAX_RANGE`, per class and range band:
found (the best cluster's point IoU >= 0.5), found and named (and called its class); false
alarms: background clusters in the labelled region within 40 m called Car, Pedestrian or Cyclist,
per scan ("camera": where boxes are the labels; "360": SemanticKITTI); KITTI AP (moderate, R40
and R11; BEV and 3D, per class) on the object frames, the named clusters boxed as ``delis run``
boxes them, with box priors fitted on the other folds (:mod:`.fold_boxes`), and scored by their
class probability after the Misc prior.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from . import _lib as L
from .fold_boxes import fold_priors, named_boxes

NAMED = ("Car", "Pedestrian", "Cyclist")
BANDS = ((0.0, 20.0, "0-20m"), (20.0, 40.0, "20-40m"))
MAX_RANGE = 40.0
#: the sources whose scans have label_2 files (Car BEV AP)
OBJECT_SOURCES = ("object", "object_fov")


def named_of(probs: np.ndarray, misc_bias: float) -> np.ndarray:
    """(K,) the class each cluster is called with this Misc prior (a logit offset)."""
    lg = np.log(np.maximum(probs, 1e-12))
    lg[:, L.CLASSES.index("Misc")] += misc_bias
    return lg.argmax(1) if len(lg) else np.zeros(0, np.int64)


#: {the scans' (key, fold) pairs: {fold: box priors}} and {(those pairs, a scan's key): {class:
#: (K, 7) every cluster's box as that class}}, made once per set of scans
_PRIORS: dict[tuple, dict[str, dict]] = {}
_BOXES: dict[tuple, dict[str, np.ndarray]] = {}


def _class_boxes(run: tuple, real, d) -> dict[str, np.ndarray]:
    """{class of :data:`NAMED`: (K, 7)} the box ``delis run`` would give each cluster of ``d``
    named that class, with the box priors of ``d``'s fold fitted on the other folds of ``real``
    (:func:`.fold_boxes.fold_priors`); ``run``: ``real``'s sorted (key, fold) pairs."""
    if (run, d.key) not in _BOXES:
        if run not in _PRIORS:
            _PRIORS[run] = fold_priors(real)
        _BOXES[(run, d.key)] = {c: named_boxes(d, [c] * len(d.boxes), _PRIORS[run][d.fold]) for c in NAMED}
    return _BOXES[(run, d.key)]


def evaluate(real, probs: dict, misc_bias: float = 0.0, ap: bool = True) -> dict:
    """Every figure of the report from the out-of-fold predictions {source/frame: (K, 4)}."""
    CLASSES = L.CLASSES
    objs = []                       # per object: (source, class, band, found, named, occlusion, track)
    fa = defaultdict(int)           # (group, class) -> false alarms
    scans = defaultdict(int)        # group -> scans
    gts, dets = [], []
    run = tuple(sorted((x.key, x.fold) for x in real)) if ap else ()
    for d in real:
        k = d.key
        if k not in probs:
            continue
        p = probs[k]
        pred = named_of(p, misc_bias)
        group = "360" if d.source == "semantic" else "camera"
        scans[group] += 1
        for m in range(len(d.obj_type)):
            cls = d.obj_class[m]
            if cls < 0 or CLASSES[cls] not in NAMED or d.obj_status[m] == "sparse":
                continue
            if d.obj_range[m] >= MAX_RANGE:
                continue
            found = d.obj_status[m] == "found"
            c = d.obj_cluster[m]
            named = bool(found and pred[c] == cls)
            band = "0-20m" if d.obj_range[m] < 20 else "20-40m"
            objs.append({"source": d.source, "frame": d.frame, "fold": d.fold, "drive": d.drive, "class": CLASSES[cls],
                         "band": band, "found": bool(found), "named": named,
                         "occlusion": int(d.obj_occlusion[m]), "track": int(d.obj_track[m])})
        rng = np.hypot(d.centroids[:, 0], d.centroids[:, 1]) if len(d.centroids) else np.zeros(0)
        bgm = (d.labels_kind == L.BACKGROUND) & (rng < MAX_RANGE)
        for c in np.flatnonzero(bgm):
            if CLASSES[pred[c]] in NAMED:
                fa[(group, CLASSES[pred[c]])] += 1
        if ap and d.source in OBJECT_SOURCES:
            scan = d.scan()
            sel = np.flatnonzero(np.isin(pred, [CLASSES.index(c) for c in NAMED]))
            names = [CLASSES[i] for i in pred[sel]]
            det = []
            if len(sel):
                per_class = _class_boxes(run, real, d)
                boxes = np.stack([per_class[n][i] for n, i in zip(names, sel)])
                score = L.with_misc_prior(p, CLASSES, misc_bias)[sel, pred[sel]]
                det = L.velo_boxes_to_objects(boxes, scan.calib, names, score)
            det = [o for o in det if o.bbox[2] > o.bbox[0] and o.bbox[3] > o.bbox[1]]
            gts.append(L.FrameBoxes.from_objects(scan.objects))
            dets.append(L.FrameBoxes.from_objects(det))
    rep = {"misc_bias": misc_bias, "scans": dict(scans), "objects": objs,
           "false_alarms": {f"{g}/{c}": n for (g, c), n in fa.items()}}
    if ap and gts:
        res = L.evaluate_kitti(gts, dets, iou_sets=("standard",))
        table = res["standard"]["ap"]
        rep["kitti_ap"] = {c: {kind: {r: table.get(c, {}).get(kind, {}).get(r, {}).get("moderate")
                                      for r in ("R40", "R11")} for kind in ("bev", "3d")}
                           | {"n_gt_moderate": res["n_gt"].get(c, {}).get("moderate")} for c in NAMED}
        rep["car_bev_ap"] = rep["kitti_ap"]["Car"]["bev"] | {"n_gt_moderate": rep["kitti_ap"]["Car"]["n_gt_moderate"],
                                                            "frames": len(gts)}
    return rep


def summary_row(rep: dict) -> dict:
    """The headline figures of a report: objects, named, found, false alarms per scan, Car BEV AP R40."""
    objs = rep["objects"]
    n = len(objs)
    cam = rep["scans"].get("camera", 0)
    fa_cam = sum(v for k, v in rep["false_alarms"].items() if k.startswith("camera/"))
    fa_360 = sum(v for k, v in rep["false_alarms"].items() if k.startswith("360/"))
    return {"objects": n, "named": sum(o["named"] for o in objs), "found": sum(o["found"] for o in objs),
            "fa_camera_per_scan": fa_cam / cam if cam else None,
            "fa_360_per_scan": fa_360 / rep["scans"].get("360", 1) if rep["scans"].get("360") else None,
            "car_bev_ap_r40": (rep.get("car_bev_ap") or {}).get("R40")}


def headline_summary(rep: dict, folds: int) -> dict:
    """:func:`summary_row` with what the README's headline shows besides: found and named per
    class and per range band, the scans per view and the number of folds."""
    objs = rep["objects"]
    out = summary_row(rep) | {"folds": folds, "scans": dict(rep["scans"])}
    out["by_class"] = {c: [sum(o["named"] for o in objs if o["class"] == c), sum(o["class"] == c for o in objs)]
                       for c in NAMED}
    out["by_band"] = {b: [sum(o["named"] for o in objs if o["band"] == b), sum(o["band"] == b for o in objs)]
                      for _, _, b in BANDS}
    out["car_bev_ap_r11"] = (rep.get("car_bev_ap") or {}).get("R11")
    out["kitti_ap"] = rep.get("kitti_ap")
    return out
