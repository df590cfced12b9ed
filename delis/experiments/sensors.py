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

from . import _lib as L

CLASSES = ("Car", "Pedestrian", "Cyclist")
MAX_RANGE = 40.0
MIN_POINTS = 20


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


def misses(results: dict) -> str:
    """One line per profile: its defaults' misses by kind (merged, split, missed), all three classes."""
    out = []
    for prof, res in results.items():
        tot = {k: sum(res["own"][c].get(k, 0) for c in CLASSES) for k in ("merged", "split", "missed")}
        out.append(f"- {prof}: " + ", ".join(f"{k} {v}" for k, v in tot.items()))
    return "\n".join(out)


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
