"""The box studies' data and figures (scripts/build/fit_box_priors.py, scripts/eval/eval_boxes.py,
fit_score.py, miss_analysis.py).

Every labelled real source with 3D boxes is read (:func:`gather`): the KITTI object frames (full
scans), the object_fov frames (camera view only) and the raw drive's tracklets; each labelled Car,
Pedestrian and Cyclist is paired with its best cluster of the default segmentation. Object frames
are grouped by the raw drive that their ``SOURCES.md`` lists, so a fold holds out a whole drive.
:func:`cached_gather` and :func:`cached_priors` cache under ``~/.cache/delis/boxes``
(:func:`.data.cache_dir`), keyed by the code and settings they depend on.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import sys
from pathlib import Path

import numpy as np

from . import _lib as L
from .data import RAW_DRIVE, cache_dir, data_root, drive_map, locked_drives
from .fold_boxes import with_headings
from .prepare import stage_key
from .recipe import BoxEvalRecipe, ScoreRecipe
from .records import OOFRecords

BOX_CLASSES = ("Car", "Pedestrian", "Cyclist")


def box_sources(root=None) -> tuple[Path, ...]:
    """The labelled real sources with 3D boxes under the data root."""
    r = data_root(root)
    return (r / "object" / "training", r / "object_fov" / "training", r / "raw" / "2011_09_26" / f"{RAW_DRIVE}_sync")


def drive_of(ds, i: int, tables: dict) -> str:
    """The raw drive (``..._sync``) of scan i of dataset ds (tables: a cache of each root's SOURCES.md)."""
    if isinstance(ds, L.RawDrive):
        return Path(ds.root).resolve().name
    root = Path(ds.root).resolve()
    if root not in tables:
        tables[root] = {f: d + "_sync" for f, d in drive_map(root / "SOURCES.md").items()}
    frame = ds.frames[i]
    if frame not in tables[root]:
        raise L.DelisError(f"frame {frame} has no raw drive listed", root / "SOURCES.md")
    return tables[root][frame]


def canonical(t: str) -> str:
    return "Pedestrian" if t == "Person_sitting" else t


def gather(sources=None, raw_step: int = 1, min_points: int = 10, cfg=None, keep_segments: bool = False):
    """Segment every labelled scan (default pipeline) and pair each ground-truth object with its best cluster.

    Returns (objects, frames): ``objects`` is a list of dicts, one per labelled object of
    :data:`BOX_CLASSES`: frame, drive, source, type, gt_box (7,), n_gt (points in its box),
    occluded (KITTI occlusion, -1 for tracklets), status (segmentation match: found/over/under/
    missed/sparse), cluster (index or -1), seg_iou, and for found objects ``points`` (the
    cluster's points, (n, 3) float64), ``raw_points`` (128, 3) and ``fitted`` (7,) as the
    pipeline made them, ``zlim`` (its points' lowest and highest z) and ``ground`` (the local
    ground height under it, :func:`delis.boxes.cluster_ground`, NaN where unknown). ``frames`` lists (source, frame, drive, n_clusters) and, with
    keep_segments, the Segments and ground truth of each frame.
    """

    cfg = cfg or L.PipelineConfig()
    sources = box_sources() if sources is None else sources
    tables: dict = {}
    objects, frames, shut = [], [], locked_drives()
    for src in sources:
        if not src.exists():
            raise L.DelisError("real data not found", src)
        ds = L.open_input(str(src))
        step = raw_step if "drive" in src.name else 1
        for i in range(0, len(ds), step):
            scan = ds[i]
            if scan.gt_boxes is None:
                continue
            drive = drive_of(ds, i, tables)
            if drive.removesuffix("_sync") in shut:  # the locked drive: no setting is chosen on it
                continue
            segs = L.segment_scan(scan, cfg)
            ground = L.cluster_ground(segs.context, segs.boxes)
            objs = L.object_point_sets(scan)
            recs = L.match_objects(segs.labels, objs, L.SegEvalConfig(min_gt_points=min_points))
            occl = ([o.occluded for o in scan.objects if o.type != "DontCare"] if scan.objects is not None
                    else [-1] * len(objs))
            fr = {"source": src.parent.name if src.name == "training" else "raw", "frame": scan.frame,
                  "drive": drive, "n_clusters": len(segs)}
            if keep_segments:
                fr["segments"] = segs
                fr["gt_boxes"] = np.asarray(scan.gt_boxes, np.float64).reshape(-1, 7)
                fr["gt_types"] = [canonical(t) for t in scan.gt_types]
                fr["objects"] = scan.objects
                fr["calib"] = scan.calib
                fr["gt_clusters"] = [r["cluster"] if r["status"] == "found" else -2 if r["status"] == "sparse" else -1
                                     for r in recs]
            frames.append(fr)
            for (typ, idx, box), r, occ in zip(objs, recs, occl):
                typ = canonical(typ)
                if typ not in BOX_CLASSES:
                    continue
                o = {"frame": scan.frame, "drive": drive, "source": fr["source"], "type": typ,
                     "gt_box": np.asarray(box, np.float64), "n_gt": len(idx), "occluded": int(occ),
                     "status": r["status"], "cluster": r["cluster"], "seg_iou": r["iou"]}
                if r["status"] == "found":
                    k = r["cluster"]
                    o["points"] = np.asarray(scan.points[segs.labels == k, :3], np.float64)
                    o["raw_points"] = np.asarray(segs.raw_points[k], np.float64)
                    o["fitted"] = np.asarray(segs.boxes[k], np.float64)
                    o["zlim"] = (float(o["points"][:, 2].min()), float(o["points"][:, 2].max()))
                    o["ground"] = float(ground[k])
                objects.append(o)
    return objects, frames


def cached_gather(path: str | None = None, root=None, **kw):
    """:func:`gather` (of ``root``'s sources), cached in a pickle under ``~/.cache/delis/boxes`` (the
    data never enters the repository), keyed by the pipeline's code and settings
    (:func:`.prepare.stage_key`) and the data root: a stale cache is not read."""
    segs = "_segs" if kw.get("keep_segments") else ""
    where = hashlib.sha1(str(data_root(root)).encode()).hexdigest()[:8]
    path = path or str(cache_dir("boxes") / f"gather_{kw.get('raw_step', 1)}{segs}_{stage_key(L.PipelineConfig())}"
                                            f"_{where}_v2.pkl")
    if os.path.exists(path):
        with open(path, "rb") as f:
            return pickle.load(f)
    out = gather(box_sources(root), **kw)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path + ".tmp", "wb") as f:
        pickle.dump(out, f)
    os.replace(path + ".tmp", path)
    return out


