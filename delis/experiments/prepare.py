"""The fold-independent preparation of a labelled scan, cached per scan.

A :class:`Prepared` scan holds everything later steps need as arrays: the default segmentation's
clusters (boxes, context, resampled points), each cluster's label by overlap with the ground
truth (:mod:`delis.evaluate.labelling`), each object's segmentation match, and the ground-truth crops.
It depends on the segmentation settings and the code of the stages only, so it is cached under
``<cache>/<stage key>/`` (:func:`stage_key`), one ``<source>__<frame>.npz`` per scan.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import _lib as L
from .data import ScanRef

PREP_VERSION = "1"  # bump when prepare_scan changes what it stores


def _package() -> Path:
    """The folder of the delis package whose code runs."""
    return Path(L.segment_scan.__code__.co_filename).resolve().parent


def stage_key(pcfg) -> str:
    """Hash of the segmentation settings and the source of every stage before the classifier."""
    h = hashlib.sha1(repr(pcfg).encode())
    d = _package()
    files = []
    for pattern in L.STAGE_SOURCES:
        hit = list(d.glob(pattern))
        if not hit:  # a stage moved: the key must follow it, not silently drop it
            raise L.DelisError(f"no {pattern} in the package: update delis.experiments._lib.STAGE_SOURCES", d)
        files += hit
    files = sorted(files)
    h.update(PREP_VERSION.encode())
    for f in files:
        h.update(f.read_bytes())
    for so in sorted(d.glob("_native*.so")):
        h.update(str(so.stat().st_size).encode())
    return h.hexdigest()[:12]


@dataclass
class Prepared:
    """One prepared scan. K clusters, M labelled objects, C ground-truth crops.

    labels_kind (K,) OBJECT/BACKGROUND/AMBIGUOUS/UNLABELLED; labels_label (K,) training class or -1;
    gt (K,) object of largest point IoU or -1, gt_iou / gt_purity / gt_coverage / gt_overlap (K,);
    in_region (K,) bool; semantic (K,); raw_points (K, 128, 3); context (K, 7); boxes (K, 7);
    centroids (K, 3); n_points (K,); cl_points (sum n_points, 3) and cl_offsets (K+1,) each
    cluster's points; obj_* (M,) the objects (obj_box (M, 7)); crop_points / crop_offsets (C+1,),
    crop_class, crop_context (C, 7), crop_obj. ``source``, ``frame``, ``fold``, ``drive`` and the
    dataset that reads the scan (``scan()``) are not cached."""

    n_scan_points: Any
    labels_kind: np.ndarray
    labels_label: np.ndarray
    gt: np.ndarray
    gt_iou: np.ndarray
    gt_purity: np.ndarray
    gt_coverage: np.ndarray
    gt_overlap: np.ndarray
    in_region: np.ndarray
    semantic: np.ndarray
    raw_points: np.ndarray
    context: np.ndarray
    boxes: np.ndarray
    centroids: np.ndarray
    n_points: np.ndarray
    cl_points: np.ndarray
    cl_offsets: np.ndarray
    obj_type: np.ndarray
    obj_class: np.ndarray
    obj_box: np.ndarray
    obj_n_points: np.ndarray
    obj_range: np.ndarray
    obj_status: np.ndarray
    obj_iou: np.ndarray
    obj_cluster: np.ndarray
    obj_occlusion: np.ndarray
    obj_track: np.ndarray
    crop_points: np.ndarray
    crop_offsets: np.ndarray
    crop_class: np.ndarray
    crop_context: np.ndarray
    crop_obj: np.ndarray
    source: str = ""
    frame: str = ""
    fold: str = ""
    drive: str = ""
    dataset: Any = field(default=None, repr=False)
    index: int = -1

    #: the fields that are cached (the arrays)
    ARRAYS = ()

    @property
    def key(self) -> str:
        """``source/frame``: the scan's name in predictions and records."""
        return f"{self.source}/{self.frame}"

    def scan(self):
        """The scan itself (read again from its dataset)."""
        return self.dataset[self.index]

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in Prepared.ARRAYS}

    def save(self, path: Path) -> None:
        L.atomic_write(path, lambda fh: np.savez(fh, **self.arrays()), overwrite=True)

    @classmethod
    def load(cls, path: Path, **where) -> "Prepared":
        with np.load(path, allow_pickle=False) as z:
            return cls(**{k: z[k] for k in cls.ARRAYS}, **where)


Prepared.ARRAYS = tuple(f.name for f in dataclasses.fields(Prepared)
                        if f.name not in ("source", "frame", "fold", "drive", "dataset", "index"))


def split_points(flat: np.ndarray, off: np.ndarray) -> list[np.ndarray]:
    return [flat[a:b] for a, b in zip(off[:-1], off[1:])]


