"""The labelled real data that the box scripts read: sources, drives, and matched clusters.

Used by ``scripts/fit_box_priors.py`` and ``scripts/eval_boxes.py`` (not part of the package: it
knows the layout of the shared KITTI folder, ``../shared/kitti`` beside the repository).

Every labelled real source with 3D boxes is read: the KITTI object frames (full scans), the
object_fov frames (camera view only) and the raw drive's tracklets. Object frames are grouped by
the raw drive that their ``SOURCES.md`` lists, so a fold holds out a whole drive.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
KITTI = SHARED / "kitti"
SOURCES = (KITTI / "object" / "training", KITTI / "object_fov" / "training",
           KITTI / "raw" / "2011_09_26" / "2011_09_26_drive_0001_sync")
BOX_CLASSES = ("Car", "Pedestrian", "Cyclist")


def drive_table(root: Path) -> dict[str, str]:
    """{frame: raw drive, ``..._sync``} from the "| frame | raw drive | frame in drive |" table of
    root/SOURCES.md (:func:`_sources.drive_map`)."""
    from _sources import drive_map

    return {f: d + "_sync" for f, d in drive_map(root / "SOURCES.md").items()}


def drive_of(ds, i: int, tables: dict) -> str:
    """The raw drive of scan i of dataset ds."""
    from delis.io.raw import RawDrive

    if isinstance(ds, RawDrive):
        return Path(ds.root).resolve().name
    root = Path(ds.root).resolve()
    if root not in tables:
        tables[root] = drive_table(root)
    frame = ds.frames[i]
    if frame not in tables[root]:
        raise SystemExit(f"{root / 'SOURCES.md'}: frame {frame} has no raw drive listed")
    return tables[root][frame]


def canonical(t: str) -> str:
    return "Pedestrian" if t == "Person_sitting" else t


def gather(sources=SOURCES, raw_step: int = 1, min_points: int = 10, cfg=None, keep_segments: bool = False):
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
    from delis.boxes import cluster_ground
    from delis.evaluate.segmentation import SegEvalConfig, match_objects, object_point_sets
    from delis.io.readers import open_input
    from delis.pipeline import PipelineConfig, segment_scan

    cfg = cfg or PipelineConfig()
    tables: dict = {}
    objects, frames = [], []
    for src in sources:
        if not src.exists():
            raise SystemExit(f"real data not found: {src}")
        ds = open_input(str(src))
        step = raw_step if "drive" in src.name else 1
        for i in range(0, len(ds), step):
            scan = ds[i]
            if scan.gt_boxes is None:
                continue
            drive = drive_of(ds, i, tables)
            segs = segment_scan(scan, cfg)
            ground = cluster_ground(segs.context, segs.boxes)
            objs = object_point_sets(scan)
            recs = match_objects(segs.labels, objs, SegEvalConfig(min_gt_points=min_points))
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


def cached_gather(path: str | None = None, **kw):
    """:func:`gather`, cached in a pickle under /tmp (the data never enters the repository), keyed
    by the pipeline's code and settings (scripts/eval_real.py's stage key): a stale cache is not read."""
    import pickle

    from eval_real import stage_key

    from delis.pipeline import PipelineConfig

    segs = "_segs" if kw.get("keep_segments") else ""
    path = path or os.path.join("/tmp", f"delis_box_gather_{os.getuid()}_{kw.get('raw_step', 1)}{segs}"
                                        f"_{stage_key(PipelineConfig())}_v2.pkl")
    if os.path.exists(path):
        with open(path, "rb") as f:
            return pickle.load(f)
    out = gather(**kw)
    with open(path + ".tmp", "wb") as f:
        pickle.dump(out, f)
    os.replace(path + ".tmp", path)
    return out
