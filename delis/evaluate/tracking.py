"""Tracking quality of ``delis track`` outputs on a KITTI tracking sequence or a raw drive with tracklets.

Two parts, both counted only where labels exist (the camera's view; the labels of KITTI tracking
and of the raw drives' tracklets cover it alone):

**Per view, found and named** (the measure of :mod:`delis.evaluate.segmentation` and
``scripts/eval/eval_real.py``): every labelled Car, Pedestrian or Cyclist box with at least 20 points
within 40 m is *found* when its best cluster's point IoU is at least 0.5, and *named* when that
cluster has its class, with three namings side by side: the scan alone (``single_class_ids``),
the track online (its scans so far) and the track offline (all of its scans), the last two
recomputed here from each cluster's ``class_scores`` and ``n_points`` by the tracker's own rule
(:func:`delis.track.tracker.view_weight`), so one ``delis track`` run gives all three. *False
alarms*: background clusters in the camera's view (at most 5% of their points on any labelled
object, not in a DontCare box, :func:`delis.evaluate.labelling.label_clusters`) within 40 m named
Car, Pedestrian or Cyclist, per scan, for each naming.

**Multi-object tracking**: HOTA (Luiten et al., IJCV 2021), MOTA and the CLEAR counts (ID switches,
fragmentations), IDF1, per class, from TrackEval's own metric classes (``pip install trackeval``):
nothing of them is written again here. They take the confirmed named tracks of
``<pred>/kitti_tracking/<sequence>.txt`` (what ``delis track`` writes, in its naming mode) against
the labelled tracks, frame by frame, with similarity the bird's-eye-view box IoU (a match at 0.5, as
CLEAR's threshold; HOTA averages over 0.05-0.95) and, as a second set, the centre distance
(``1 - d / 4 m``: a match within 2 m, the nuScenes tracking criterion). As KITTI's devkit does with
its DontCare and neighbouring classes, predictions on an ignored object are dropped, not counted as
false positives, and ignored objects are not counted as misses: Van (for Car), Person_sitting (for
Pedestrian), objects with fewer than 20 points or beyond 40 m (the found-and-named region).
Predictions whose box centre lies outside the camera's view, beyond 40 m or in a DontCare box (KITTI
tracking labels have them; tracklets do not) are left out too, unless they match a counted object
(a car at the image's edge is labelled, its centre outside the image).
"""

from __future__ import annotations

import os
from collections import defaultdict
from pathlib import Path

import numpy as np

from ..errors import DependencyError, InputError

CLASSES = ("Car", "Pedestrian", "Cyclist")
#: labelled types that count as each class, and those ignored for it (KITTI's neighbouring classes)
GT_TYPES = {"Car": ("Car",), "Pedestrian": ("Pedestrian",), "Cyclist": ("Cyclist",)}
IGNORED_TYPES = {"Car": ("Van",), "Pedestrian": ("Person_sitting",), "Cyclist": ()}
MAX_RANGE = 40.0
MIN_POINTS = 20
SIMILARITIES = ("bev_iou", "centre_2m")


# --- ground truth ------------------------------------------------------------------------------

def gt_track_ids(ds, i: int, scan) -> np.ndarray | None:
    """(M,) track ids parallel to ``scan.gt_boxes``: a tracking sequence's ``label_02`` ids, or a raw
    drive's tracklet index; None when the input has none."""
    if "gt_track_ids" in scan.extra:
        return np.asarray(scan.extra["gt_track_ids"], np.int64)
    poses = getattr(ds, "poses", None)
    if poses is not None and scan.gt_boxes is not None:
        idx = int(Path(ds.path_of(i)).stem)
        ids = np.array([p.track for p in poses.get(idx, [])], np.int64)
        if len(ids) == len(scan.gt_boxes):
            return ids
    return None


# --- namings -----------------------------------------------------------------------------------