#: drives of the frames the bundled model was trained on (delis_pointnet.pt meta: object frames
#: 000000, 000002, 000003, 000004, 000008, 000076; their drives per object/training/SOURCES.md)
BUNDLED_TRAIN_DRIVES = {"2011_09_28_drive_0106_sync", "2011_09_26_drive_0086_sync", "2011_09_26_drive_0046_sync",
                        "2011_09_26_drive_0101_sync", "2011_09_26_drive_0064_sync", "2011_09_29_drive_0071_sync"}


def lodo_priors(objects):
    """{drive: priors fitted on every other drive}."""

    recs = with_headings(objects)
    drives = sorted({o["drive"] for o in recs})
    return {d: L.fit_priors([r for r in recs if r["drive"] != d]) for d in drives}


def oracle(objects, priors):
    """Box pairs per method for every found object, the class from its label."""

    found = [o for o in objects if "raw_points" in o]
    out = {"min-area": [], "v0 completion": [], "lshape": []}
    for d in sorted({o["drive"] for o in found}):
        sel = [o for o in found if o["drive"] == d]
        raw = np.stack([o["raw_points"] for o in sel])
        fitted = np.stack([o["fitted"] for o in sel])
        cls = [o["type"] for o in sel]
        out["min-area"].append(fitted)
        out["v0 completion"].append(L.complete_boxes(fitted, cls))
        ground = np.array([o["ground"] for o in sel])
        out["lshape"].append(L.fit_named_boxes(raw, fitted, cls, L.BoxConfig(priors=priors[d]), ground))
    order = [o for d in sorted({o["drive"] for o in found}) for o in found if o["drive"] == d]
    gt = np.stack([o["gt_box"] for o in order])
    return {k: np.concatenate(v) for k, v in out.items()}, gt, [o["type"] for o in order]


