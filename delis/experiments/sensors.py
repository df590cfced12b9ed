"""Other sensors, measured on simulated street scenes (scripts/eval/eval_sensors.py).

Per sensor profile (:mod:`delis.sensors`) the simulator draws street scenes with that profile's
beams (:func:`delis.simulate.config.sensor_config`; the same seeds give the same streets for
every profile), and delis runs on them with the profile's defaults and with the HDL-64E's.
Per class (Car, Pedestrian, Cyclist; objects of at least 20 points within 40 m):

- segmentation recall: the object's best cluster reaches point IoU 0.5
  (:func:`delis.evaluate.segmentation.match_objects`, as ``delis eval`` and scripts/eval/seg_failures.py);
- found and named: matched one to one at point IoU 0.5 and named its class
  (:func:`delis.evaluate.classification.match_frame`, the measure of ``delis eval``).
"""

from __future__ import annotations

import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

from . import _lib as L

CLASSES = ("Car", "Pedestrian", "Cyclist")
MAX_RANGE = 40.0
MIN_POINTS = 20
#: bands of an object's gap to the nearest other labelled object (BEV box to box), metres: under the
#: first the two nearly touch; the graph's reach is some 0.3 m across near the sensor
GAP_BANDS = (0.1, 0.3)


def gap_band(gap: float) -> str:
    """The name of ``gap``'s band of :data:`GAP_BANDS`: "< 0.1 m", "0.1-0.3 m", ">= 0.3 m"."""
    lo, hi = GAP_BANDS
    return f"< {lo:g} m" if gap < lo else f"{lo:g}-{hi:g} m" if gap < hi else f">= {hi:g} m"


def band_names() -> list[str]:
    """The names of the gap bands of :data:`GAP_BANDS`, nearest first."""
    return [gap_band(g) for g in (0.0, *GAP_BANDS)]


def object_gaps(objects) -> list[float]:
    """Each object's gap (metres) to the nearest other labelled object of its scan (BEV boxes,
    :func:`delis.evaluate.iou.nearest_gaps`; DontCare regions are not objects); ``objects`` from
    :func:`delis.evaluate.segmentation.object_point_sets`."""
    from ..evaluate.iou import nearest_gaps

    real = [k for k, (t, _, _) in enumerate(objects) if t != "DontCare"]
    gaps = np.full(len(objects), np.inf)
    if real:
        b = np.array([objects[k][2] for k in real], np.float64).reshape(-1, 7)
        gaps[real] = nearest_gaps(b[:, [0, 1, 3, 4, 6]])
    return gaps.tolist()


def simulated(root: Path, profile: str, scenes: int, seed: int) -> Path:
    """The folder of ``scenes`` simulated scans of ``profile`` from ``seed`` (made once, then reused;
    named by the simulator's source, :func:`.prepare.simulator_key`, so that a changed simulator
    makes new scenes instead of reusing another one's)."""
    from ..simulate.config import sensor_config
    from ..simulate.writer import simulate
    from .prepare import simulator_key

    out = Path(root) / f"{profile}_seed{seed}_n{scenes}_sim{simulator_key()}"
    if not (out / "velodyne").is_dir() or len(list((out / "velodyne").glob("*.bin"))) != scenes:
        simulate(out, scenes, seed, sensor=sensor_config(profile), overwrite=True)
    return out


def measure(folder: Path, detectors: dict, name: bool = True) -> dict:
    """{detector key: {class: {"n", "found", "named", ...}, "false_alarms": n, "scans": n}} on every
    scan of ``folder``; ``named`` and the false alarms (clusters named Car, Pedestrian or Cyclist
    that match no object, in the labelled region, as ``delis eval`` counts them) only where
    ``name`` (the detector's model classifies every scan)."""
    from ..evaluate.classification import GT_TO_CLASS, ClassEvalConfig, labelled_region, match_frame

    out = {k: {c: defaultdict(int) for c in CLASSES} for k in detectors}
    fa = dict.fromkeys(detectors, 0)
    ds = L.open_input(str(folder))
    for i in range(len(ds)):
        scan = ds[i]
        objects = L.object_point_sets(scan)
        sets = [s for _, s, _ in objects]
        gaps = object_gaps(objects)
        for key, det in detectors.items():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")   # the MountingWarning of the odd scan
                segs = det.detect(scan) if name else det.segment(scan)
            seg = L.match_objects(segs.labels, objects, L.SegEvalConfig(min_gt_points=MIN_POINTS))
            named = None
            if name:
                names = [str(n) for n in segs.class_names]
                recs = match_frame(list(scan.gt_types), scan.gt_boxes, segs.boxes,
                                   [names[int(c)] for c in segs.class_ids], segs.centroids, segs.labels, sets,
                                   ClassEvalConfig(min_gt_points=MIN_POINTS))
                # match_frame lists the objects first, in their order, for the classes it knows
                known = [k for k, (t, _, _) in enumerate(objects) if t in GT_TO_CLASS]
                named = {k: r for k, r in zip(known, recs)}
                region = labelled_region(scan, segs.centroids)
                fa[key] += sum(r["status"] == "unmatched_pred" and r["pred"] in CLASSES and bool(region[r["cluster"]])
                               for r in recs)
            for k, r in enumerate(seg):
                cls = GT_TO_CLASS.get(r["type"])
                if cls not in CLASSES or r["status"] == "sparse" or r["range"] >= MAX_RANGE:
                    continue
                d = out[key][cls]
                d["n"] += 1
                d["found"] += r["status"] == "found"
                d[r["status"]] += r["status"] != "found"   # merged, split, missed (match_objects)
                band = gap_band(gaps[k])
                d[f"n {band}"] += 1
                d[f"found {band}"] += r["status"] == "found"
                if named is not None:
                    m = named[k]
                    d["named"] += m["status"] == "matched" and m["pred"] == cls
    return {k: {**{c: dict(v) for c, v in per.items()}, "false_alarms": fa[k], "scans": len(ds)}
            for k, per in out.items()}