def track_namings(frames: list[dict], cfg=None) -> None:
    """Add ``online`` and ``offline`` class ids (K,) to each frame record of one sequence (in time
    order; each with ``track_ids``, ``class_scores``, ``n_points``, ``class_names``), by the
    tracker's rule (:func:`delis.track.tracker.online_classes`, with ``cfg`` a
    :class:`~delis.track.tracker.TrackConfig`, default the shipped one)."""
    from ..track.tracker import TrackConfig, online_classes, online_probs, sure_classes, view_weight

    cfg = cfg or TrackConfig()
    names = list(frames[0]["class_names"]) if frames else []
    misc = names.index("Misc") if "Misc" in names else None
    sums: dict[int, np.ndarray] = {}
    weights: dict[int, float] = {}
    sure_n: dict[int, np.ndarray] = {}
    sure_p: dict[int, np.ndarray] = {}
    for f in frames:
        w = view_weight(f["n_points"])
        if not len(w):
            f["online"] = np.zeros(0, np.int64)
            continue
        P = np.asarray(f["class_scores"], np.float64).reshape(len(w), -1)
        sure = sure_classes(P, misc, cfg.keep_prob)
        mix = np.zeros_like(P)
        counts, totals = np.zeros_like(P), np.zeros_like(P)
        for k, t in enumerate(f["track_ids"]):
            t = int(t)
            sums[t] = w[k] * P[k] + sums.get(t, 0.0)
            weights[t] = w[k] + weights.get(t, 0.0)
            n_t = sure_n.setdefault(t, np.zeros(P.shape[1]))
            p_t = sure_p.setdefault(t, np.zeros(P.shape[1]))
            if sure[k] >= 0:
                n_t[sure[k]] += 1
                p_t[sure[k]] += P[k, sure[k]]
            mix[k] = online_probs(sums[t] / weights[t], P[k])
            counts[k], totals[k] = n_t, p_t
        f["online"] = online_classes(mix, P, counts, totals, cfg.keep_floor)[0]
    for f in frames:
        f["offline"] = np.array([int(sums[int(t)].argmax()) for t in f["track_ids"]], np.int64)


def _read_frame(ds, i: int, npz: str) -> dict:
    """One frame's ground truth and prediction, reduced to what the measures need."""
    from ..evaluate.segmentation import SegEvalConfig, match_objects, object_point_sets
    from ..io.segments import read_segments
    from .labelling import BACKGROUND, label_clusters

    scan = ds[i]
    segs = read_segments(npz)
    if len(segs.labels) != len(scan.points):
        raise InputError(f"{len(segs.labels)} labels for a scan of {len(scan.points)} points ({scan.path}); "
                         "tracked from another scan?", npz)
    if segs.track_ids is None or segs.class_scores is None:
        raise InputError("no track_ids/class_scores: not written by `delis track`", npz)
    objs = object_point_sets(scan)
    recs = match_objects(segs.labels, objs, SegEvalConfig(min_gt_points=MIN_POINTS))
    lab = label_clusters(scan, segs.labels, len(segs), segs.centroids)
    rng = np.hypot(segs.centroids[:, 0], segs.centroids[:, 1]) if len(segs) else np.zeros(0)
    single = segs.single_class_ids if segs.single_class_ids is not None else segs.class_ids
    return {"frame": scan.frame, "calib": scan.calib, "objects_all": scan.objects, "gt_boxes": scan.gt_boxes, "gt_types": scan.gt_types,
            "gt_ids": gt_track_ids(ds, i, scan), "gt_n_points": np.array([len(ix) for _, ix, _ in objs], np.int64),
            "objects": recs, "background": (lab["kind"] == BACKGROUND) & (rng < MAX_RANGE),
            "class_names": [str(c) for c in segs.class_names], "track_ids": np.asarray(segs.track_ids),
            "class_scores": np.asarray(segs.class_scores), "n_points": np.asarray(segs.n_points),
            "single": np.asarray(single, np.int64)}


# --- found and named ---------------------------------------------------------------------------

NAMINGS = ("single", "online", "offline")


def found_and_named(frames: list[dict]) -> dict:
    """{"objects", "found", naming: named count, "false_alarms": {naming: count}, "scans",
    "per_class": {class: {...}}} over frames with namings (see :func:`track_namings`)."""
    out = {"objects": 0, "found": 0, **{n: 0 for n in NAMINGS}, "false_alarms": {n: 0 for n in NAMINGS},
           "scans": len(frames), "per_class": {}}
    for f in frames:
        names = f["class_names"]
        for r in f["objects"]:
            if r["type"] not in CLASSES or r["status"] == "sparse" or r["range"] >= MAX_RANGE:
                continue
            pc = out["per_class"].setdefault(r["type"], {"objects": 0, "found": 0, **{n: 0 for n in NAMINGS}})
            found = r["status"] == "found"
            for d in (out, pc):
                d["objects"] += 1
                d["found"] += found
                for n in NAMINGS:
                    d[n] += bool(found and names[int(f[n][r["cluster"]])] == r["type"])
        for n in NAMINGS:
            named = np.array([names[int(c)] in CLASSES for c in f[n]], bool)
            out["false_alarms"][n] += int((named & f["background"]).sum())
    return out