def bottom_over_ground(objects) -> dict:
    """{drive: (found cars, median of the labelled bottom's height over the local ground that
    delis estimates under the cluster, m)}: where the label sources put a box's bottom."""
    out = {}
    for d in sorted({o["drive"] for o in objects}):
        v = [o["gt_box"][2] - o["gt_box"][5] / 2 - o["ground"] for o in objects
             if o["drive"] == d and o["type"] == "Car" and np.isfinite(o.get("ground", np.nan))]
        if v:
            out[d] = (len(v), round(float(np.median(v)), 3))
    return out


def format_bottom_over_ground(table: dict) -> str:
    lines = ["Labelled car bottoms over the local ground under their cluster (found cars; the raw drive's "
             "boxes are tracklets, the others object labels):\n", "| drive | cars | median, m |", "|---|---:|---:|"]
    lines += [f"| {d} | {n} | {m:+.3f} |" for d, (n, m) in table.items()]
    return "\n".join(lines)


def detections(frames, priors, misc_bias=None, given=None, shape=True):
    """Per frame: class names, class probabilities, v0 and L-shape boxes (bundled classifier, as
    `delis run` classifies: with the shape model unless ``shape`` is False; or given =
    (probabilities per frame with misc prior 0, class names), e.g. out-of-fold ones)."""

    clf = L.Classifier(threads=1, misc_bias=misc_bias, shape_model=shape)
    classes = list(clf.classes) if given is None else list(given[1])
    for j, fr in enumerate(frames):
        segs = fr["segments"]
        if given is None:
            probs = clf.predict_segments(segs) if len(segs) else np.zeros((0, len(classes)))
        else:

            probs = with_bias(given[0][j], classes, clf.misc_bias) if len(segs) else np.zeros((0, len(classes)))
        ids = probs.argmax(1) if len(probs) else np.zeros(0, int)
        names = [classes[i] for i in ids]
        fitted = np.asarray(segs.boxes, np.float64).reshape(-1, 7)
        fr["pred"] = {"classes": names, "probs": probs, "class_names": classes,
                      "score": probs.max(1) if len(probs) else np.zeros(0),
                      "boxes": {"v0 completion": L.complete_boxes(fitted, names),
                                "lshape": L.fit_named_boxes(segs.raw_points, fitted, names,
                                                          L.BoxConfig(priors=priors[fr["drive"]]),
                                                          L.cluster_ground(segs.context, fitted))}}
    return frames


def ap_for(frames, method, score_key="score"):

    gts, dets = [], []
    for fr in frames:
        p = fr["pred"]
        gts.append(L.gt_frame_boxes(fr["objects"], fr["gt_boxes"], fr["gt_types"], fr["calib"]))
        dets.append(L.det_frame_boxes(p["boxes"][method], p["classes"], p[score_key], fr["calib"]))
    return L.evaluate_kitti(gts, dets)


def ap_lines(res, label):

    out = []
    for iou_set in ("standard", "loose"):
        for rec in ("R11", "R40"):
            s = L.ap_summary(res, iou_set, rec)
            cells = []
            for cls in ("Car", "Pedestrian", "Cyclist"):
                if cls in s:
                    v = s[cls]
                    f = lambda x: "--" if x is None else f"{x:.1f}"  # noqa: E731
                    cells.append(f"{f(v['2d'])} / {f(v['aos'])} / {f(v['bev'])} / {f(v['3d'])}")
                else:
                    cells.append("no GT")
            out.append(f"| {label} | {iou_set} | {rec} | " + " | ".join(cells) + " |")
    return out