def prepare_scan(scan, source: str, extras, pcfg, min_points: int) -> dict:
    """Everything later steps need from one scan, as arrays (fold-independent): the fields of
    :class:`Prepared` that are cached."""
    segs = L.segment_scan(scan, pcfg)
    K = len(segs)
    pts = np.asarray(scan.points)
    finite = np.isfinite(pts[:, :3]).all(1)
    ground = np.zeros(len(pts), bool)
    ground[finite] = L.ground_mask(pts[finite], pcfg.ground)
    lab = L.label_clusters(scan, segs.labels, K, segs.centroids, all_round=(source == "semantic"))
    order = np.argsort(segs.labels, kind="stable")
    n_unl = int((segs.labels < 0).sum())
    cl_pts = pts[order[n_unl:], :3].astype(np.float32)
    cl_off = np.r_[0, np.cumsum(segs.n_points)].astype(np.int64)
    objs = L.object_point_sets(scan)
    recs = L.match_objects(segs.labels, objs, L.SegEvalConfig(min_gt_points=min_points))
    M = len(objs)
    occl = np.full(M, -1, np.int64)
    track = np.full(M, -1, np.int64)
    if scan.objects is not None:
        real = [o for o in scan.objects if o.type != "DontCare"]
        if len(real) == M:
            occl[:] = [o.occluded for o in real]
        ids = scan.extra.get("gt_track_ids") if scan.extra else None   # a tracking sequence's label_02
        if ids is not None and len(ids) == M:
            track[:] = ids
    elif extras is not None and len(extras) == M:
        track[:] = [t for t, _ in extras]
        occl[:] = [o for _, o in extras]
    crops, crop_cls, crop_ctx, crop_obj = L.gt_crops(scan, ground)
    c_off = np.r_[0, np.cumsum([len(c) for c in crops])].astype(np.int64)
    return {
        "n_scan_points": np.int64(len(pts)),
        "labels_kind": lab["kind"], "labels_label": lab["label"], "gt": lab["gt"], "gt_iou": lab["iou"],
        "gt_purity": lab["purity"], "gt_coverage": lab["coverage"], "gt_overlap": lab["overlap"],
        "in_region": lab["in_region"], "semantic": lab["semantic"],
        "raw_points": segs.raw_points, "context": segs.context, "boxes": segs.boxes, "centroids": segs.centroids,
        "n_points": segs.n_points, "cl_points": cl_pts, "cl_offsets": cl_off,
        "obj_type": np.array([t for t, _, _ in objs], dtype=str).reshape(M),
        "obj_class": L.object_classes([t for t, _, _ in objs]),
        "obj_box": np.array([b for _, _, b in objs], dtype=np.float64).reshape(M, 7),
        "obj_n_points": np.array([r["n_points"] for r in recs], np.int64).reshape(M),
        "obj_range": np.array([r["range"] for r in recs], np.float64).reshape(M),
        "obj_status": np.array([r["status"] for r in recs], dtype=str).reshape(M),
        "obj_iou": np.array([r["iou"] for r in recs], np.float64).reshape(M),
        "obj_cluster": np.array([r["cluster"] for r in recs], np.int64).reshape(M),
        "obj_occlusion": occl, "obj_track": track,
        "crop_points": np.concatenate(crops) if crops else np.zeros((0, 3), np.float32), "crop_offsets": c_off,
        "crop_class": crop_cls, "crop_context": crop_ctx, "crop_obj": crop_obj,
    }


def load_prepared(items: list[ScanRef], cache: Path, pcfg, min_points: int, tag: str, log=None) -> list[Prepared]:
    """The :class:`Prepared` scan of every item, from ``cache`` or made and cached there."""
    out = []
    t0 = time.time()
    made = 0
    for it in items:
        f = cache / f"{it.source}__{it.frame}.npz"
        where = dict(source=it.source, frame=it.frame, fold=it.fold, drive=it.drive, dataset=it.dataset,
                     index=it.index)
        if f.exists():
            p = Prepared.load(f, **where)
        else:
            p = Prepared(**prepare_scan(it.dataset[it.index], it.source, it.extras, pcfg, min_points), **where)
            p.save(f)
            made += 1
        out.append(p)
    if made and log:
        log(f"{tag}: segmented and labelled {made} scans in {time.time() - t0:.0f} s (cached in {cache})")
    return out


def simulator_key() -> str:
    """Hash of the simulator's source (``delis/simulate/*.py``): the default folder of simulated
    scenes is named by it, so that a changed simulator makes new scenes instead of reusing old ones."""
    d = _package() / "simulate"
    h = hashlib.sha1()
    for f in sorted(d.glob("*.py")):
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


def scenes_key(sim_dir: Path, n_scenes: int) -> str:
    """Hash of the first ``n_scenes`` scenes' files in ``sim_dir`` (the scans, their label_2, calib
    and per-point labels): the prepared scenes are cached under it, so a folder simulated anew is
    never read through a stale cache."""
    h = hashlib.sha1()
    for f in sorted((sim_dir / "velodyne").glob("*.bin"))[:n_scenes]:
        for part in sorted(sim_dir.glob(f"*/{f.stem}.*")):
            h.update(part.relative_to(sim_dir).as_posix().encode())
            h.update(part.read_bytes())
    return h.hexdigest()[:12]


def prepare_sim(sim_dir: Path, n_scenes: int, seed: int, cache: Path, pcfg, min_points: int,
                log=None) -> list[Prepared]:
    """The prepared data of ``n_scenes`` simulated scenes in ``sim_dir`` (simulated with ``seed``
    first when the folder holds fewer), cached under ``cache / sim<seed>_<scenes_key>``; [] for 0
    scenes."""
    if not n_scenes:
        return []
    if not (sim_dir / "velodyne").is_dir() or len(list((sim_dir / "velodyne").glob("*.bin"))) < n_scenes:
        if log:
            log(f"simulating {n_scenes} scenes (seed {seed}) into {sim_dir}")
        L.simulate(str(sim_dir), n_scenes, seed, overwrite=True, progress=False)
    ds = L.open_input(str(sim_dir))
    items = [ScanRef("sim", ds, i, "sim", "sim") for i in range(min(len(ds), n_scenes))]
    return load_prepared(items, cache / f"sim{seed}_{scenes_key(sim_dir, n_scenes)}", pcfg, min_points, "sim", log)