# --- MOT metrics (TrackEval) -------------------------------------------------------------------

def _trackeval():
    try:
        from trackeval.metrics import CLEAR, HOTA, Identity
    except ImportError:
        raise DependencyError("the tracking metrics need TrackEval: pip install 'delis[track]'") from None
    return HOTA, CLEAR, Identity


def similarity(gt: np.ndarray, pred: np.ndarray, kind: str) -> np.ndarray:
    """(G, 7) x (P, 7) Velodyne boxes -> (G, P) similarity in [0, 1] (see the module docstring)."""
    if not len(gt) or not len(pred):
        return np.zeros((len(gt), len(pred)))
    if kind == "bev_iou":
        from .iou import bev_iou, velo_bev

        return bev_iou(velo_bev(gt), velo_bev(pred))
    d = np.linalg.norm(gt[:, None, :2] - pred[None, :, :2], axis=2)
    return np.clip(1.0 - d / 4.0, 0.0, 1.0)


def sequence_data(frames: list[dict], preds: dict[int, list], numbers: list[int], cls: str, kind: str) -> dict:
    """TrackEval's per-sequence data dict for one class: ground truth from ``frames``, predictions
    ``preds`` {frame number: [(track id, class, box (7,) Velodyne)]}, ``numbers`` the frames' numbers."""
    from scipy.optimize import linear_sum_assignment

    from ..calib import in_camera_view, in_dontcare

    gt_ids, tr_ids, sims = [], [], []
    for f, num in zip(frames, numbers):
        types = list(f["gt_types"] or [])
        boxes = np.asarray(f["gt_boxes"] if f["gt_boxes"] is not None else np.zeros((0, 7)), np.float64)
        ids = f["gt_ids"] if f["gt_ids"] is not None else np.arange(len(types))
        rng = np.hypot(boxes[:, 0], boxes[:, 1]) if len(boxes) else np.zeros(0)
        valid = np.array([t in GT_TYPES[cls] for t in types], bool)
        ok = (f["gt_n_points"] >= MIN_POINTS) & (rng < MAX_RANGE) if len(types) else np.zeros(0, bool)
        ignore = (valid & ~ok) | np.array([t in IGNORED_TYPES[cls] for t in types], bool)
        valid &= ok
        p = [r for r in preds.get(num, []) if r[1] == cls]
        pb = np.array([r[2] for r in p], np.float64).reshape(-1, 7)
        pid = np.array([r[0] for r in p], np.int64)
        # predictions on ignored objects are dropped (matched first to the real ones, as TrackEval's
        # KITTI preprocessing does); so are those outside the labelled region (the camera's view,
        # 40 m, not a DontCare box) unless they match a counted object: a car at the image's edge
        # is labelled with its centre outside the image, and its track is right, not a miss
        both = np.flatnonzero(valid | ignore)
        s_all = similarity(boxes[both], pb, kind)
        drop = np.zeros(len(pb), bool)
        counted = np.zeros(len(pb), bool)
        if s_all.size:
            r_, c_ = linear_sum_assignment(-s_all)
            m = s_all[r_, c_] >= 0.5
            drop[c_[m & ignore[both][r_]]] = True
            counted[c_[m & ~ignore[both][r_]]] = True
        if len(pb) and f["calib"] is not None:
            inside = in_camera_view(pb[:, :3], f["calib"]) & (np.hypot(pb[:, 0], pb[:, 1]) < MAX_RANGE)
            inside &= ~in_dontcare(pb[:, :3], f["calib"], f["objects_all"])
            drop |= ~inside & ~counted
        pb, pid = pb[~drop], pid[~drop]
        g = np.flatnonzero(valid)
        gt_ids.append(np.asarray(ids)[g])
        tr_ids.append(pid)
        sims.append(similarity(boxes[g], pb, kind))
    # contiguous ids, as TrackEval wants them
    ug = {v: k for k, v in enumerate(sorted({int(x) for a in gt_ids for x in a}))}
    ut = {v: k for k, v in enumerate(sorted({int(x) for a in tr_ids for x in a}))}
    return {"num_timesteps": len(frames), "num_gt_ids": len(ug), "num_tracker_ids": len(ut),
            "num_gt_dets": int(sum(len(a) for a in gt_ids)), "num_tracker_dets": int(sum(len(a) for a in tr_ids)),
            "gt_ids": [np.array([ug[int(x)] for x in a], np.int64) for a in gt_ids],
            "tracker_ids": [np.array([ut[int(x)] for x in a], np.int64) for a in tr_ids],
            "similarity_scores": sims}