def right_class_pairs(frames, method):
    pb, gb, cls = [], [], []
    for fr in frames:
        p = fr["pred"]
        for t, box, k in zip(fr["gt_types"], fr["gt_boxes"], fr["gt_clusters"]):
            if k >= 0 and p["classes"][k] == t:
                pb.append(p["boxes"][method][k]), gb.append(box), cls.append(t)
    return np.array(pb).reshape(-1, 7), np.array(gb).reshape(-1, 7), cls


BEV_THR = {"Car": 0.7, "Pedestrian": 0.5, "Cyclist": 0.5}


def cached_priors(objects):
    """:func:`lodo_priors`, cached under ``~/.cache/delis/boxes`` keyed by the box code and the
    objects (a stale table, fitted by older rules, is never read)."""
    h = hashlib.sha1()
    for fn in (L.fit_named_boxes, L.fit_priors):
        with open(fn.__code__.co_filename, "rb") as f:
            h.update(f.read())
    h.update(repr([(o["drive"], o["frame"], o["type"], o.get("ground"), o.get("zlim")) for o in objects]).encode())
    path = cache_dir("boxes") / f"lodo_priors_{h.hexdigest()[:12]}.pkl"
    if path.exists():
        with open(path, "rb") as f:
            return pickle.load(f)
    p = lodo_priors(objects)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(str(path) + ".tmp", "wb") as f:
        pickle.dump(p, f)
    os.replace(str(path) + ".tmp", path)
    return p


def records_probs(frames, path, combined: bool = False):
    """Out-of-fold class probabilities (misc prior 0) from scripts/eval/eval_real.py's oof_clusters.npz
    (branch i9), joined to these frames' clusters by frame and centroid; frames it lacks are
    dropped. combined: the PointNet's combined with the fold's shape model (the records'
    shape_probs and pointnet_weight, as `delis run` does), else the PointNet's alone. Returns (frames, probs list,
    class names)."""
    z = OOFRecords.load(path)
    if combined and z.shape_probs is None:
        raise L.DelisError("no shape_probs: rerun scripts/eval/eval_real.py (without --no-shape)", path)
    classes = [str(c) for c in z.classes]
    by_frame: dict = {}
    for i, k in enumerate(z.frame):
        by_frame.setdefault(str(k), []).append(i)
    out_f, out_p, missing = [], [], 0
    for f in frames:
        rows = by_frame.get(f"{f['source']}/{f['frame']}")
        if rows is None:
            continue
        rows = np.array(rows)
        c = np.asarray(z.centroid[rows], np.float64)
        segs = f["segments"]
        d = np.linalg.norm(np.asarray(segs.centroids, np.float64)[:, None] - c[None], axis=2) if len(segs) else np.zeros((0, 0))
        j = d.argmin(1) if len(segs) else np.zeros(0, int)
        ok = (d[np.arange(len(segs)), j] < 1e-3) & (z.n_points[rows[j]] == segs.n_points) if len(segs) else np.zeros(0, bool)
        if not ok.all():
            missing += int((~ok).sum())
            continue
        out_f.append(f)
        p = np.asarray(z.probs[rows[j]], np.float64)
        if combined:

            w = np.asarray(z.pointnet_weight[rows[j]], np.float64) if z.pointnet_weight is not None else 0.5
            p = L.combine(p, np.asarray(z.shape_probs[rows[j]], np.float64), w)
        out_p.append(p)
    if missing:
        print(f"(records: {missing} clusters had no match; their frames are left out)", file=sys.stderr)
    return out_f, out_p, classes


def with_bias(probs: np.ndarray, classes, bias: float) -> np.ndarray:
    """Class probabilities after adding ``bias`` to the Misc logit (delis.classify.classifier.with_misc_prior)."""

    return L.with_misc_prior(probs, classes, bias)