def trained_model(root: Path, profile: str, scenes: int, seed: int, epochs: int) -> Path:
    """A small PointNet trained by ``delis train`` on ``scenes`` simulated scans of ``profile`` from
    ``seed`` (objects and background segments; the bundled model's width; made once, then reused)."""
    import subprocess
    import sys

    data = simulated(root, profile, scenes, seed)
    model = Path(root) / f"{data.name}_model_e{epochs}.pt"
    if not model.exists():
        subprocess.run([sys.executable, "-m", "delis", "train", str(data), "--background", "--epochs", str(epochs),
                        "--patience", "8", "--threads", "1", "--seed", "0", "--out", str(model), "--overwrite"],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return model


def pct(d: dict, what: str) -> str:
    return f"{100 * d.get(what, 0) / d['n']:.0f}% ({d.get(what, 0)}/{d['n']})" if d.get("n") else "--"


def table(results: dict) -> str:
    """results: {profile: {key: measure()}} with keys "own", "hdl64" and, where trained, "trained"
    -> markdown: recall with the profile's defaults and with the HDL-64E's, found and named by the
    bundled model and by the one trained on the profile's simulation, false alarms per scan."""
    lines = ["| sensor | class | objects | recall, its defaults | recall, hdl64 defaults | found and named, "
             "bundled model | found and named, trained on its simulation |", "|---|---|---:|---:|---:|---:|---:|"]
    for prof, res in results.items():
        for c in CLASSES:
            own, hdl = res["own"][c], res["hdl64"][c]
            tr = pct(res["trained"][c], "named") if "trained" in res else "not run"
            lines.append(f"| {prof} | {c} | {own.get('n', 0)} | {pct(own, 'found')} | {pct(hdl, 'found')} | "
                         f"{pct(own, 'named')} | {tr} |")
        fa = [res[k]["false_alarms"] / res[k]["scans"] for k in ("own", "trained") if k in res]
        lines.append(f"| {prof} | false alarms per scan | | | | {fa[0]:.2f} | "
                     + (f"{fa[1]:.2f} |" if len(fa) > 1 else "not run |"))
    return "\n".join(lines)


def misses(results: dict, classes=CLASSES) -> str:
    """One line per profile: its defaults' misses by kind (merged, split, missed) of ``classes``."""
    out = []
    for prof, res in results.items():
        tot = {k: sum(res["own"][c].get(k, 0) for c in classes) for k in ("merged", "split", "missed")}
        out.append(f"- {prof}: " + ", ".join(f"{k} {v}" for k, v in tot.items()))
    return "\n".join(out)


def band_counts(per_profile, cls: str, band: str, key: str = "found") -> tuple[int, int]:
    """(``key`` count, objects) of class ``cls`` in gap band ``band`` (:func:`gap_band`), summed
    over ``per_profile`` (measure() dicts, or real_gap_counts() sources with ``key="n"``)."""
    got = sum(d.get(cls, {}).get(f"{key} {band}", 0) for d in per_profile)
    n = sum(d.get(cls, {}).get(f"n {band}", 0) for d in per_profile)
    return got, n


def reweighted(results: dict, real: dict, cls: str) -> str:
    """"lo-hi" over the profiles: class ``cls``'s recall with each profile's defaults if its objects
    stood as near their neighbours as the real labels' do (each gap band's recall, weighted by the
    real views' share of that band; a band with no simulated object is left out and the rest
    renormalised). "-" without real objects of the class."""
    bands = band_names()
    w = np.array([band_counts(real.values(), cls, b, "n")[0] for b in bands], np.float64)
    if not w.sum():
        return "-"
    vals = []
    for r in results.values():
        d = r["own"][cls]
        n = np.array([d.get(f"n {b}", 0) for b in bands], np.float64)
        f = np.array([d.get(f"found {b}", 0) for b in bands], np.float64)
        ok = (n > 0) & (w > 0)
        if ok.any():
            vals.append(100 * float((w[ok] * f[ok] / n[ok]).sum() / w[ok].sum()))
    if not vals:
        return "-"
    lo, hi = f"{min(vals):.0f}", f"{max(vals):.0f}"
    return lo if lo == hi else f"{lo}-{hi}"


def total(per_source, cls: str) -> int:
    """The objects of class ``cls`` summed over ``per_source`` (measure() or real_gap_counts() dicts)."""
    return sum(d.get(cls, {}).get("n", 0) for d in per_source)


def counts(results: dict, cls: str) -> tuple[int, int]:
    """The fewest and most objects of class ``cls`` that a profile's scenes hold."""
    n = [r["own"][cls].get("n", 0) for r in results.values()]
    return min(n), max(n)


def gap_table(results: dict, real: dict | None = None) -> str:
    """Recall with each profile's defaults by the object's gap to its nearest labelled neighbour
    (:data:`GAP_BANDS`), Pedestrian and Cyclist; with ``real`` ({source: {class: {"n", "n <band>"}}},
    :func:`real_gap_counts`) the share of real KITTI objects in each band beside it."""
    bands = band_names()
    lines = ["| sensor | class | " + " | ".join(f"gap {b}: recall" for b in bands) + " |",
             "|---|---|" + "---:|" * len(bands)]
    for prof, res in results.items():
        for c in ("Pedestrian", "Cyclist"):
            d = res["own"][c]
            lines.append(f"| {prof} | {c} | " + " | ".join(
                pct({"n": d.get(f"n {b}", 0), "found": d.get(f"found {b}", 0)}, "found") for b in bands) + " |")
    if real:
        lines += ["", "| real KITTI labels (by view) | class | " + " | ".join(f"gap {b}: share" for b in bands) + " |",
                  "|---|---|" + "---:|" * len(bands)]
        for src, per in [*((s, [p]) for s, p in real.items()), ("all", list(real.values()))]:
            for c in ("Pedestrian", "Cyclist"):
                n = total(per, c)
                if n:
                    lines.append(f"| {src} | {c} | " + " | ".join(
                        pct({"n": n, "found": band_counts(per, c, b, "n")[0]}, "found") for b in bands) + " |")
    return "\n".join(lines)


def real_sources(root=None) -> dict[str, str]:
    """{name: delis input} of every labelled real source of the data root that is there: the object
    roots, the raw drive, each tracking sequence, each SemanticKITTI sequence."""
    from .data import Layout, data_root

    lay = Layout(data_root(root))
    out = {name: str(p) for name, p in lay.objects.items() if (p / "velodyne").is_dir()}
    if (lay.raw / "velodyne_points").is_dir():
        out["raw drive 0001"] = str(lay.raw)
    velo = lay.tracking / "velodyne"
    for seq in sorted(p.name for p in velo.iterdir() if p.is_dir()) if velo.is_dir() else []:
        out[f"tracking {seq}"] = f"{lay.tracking}#{seq}"
    for p in lay.semantic_sequences:
        out[f"SemanticKITTI {p.name}"] = str(p)
    return out


def real_gap_counts(sources: dict[str, str]) -> dict:
    """{source: {class: {"n", "n <band>"}}}: how near the labelled objects of real scans (>= the
    minimum points, within 40 m; counted by view) stand to their nearest labelled neighbour.
    ``sources``: {name: a delis input (a KITTI object root, raw drive, tracking sequence)}."""
    from ..evaluate.classification import GT_TO_CLASS

    out = {}
    for name, src in sources.items():
        per = {c: defaultdict(int) for c in CLASSES}
        ds = L.open_input(src)
        for i in range(len(ds)):
            scan = ds[i]
            objects = L.object_point_sets(scan)
            for (t, pts, box), gap in zip(objects, object_gaps(objects)):
                c = GT_TO_CLASS.get(t)
                if c not in CLASSES or len(pts) < MIN_POINTS or float(np.hypot(box[0], box[1])) >= MAX_RANGE:
                    continue
                per[c]["n"] += 1
                per[c][f"n {gap_band(gap)}"] += 1
        out[name] = {c: dict(v) for c, v in per.items()}
    return out


def spread(results: dict, key: str, cls: str | None = None, what: str = "found") -> str:
    """"lo-hi" over the profiles of ``results``: the percentage of class ``cls`` ``what`` (found,
    named) by the detector ``key``, or with ``cls`` None its false alarms per scan."""
    vals = []
    for r in results.values():
        if key not in r:
            continue
        m = r[key]
        if cls is None:
            vals.append(f"{m['false_alarms'] / m['scans']:.2f}")
        elif m[cls].get("n"):
            vals.append(f"{100 * m[cls].get(what, 0) / m[cls]['n']:.0f}")
    if not vals:
        return "-"
    vals = sorted(vals, key=float)
    return vals[0] if vals[0] == vals[-1] else f"{vals[0]}-{vals[-1]}"


def target_met(results: dict, target: float = 90.0) -> dict:
    """{profile: [classes whose recall with its defaults is under ``target`` %]}."""
    return {p: [c for c in CLASSES if r["own"][c].get("n") and 100 * r["own"][c]["found"] / r["own"][c]["n"] < target]
            for p, r in results.items()}