def mot_metrics(per_seq: list[dict]) -> dict:
    """TrackEval's HOTA, CLEAR and Identity over sequences' data dicts (combined as TrackEval
    combines sequences) -> the headline figures."""
    import contextlib
    import io

    HOTA, CLEAR, Identity = _trackeval()
    with contextlib.redirect_stdout(io.StringIO()):   # TrackEval prints its config
        metrics = [HOTA(), CLEAR({"THRESHOLD": 0.5, "PRINT_CONFIG": False}), Identity({"THRESHOLD": 0.5,
                                                                                     "PRINT_CONFIG": False})]
    res = {}
    for m in metrics:
        seq_res = {str(k): m.eval_sequence(d) for k, d in enumerate(per_seq)}
        res[m.get_name()] = m.combine_sequences(seq_res)
    h, c, i = res["HOTA"], res["CLEAR"], res["Identity"]
    gt_tracks = sum(d["num_gt_ids"] for d in per_seq)
    return {"HOTA": 100 * float(np.mean(h["HOTA"])), "DetA": 100 * float(np.mean(h["DetA"])),
            "AssA": 100 * float(np.mean(h["AssA"])), "MOTA": 100 * float(c["MOTA"]), "MOTP": 100 * float(c["MOTP"]),
            "IDF1": 100 * float(i["IDF1"]), "IDSW": int(c["IDSW"]), "Frag": int(c["Frag"]), "TP": int(c["CLR_TP"]),
            "FN": int(c["CLR_FN"]), "FP": int(c["CLR_FP"]), "gt_tracks": gt_tracks,
            "pred_tracks": sum(d["num_tracker_ids"] for d in per_seq), "gt_dets": sum(d["num_gt_dets"] for d in per_seq),
            "IDSW_per_track": float(c["IDSW"]) / gt_tracks if gt_tracks else None}


def read_predicted_tracks(path: str, calib) -> dict[int, list]:
    """``kitti_tracking/<seq>.txt`` -> {frame number: [(track id, type, Velodyne box (7,))]}."""
    from ..io.kitti import objects_to_velo_boxes
    from ..io.tracking import read_tracking_results

    out: dict[int, list] = {}
    for num, rows in read_tracking_results(path).items():
        objs = [o for _, o in rows if o.type != "DontCare"]
        ids = [t for t, o in rows if o.type != "DontCare"]
        if calib is None or not objs:
            continue
        boxes = objects_to_velo_boxes(objs, calib)
        out[num] = [(t, o.type, b) for t, o, b in zip(ids, objs, boxes)]
    return out


# --- the whole evaluation ----------------------------------------------------------------------

def read_sequences(gt_inputs, pred_dir: str, progress: bool = False) -> dict[str, tuple[list, list[dict]]]:
    """{sequence name: (items, frames)} of the labelled sequences in ``gt_inputs`` that have
    ``delis track`` outputs in ``pred_dir``: ``items`` (dataset, index, npz, frame number) and
    ``frames`` their records (ground truth and prediction, in time order, without namings)."""
    from ..io.readers import open_inputs
    from ..io.tracking import frame_number, sequence_name
    from ..progress import progress as bar

    if isinstance(gt_inputs, (str, os.PathLike)):
        gt_inputs = [os.fspath(gt_inputs)]
    seqs: dict[str, list] = defaultdict(list)
    for ds in open_inputs(gt_inputs):
        for i in range(len(ds)):
            npz = os.path.join(pred_dir, f"{ds.frames[i]}.npz")
            if os.path.exists(npz):
                name = sequence_name(ds, i)
                seqs[name].append((ds, i, npz, frame_number(ds, i, len(seqs[name]))))
    if not seqs:
        raise InputError("no predicted <frame>.npz matches a ground-truth frame", pred_dir)
    out = {}
    for name, items in seqs.items():
        frames = [_read_frame(ds, i, npz) for ds, i, npz, _ in bar(items, desc=f"tracking {name}", unit="frame",
                                                                   disable=not progress)]
        if not all(f["gt_boxes"] is None for f in frames):
            out[name] = (items, frames)
    if not out:
        raise InputError("the ground truth has no labelled frame among the predicted ones",
                         os.fspath(next(iter(gt_inputs))))
    return out