def frame_records(fr, probs, class_names, priors):
    """Per cluster of one frame: class, p, features, right, matched, in_image; and the boxes."""

    segs = fr["segments"]
    K = len(segs)
    ids = probs.argmax(1) if K else np.zeros(0, int)
    names = [class_names[i] for i in ids]
    fitted = np.asarray(segs.boxes, np.float64).reshape(-1, 7)
    boxes = L.fit_named_boxes(segs.raw_points, fitted, names, L.BoxConfig(priors=priors),
                            L.cluster_ground(segs.context, fitted))
    p = probs[np.arange(K), ids] if K else np.zeros(0)
    feats = L.score_features(p, names, segs.n_points, segs.raw_points, fitted, boxes, priors)
    obj_of = {}
    for m, (_t, k) in enumerate(zip(fr["gt_types"], fr["gt_clusters"])):
        if k >= 0:
            obj_of[k] = m
    matched = np.zeros(K, bool)
    right = np.zeros(K, bool)
    for k in range(K):
        m = obj_of.get(k)
        if m is not None and fr["gt_types"][m] == names[k]:
            matched[k] = True
            iou = L.pair_figures(boxes[k][None], fr["gt_boxes"][m][None])["iou_bev"][0]
            right[k] = names[k] in BEV_THR and iou >= BEV_THR[names[k]]

    objs = L.velo_boxes_to_objects(boxes, fr["calib"], names) if K else []
    in_image = np.array([o.bbox[2] > o.bbox[0] and o.bbox[3] > o.bbox[1] for o in objs], bool).reshape(K)
    return {"names": names, "p": p, "features": feats, "right": right, "matched": matched,
            "in_image": in_image, "boxes": boxes, "range": np.hypot(segs.centroids[:, 0], segs.centroids[:, 1])}


def ap_of(frames, recs, scores):

    gts, dets = [], []
    for fr, r, s in zip(frames, recs, scores):
        gts.append(L.gt_frame_boxes(fr["objects"], fr["gt_boxes"], fr["gt_types"], fr["calib"]))
        dets.append(L.det_frame_boxes(r["boxes"], r["names"], s, fr["calib"]))
    return L.evaluate_kitti(gts, dets)


def fit_table(command: str, root=None) -> dict:
    """The box priors table (:func:`delis.train.box_priors.fit_priors`) fitted on every labelled real
    source of the data root, with its sources: the command and commit, the data folders (and their
    digests, :func:`.bundle.digest`), the frames and records per drive."""
    import collections

    from .bundle import digest
    from .report import commit

    objects, frames = cached_gather(root=root, keep_segments=True)
    recs = with_headings(objects)
    per_drive = collections.Counter(o["drive"] for o in recs)
    c = commit()
    base = data_root(root).parent.parent
    srcs = box_sources(root)
    sources = {
        "made_by": command + (f" at {c}" if c else ""),
        "data": [os.path.relpath(str(s), str(base)) for s in srcs],
        "data_sha256": {os.path.relpath(str(s), str(base)): digest(s) for s in srcs if s.exists()},
        "licence_note": "numbers derived from KITTI labels (CC BY-NC-SA 3.0); no data copied",
        "frames": len(frames),
        "labelled_objects_per_drive": dict(sorted(per_drive.items())),
        "matching": "default pipeline; an object's cluster is its best by point IoU, >= 0.5",
        "weights": "each drive weighs the same (1 / its record count)",
    }
    return L.fit_priors(recs, sources)


