"""The segmentation study's data and tables (scripts/eval/seg_failures.py, tune_segment.py).

Every labelled real source of the data root is read once, its ground removed and cropped
(:func:`prepare`, independent of the segmentation settings); :func:`run_segmentation` segments
it with one setting and gives one record per labelled object with its failure mode
(:func:`delis.evaluate.segmentation.diagnose_objects`); :func:`format_report` makes the tables.
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from . import _lib as L
from .data import data_root, drive_map, locked_drives

MAX_RANGE = 40.0
COLUMNS = [("found", "found"), ("split_v", "split_vertical"), ("split_o", "split_other"),
           ("merged_obj", "merged_object"), ("merged_bg", "merged_background"), ("filtered", "filtered"),
           ("ground", "ground"), ("cropped", "cropped"), ("other", "other")]


def tracklet_ids(xml_path: Path) -> dict[int, list[int]]:
    """frame -> track index per box, in the order delis.io.raw.read_tracklets lists the boxes."""
    return {f: [p.track for p in poses] for f, poses in L.read_tracklet_poses(str(xml_path)).items()}


def sources(raw_step: int = 1, root=None):
    """[(source name, path, group of every frame (callable), track ids or None)] that exist."""
    out = []
    SHARED = data_root(root)
    obj = SHARED / "object" / "training"
    if obj.exists():
        dm = drive_map(obj / "SOURCES.md", missing_ok=True)
        out.append(("object", obj, lambda f, dm=dm: dm.get(f, "object:" + f), None, 1))
    fov = SHARED / "object_fov" / "training"
    if fov.exists():
        dm = drive_map(fov / "SOURCES.md", missing_ok=True)
        out.append(("object_fov", fov, lambda f, dm=dm: dm.get(f, "object_fov:" + f), None, 1))
    raw = SHARED / "raw" / "2011_09_26" / "2011_09_26_drive_0001_sync"
    if raw.exists():
        tr = raw / "tracklet_labels.xml"
        out.append(("raw", raw, lambda f: "2011_09_26_drive_0001", tracklet_ids(tr) if tr.exists() else None,
                    raw_step))
    sem = SHARED / "semantic" / "sequences" / "00"
    if sem.exists():  # KITTI odometry sequence 00 is raw drive 2011_10_03_drive_0027
        out.append(("semantic", sem, lambda f: "2011_10_03_drive_0027", None, 1))
    return out


def prepare(pcfg, raw_step: int = 1, names=None, root=None):
    """Read every labelled scan once and run ground removal and crop on it (independent of the
    segmentation settings). Returns a list of dicts (source, drive, frame, xyz, ground, kept,
    objects, tracks)."""
    scans, shut = [], locked_drives(root)
    for name, path, group, tracks, step in sources(raw_step, root):
        if names and name not in names:
            continue
        ds = L.open_input(str(path))
        for i in range(0, len(ds), step):
            scan = ds[i]
            if scan.gt_boxes is None:
                continue
            pts = scan.points
            if not np.isfinite(pts[:, :3]).all():
                raise L.DelisError("non-finite points; the segmentation study expects clean scans", scan.path)
            stem = Path(scan.path).stem
            if group(stem) in shut:  # the locked drive: no setting is chosen on it
                continue
            g = L.ground_mask(pts, pcfg.ground)
            kept = ~g & L.crop_mask(pts, pcfg.crop, scan.calib, scan.path)
            tids = tracks.get(int(stem), []) if tracks is not None else None
            scans.append(dict(source=name, drive=group(stem), frame=scan.frame,
                              xyz=np.ascontiguousarray(pts[:, :3], dtype=np.float64), ground=g, kept=kept,
                              objects=L.object_point_sets(scan), tracks=tids))
    return scans


def run_segmentation(scans, seg_cfg, timings=None):
    """Object records (with ``mode``, ``source``, ``drive``, ``frame``, ``track``) for one setting."""
    ecfg = L.SegEvalConfig()
    records = []
    for s in scans:
        idx = np.flatnonzero(s["kept"])
        t0 = time.perf_counter()
        raw = L.segment_unfiltered(s["xyz"][idx], seg_cfg)
        fin = L.filter_clusters(s["xyz"][idx], raw, seg_cfg)
        if timings is not None:
            timings.append(time.perf_counter() - t0)
        n = len(s["xyz"])
        unf = np.full(n, -1, dtype=np.int64)
        unf[idx] = raw
        lab = np.full(n, -1, dtype=np.int32)
        lab[idx] = fin
        for k, r in enumerate(L.diagnose_objects(s["xyz"], lab, unf, s["ground"], s["kept"], s["objects"], ecfg)):
            r.update(source=s["source"], drive=s["drive"], frame=s["frame"],
                     track=(s["tracks"][k] if s["tracks"] is not None else None))
            records.append(r)
    return records


def in_scope(r) -> bool:
    return r["mode"] != "sparse" and r["range"] < MAX_RANGE


def table(records):
    """{(source, class, band): counts per mode}; band 'all' and class 'All' included."""
    t: dict = defaultdict(lambda: defaultdict(int))
    for r in records:
        if not in_scope(r):
            continue
        for src in (r["source"], "ALL"):
            for cls in (r["type"], "All"):
                for band in (L.band_of(r["range"]), "all"):
                    d = t[(src, cls, band)]
                    d["n"] += 1
                    d[r["mode"]] += 1
    return t


def track_recall(records):
    """Raw-drive records by track: (n tracks, mean share of views found, tracks found in most views)."""
    per = defaultdict(list)
    for r in records:
        if in_scope(r) and r.get("track") is not None:
            per[(r["track"], r["type"])].append(r["mode"] == "found")
    if not per:
        return None
    shares = [np.mean(v) for v in per.values()]
    return {"tracks": len(per), "mean_share_found": float(np.mean(shares)),
            "found_in_most_views": int(sum(s > 0.5 for s in shares)),
            "by_class": {c: float(np.mean([np.mean(v) for (t, cc), v in per.items() if cc == c]))
                         for c in sorted({c for _, c in per})}}


def format_report(records, title=""):
    t = table(records)
    lines = [title] if title else []
    head = f"{'source':<11}{'class':<15}{'band':<7}{'n':>5}" + "".join(f"{c:>11}" for c, _ in COLUMNS) + \
        f"{'recall%':>9}"
    lines.append(head)
    bands = [b[2] for b in L.BANDS if b[0] < MAX_RANGE] + ["all"]
    srcs = sorted({k[0] for k in t}, key=lambda s: (s == "ALL", s))
    for src in srcs:
        classes = sorted({k[1] for k in t if k[0] == src}, key=lambda c: (c == "All", c))
        for cls in classes:
            for band in bands:
                d = t.get((src, cls, band))
                if not d:
                    continue
                lines.append(f"{src:<11}{cls:<15}{band:<7}{d['n']:>5}" + "".join(f"{d[m]:>11}" for _, m in COLUMNS)
                             + f"{100 * d['found'] / d['n']:>9.1f}")
        lines.append("")
    tr = track_recall([r for r in records if r["source"] == "raw"])
    if tr:
        lines.append(f"raw drive by track: {tr['tracks']} tracks, mean share of views found "
                     f"{100 * tr['mean_share_found']:.1f}%, found in most views {tr['found_in_most_views']}; "
                     + ", ".join(f"{c} {100 * v:.1f}%" for c, v in tr["by_class"].items()))
    d = t.get(("ALL", "All", "all"))
    if d:
        lines.append(f"segmentation recall, all sources, objects >= 20 points within {MAX_RANGE:.0f} m: "
                     f"{d['found']}/{d['n']} = {100 * d['found'] / d['n']:.1f}%")
    return "\n".join(lines)


GRIDS = {
    "adaptive": {"radius": [0.3, 0.35], "z_radius": [0.35, 0.5], "reach_range": [10.0, 15.0],
                 "max_scale": [2.5, 3.0], "absorb_points": [10, 20]},
    "radius": {"radius": [0.3, 0.35, 0.4, 0.45, 0.5, 0.6]},
}


def per_drive(records):
    """{drive: [found, n]} over the objects in scope."""
    out = defaultdict(lambda: [0, 0])
    for r in records:
        if in_scope(r):
            out[r["drive"]][0] += r["mode"] == "found"
            out[r["drive"]][1] += 1
    return dict(out)


def lodo(results):
    """results: [(setting, {drive: [found, n]})] -> (per held-out drive: (drive, setting, found, n),
    pooled found, pooled n). Ties go to the earlier setting in the grid."""
    drives = sorted({d for _, pd in results for d in pd})
    rows, F, N = [], 0, 0
    for held in drives:
        def score(pd, held=held):
            f = sum(v[0] for d, v in pd.items() if d != held)
            n = sum(v[1] for d, v in pd.items() if d != held)
            return f / max(n, 1)
        best = max(range(len(results)), key=lambda i: (score(results[i][1]), -i))
        f, n = results[best][1].get(held, [0, 0])
        rows.append((held, results[best][0], f, n))
        F, N = F + f, N + n
    return rows, F, N


def tune(method: str, raw_step: int = 2, root=None, log=None) -> dict:
    """Every setting of ``GRIDS[method]`` on every labelled real scan: {"results": [(setting,
    {drive: [found, n]})], "best": index of the best on all drives, "lodo": rows of :func:`lodo`,
    "pooled": (found, n) held out}. ``log`` gets one line per setting."""
    import dataclasses
    import itertools

    scans = prepare(L.PipelineConfig(), raw_step, root=root)
    grid = GRIDS[method]
    results = []
    for values in itertools.product(*grid.values()):
        setting = dict(zip(grid, values))
        fields = {("adaptive_" + k if method == "adaptive" else k): v for k, v in setting.items()}
        cfg = dataclasses.replace(L.SegmentConfig(), method=method, **fields)
        pd = per_drive(run_segmentation(scans, cfg))
        f, n = sum(v[0] for v in pd.values()), sum(v[1] for v in pd.values())
        results.append((setting, pd))
        if log:
            log(f"{setting}: {f}/{n} = {100 * f / n:.1f}%")
    best = max(range(len(results)), key=lambda i: (sum(v[0] for v in results[i][1].values()), -i))
    rows, F, N = lodo(results)
    return {"results": results, "best": best, "lodo": rows, "pooled": (F, N)}