def evaluate_tracking(gt_inputs, pred_dir: str, progress: bool = False) -> dict:
    """``delis track`` outputs in ``pred_dir`` against the ground truth of ``gt_inputs`` (tracking
    roots or sequences, raw drives with tracklets). Returns {"sequences": {name: {"found_named",
    "mot": {similarity: {class: figures}}, "tracking_file"}}, "all": {...}} (see the module docstring)."""
    report: dict = {"sequences": {}}
    all_frames, mot_data = [], {k: defaultdict(list) for k in SIMILARITIES}
    for name, (items, frames) in read_sequences(gt_inputs, pred_dir, progress).items():
        track_namings(frames)
        all_frames += frames
        seq_rep = {"found_named": found_and_named(frames), "mot": {}}
        tf = os.path.join(pred_dir, "kitti_tracking", f"{name}.txt")
        if os.path.exists(tf):
            calib = next((f["calib"] for f in frames if f["calib"] is not None), None)
            preds = read_predicted_tracks(tf, calib)
            numbers = [n for *_, n in items]
            seq_rep["tracking_file"] = tf
            for kind in SIMILARITIES:
                seq_rep["mot"][kind] = {}
                for cls in CLASSES:
                    d = sequence_data(frames, preds, numbers, cls, kind)
                    mot_data[kind][cls].append(d)
                    seq_rep["mot"][kind][cls] = mot_metrics([d]) if d["num_gt_ids"] else None
        report["sequences"][name] = seq_rep
    report["all"] = {"found_named": found_and_named(all_frames),
                     "mot": {k: {c: mot_metrics(v[c]) if any(d["num_gt_ids"] for d in v[c]) else None
                                 for c in CLASSES} for k, v in mot_data.items() if v}}
    return report


def percent(a, n) -> str:
    """``a`` of ``n`` as a per cent with one decimal, ``-`` when ``n`` is 0."""
    return f"{100.0 * a / n:.1f}" if n else "-"


def naming_cells(d: dict) -> str:
    """Found and named (:func:`found_and_named`'s dict, or one class's) as table cells: views,
    found, named by the scan alone, by the track online, by the track offline (per cent)."""
    return " | ".join([str(d["objects"])] + [percent(d[k], d["objects"]) for k in ("found", *NAMINGS)])


def false_alarm_cells(fn: dict) -> str:
    """False alarms per scan (:func:`found_and_named`'s dict) as table cells, one per naming."""
    s = max(fn["scans"], 1)
    return " | ".join(f"{fn['false_alarms'][n] / s:.2f}" for n in NAMINGS)


def mot_cells(m: dict, counts: bool = True) -> str:
    """One class's MOT figures (:func:`mot_metrics`) as table cells: HOTA, DetA, AssA, MOTA, IDF1,
    ID switches, per track, (with ``counts``: fragmentations,) ground-truth tracks, (predicted
    tracks,) TP, FN, FP."""
    pt = "-" if m["IDSW_per_track"] is None else f"{m['IDSW_per_track']:.2f}"
    cells = [f"{m[k]:.1f}" for k in ("HOTA", "DetA", "AssA", "MOTA", "IDF1")] + [str(m["IDSW"]), pt]
    cells += ([str(m["Frag"])] if counts else []) + [str(m["gt_tracks"])]
    cells += ([str(m["pred_tracks"])] if counts else []) + [str(m[k]) for k in ("TP", "FN", "FP")]
    return " | ".join(cells)


def format_tracking(report: dict) -> str:
    """The report as tables a person reads."""
    lines = []
    blocks = list(report["sequences"].items())
    if len(blocks) > 1:
        blocks.append(("all sequences", report["all"]))
    for name, rep in blocks:
        fn = rep["found_named"]
        lines += [f"Tracking: {name} ({fn['scans']} scans; objects of >= {MIN_POINTS} points within "
                  f"{MAX_RANGE:.0f} m, camera's view)",
                  "| class | views | found | named (single scan) | named (track, online) | named (track, offline) |",
                  "|---|---:|---:|---:|---:|---:|"]
        rows = [(c, fn["per_class"][c]) for c in CLASSES if c in fn["per_class"]] + [("All", fn)]
        lines += [f"| {c} | {naming_cells(d)} |" for c, d in rows]
        lines.append(f"| false alarms per scan | | | {false_alarm_cells(fn)} |")
        for kind, per in rep.get("mot", {}).items():
            lines += ["", f"MOT ({'BEV IoU >= 0.5' if kind == 'bev_iou' else 'centre within 2 m'}; TrackEval)",
                      "| class | HOTA | DetA | AssA | MOTA | IDF1 | ID switches | per track | Frag | GT tracks | "
                      "tracks | TP | FN | FP |", "|---|" + "---:|" * 13]
            lines += [f"| {c} | {mot_cells(per[c])} |" for c in CLASSES if per.get(c) is not None]
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"