def eval_boxes(r: BoxEvalRecipe, root=None, json_out: str | None = None) -> dict:
    """Box fit (oracle classes), detection AP and misses (scripts/eval/eval_boxes.py): tables on stdout."""
    objects, frames = cached_gather(root=root, raw_step=r.raw_step, keep_segments=True)
    priors = lodo_priors(objects)
    report = {"drives": sorted(priors)}

    print("## Box fit alone (class from the label; priors fitted on the other drives)\n")
    boxes, gt, cls = oracle(objects, priors)
    report["oracle"] = {}
    for m, b in boxes.items():
        t = L.box_table(b, gt, cls)
        report["oracle"][m] = t
        print(L.format_box_table(t, f"**{m}**") + "\n")
    report["bottom_over_ground"] = bottom_over_ground(objects)
    print(format_bottom_over_ground(report["bottom_over_ground"]) + "\n")

    oof_frames = None
    if r.records:
        import copy

        rf, rp, rc = records_probs(frames, r.records, combined=r.shape)
        oof_frames = detections([copy.copy(f) for f in rf], priors, r.misc_bias, (rp, rc), r.shape)
    frames = detections(frames, priors, r.misc_bias, shape=r.shape)
    unseen = [f for f in frames if f["drive"] not in BUNDLED_TRAIN_DRIVES]
    groups = {"unseen drives, object frames": [f for f in unseen if f["source"] != "raw"],
              "unseen drives, raw drive": [f for f in unseen if f["source"] == "raw"],
              "unseen drives, all": unseen}
    if oof_frames is not None:
        groups["every drive, out-of-fold classifiers"] = oof_frames
    print("## Detection AP with the bundled model (moderate; 2D / AOS / BEV / 3D)\n")
    if r.shape:
        print("The 'unseen drives' are unseen by the bundled PointNet only: the bundled shape model was "
              "trained on every real drive, so there they are in-sample. The out-of-fold rows are held out "
              "for both.\n")
    print("| frames, boxes | IoU set | recall | Car | Pedestrian | Cyclist |\n|---|---|---|---|---|---|")
    report["ap"] = {}
    for g, frs in groups.items():
        for m in ("v0 completion", "lshape"):
            res = ap_for(frs, m)
            report["ap"][f"{g} | {m}"] = L.ap_json(res)
            for line in ap_lines(res, f"{g} ({len(frs)}), {m}"):
                print(line)
    print()
    print("## Right-class detections' boxes (bundled model, unseen drives)\n")
    report["right_class"] = {}
    for m in ("v0 completion", "lshape"):
        pb, gb, c = right_class_pairs(unseen, m)
        t = L.box_table(pb, gb, c)
        report["right_class"][m] = t
        print(L.format_box_table(t, f"**{m}**") + "\n")
    def misses(frs):
        recs = []
        for fr in frs:
            recs += L.miss_stages(fr["gt_types"], fr["gt_boxes"], fr["gt_clusters"], fr["pred"]["classes"],
                                fr["pred"]["boxes"]["lshape"])
        return L.miss_table(recs)

    print("## Where the misses come from (bundled model, L-shape boxes, unseen drives; objects >= 10 points)\n")
    report["misses"] = misses(unseen)
    print(L.format_miss_table(report["misses"]))
    if oof_frames is not None:
        print("\n## Where the misses come from (out-of-fold classifiers, L-shape boxes, every drive)\n")
        report["misses_oof"] = misses(oof_frames)
        print(L.format_miss_table(report["misses_oof"]))
    if json_out:
        L.atomic_write(json_out, lambda f: json.dump(report, f, indent=1, default=float), overwrite=True, mode="w")
    return report


def fit_score(r: ScoreRecipe, root=None, write: str | None = None, overwrite: bool = False,
              json_out: str | None = None) -> dict:
    """The detection score's nested leave-one-drive-out check and the Misc prior's trade
    (scripts/eval/fit_score.py): tables on stdout; with ``write``, the model fitted on every drive."""
    SCORED = L.SCORED
    objects, frames = cached_gather(root=root, keep_segments=True)
    priors = cached_priors(objects)
    # the probabilities at Misc prior 0; the prior delis run applies is the default one's
    clf = L.Classifier(threads=1, shape_model=r.shape, misc_bias=0.0)
    default_bias = L.Classifier(threads=1, shape_model=r.shape).misc_bias if r.misc_bias is None else r.misc_bias
    what = "PointNet and shape model" if r.shape else "PointNet alone"
    if r.records:
        frames, raw_probs, classes = records_probs(frames, r.records, combined=r.shape)
        source = (f"out-of-fold probabilities of {r.records} (scripts/eval/eval_real.py, leave-one-drive-out classifiers, "
                  f"{what})")
    else:
        frames = [f for f in frames if f["drive"] not in BUNDLED_TRAIN_DRIVES]
        raw_probs = [clf.predict_segments(f["segments"]) if len(f["segments"]) else np.zeros((0, 4))
                     for f in frames]
        classes = list(clf.classes)
        source = f"the bundled model ({what}) on the drives its PointNet never saw"
    report = {"drives": sorted({f["drive"] for f in frames}), "misc_bias": default_bias, "probabilities": source,
              "frames": len(frames)}
    print(f"Class probabilities: {source}; Misc prior {default_bias:g}; {len(frames)} frames\n")

    recs = [frame_records(f, with_bias(p, clf.classes, default_bias), classes, priors[f["drive"]])
            for f, p in zip(frames, raw_probs)]
    drive = np.concatenate([[f["drive"]] * len(r["names"]) for f, r in zip(frames, recs)])
    names = np.concatenate([r["names"] for r in recs])
    X = np.concatenate([r["features"] for r in recs])
    y = np.concatenate([r["right"] for r in recs])
    pcls = np.concatenate([r["p"] for r in recs])
    use = np.isin(names, SCORED) & np.concatenate([r["in_image"] for r in recs])
    _, inv, cnt = np.unique(drive, return_inverse=True, return_counts=True)
    w = 1.0 / cnt[inv] if r.weights == "drive" else np.ones(len(drive))

    # 1. nested leave-one-drive-out
    oof = pcls.copy()
    chosen = {}
    for d in report["drives"]:
        tr, te = use & (drive != d), use & (drive == d)
        if te.any():
            # the candidate is chosen by leave-one-drive-out inside the training drives only
            m, _ = L.select_score_model(X[tr], names[tr], y[tr], drive[tr], w[tr], C=r.C)
            chosen[d] = f"{'pooled' if m.meta['pooled'] else 'per class'}: {'+'.join(m.meta['features_used'])}"
            oof[te] = m.predict(X[te], names[te], pcls[te])
    print(f"## Score, nested leave-one-drive-out over {len(report['drives'])} drives\n")
    report["chosen_per_fold"] = chosen
    print("model chosen in each outer fold (inner leave-one-drive-out log loss): "
          + "; ".join(f"{d}: {c}" for d, c in chosen.items()) + "\n")
    print(f"{int(use.sum())} named clusters in the image ({', '.join(f'{c} {int((use & (names == c)).sum())}' for c in SCORED)}), "
          f"{int(y[use].sum())} right (class and BEV IoU >= 0.7 / 0.5 / 0.5)\n")
    edges = np.linspace(0, 1, 11)
    rel = []
    print("| score bin | class probability: n / right | precision | held-out score: n / right | precision |")
    print("|---|---:|---:|---:|---:|")
    for lo, hi in zip(edges[:-1], edges[1:]):
        row = {"bin": [round(lo, 1), round(hi, 1)]}
        cells = []
        for key, s in (("prob", pcls), ("score", oof)):
            m = use & (s >= lo) & ((s < hi) if hi < 1 else (s <= hi))
            n, k = int(m.sum()), int(y[m].sum())
            row[key] = {"n": n, "right": k}
            cells.append(f"{n} / {k} | {100 * k / n:.0f}%" if n else "0 / 0 | --")
        rel.append(row)
        print(f"| {lo:.1f}-{hi:.1f} | " + " | ".join(cells) + " |")
    for key, s in (("prob", pcls), ("score", oof)):
        m = use & (s >= 0.5)
        print(f"\n{key} >= 0.5: {int(m.sum())} detections, {100 * y[m].mean():.0f}% right" if m.any() else "")
        report[f"precision_at_0.5_{key}"] = float(y[m].mean()) if m.any() else None
    report["reliability"] = rel
    # AP with either ranking
    off = np.cumsum([0] + [len(r["names"]) for r in recs])
    print("\n| ranking | IoU set | recall | Car 2D / AOS / BEV / 3D | Pedestrian | Cyclist |\n|---|---|---|---|---|---|")
    report["ap"] = {}
    for key, s in (("class probability", pcls), ("score (held out)", oof)):
        res = ap_of(frames, recs, [s[off[i]:off[i + 1]] for i in range(len(recs))])
        report["ap"][key] = {st: {rk: L.ap_summary(res, st, rk) for rk in ("R11", "R40")} for st in ("standard", "loose")}
        for st in ("standard", "loose"):
            for rk in ("R11", "R40"):
                sm = L.ap_summary(res, st, rk)
                f = lambda x: "--" if x is None else f"{x:.1f}"  # noqa: E731
                cells = [" / ".join(f(sm[c][mm]) for mm in ("2d", "aos", "bev", "3d")) if c in sm else "no GT"
                         for c in SCORED]
                print(f"| {key} | {st} | {rk} | " + " | ".join(cells) + " |")

    # 2. the Misc prior's trade
    print("\n## The Misc prior (--misc-bias): named clusters in the image within 40 m, class only\n")
    print("| misc bias | named | right class | precision | objects found and named / objects (>= 10 points, <= 40 m) "
          "| Car / Ped / Cyc BEV AP (moderate, R11, class probability) |\n|---:|---:|---:|---:|---:|---|")
    report["misc_bias"] = []
    for b in [float(v) for v in r.misc_biases.split(",")]:
        rb = [frame_records(f, with_bias(p, classes, b), classes, priors[f["drive"]])
              for f, p in zip(frames, raw_probs)]
        nm = np.concatenate([r["names"] for r in rb])
        inb = np.concatenate([r["in_image"] & (r["range"] <= 40) for r in rb]) & np.isin(nm, SCORED)
        mt = np.concatenate([r["matched"] for r in rb])
        n_obj = found = 0
        for f, rec in zip(frames, rb):
            for t, box, k in zip(f["gt_types"], f["gt_boxes"], f["gt_clusters"]):
                if t in SCORED and k != -2 and np.hypot(box[0], box[1]) <= 40:
                    n_obj += 1
                    found += int(k >= 0 and rec["names"][k] == t)
        res = ap_of(frames, rb, [r["p"] for r in rb])
        sm = L.ap_summary(res, "standard", "R11")
        apc = " / ".join("--" if c not in sm else f"{sm[c]['bev']:.1f}" for c in SCORED)
        prec = mt[inb].mean() if inb.any() else float("nan")
        report["misc_bias"].append({"bias": b, "named": int(inb.sum()), "right": int(mt[inb].sum()), "precision": float(prec),
                                    "found_named": found, "objects": n_obj, "bev_ap_r11": sm})
        print(f"| {b:g} | {int(inb.sum())} | {int(mt[inb].sum())} | {100 * prec:.0f}% | {found} / {n_obj} "
              f"({100 * found / max(n_obj, 1):.0f}%) | {apc} |")

    if write:

        meta = {"made_by": "python scripts/eval/fit_score.py --write" + (f" --records {os.path.basename(r.records)}" if r.records else ""),
                "probabilities": source, "misc_bias": default_bias, "drives": report["drives"], "records": int(use.sum()),
                "right": "cluster of a labelled object of its class, BEV IoU >= 0.7 / 0.5 / 0.5 (Car / Ped / Cyc), "
                         "L-shape boxes with leave-one-drive-out priors", "weights": "each drive weighs the same",
                "C": r.C, "licence_note": "coefficients fitted on KITTI data (CC BY-NC-SA 3.0); no data copied"}
        model, losses = L.select_score_model(X[use], names[use], y[use], drive[use], w[use], C=r.C, meta=meta)
        print(f"chosen: {'pooled' if model.meta['pooled'] else 'per class'}, {'+'.join(model.meta['features_used'])}; "
              f"leave-one-drive-out log loss of each candidate: {model.meta['inner_log_loss']}")
        text = json.dumps(model.to_json(), indent=1) + "\n"
        L.atomic_write(os.path.abspath(write), lambda f: f.write(text), overwrite=overwrite, mode="w")
        print(f"\nwrote {write}")
    if json_out:
        L.atomic_write(json_out, lambda f: json.dump(report, f, indent=1, default=float), overwrite=True, mode="w")
    return report
