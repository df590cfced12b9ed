"""Grid-search segmentation settings on labelled real frames; prints recall per setting.

    python scripts/tune_segment.py [GT_INPUT ...]   (default: ../shared/kitti/object/training
                                                      and the SemanticKITTI sequence)

Recall is the share of objects (>= 20 points, within 40 m, KITTI types Car, Van, Truck,
Pedestrian, Cyclist) whose best cluster has point IoU >= 0.5: the figure the defaults in
``delis segment --help`` were chosen by.
"""

from __future__ import annotations

import dataclasses
import itertools
import sys
from pathlib import Path

from delis.evaluate.segmentation import SegEvalConfig, match_objects, object_point_sets
from delis.io.readers import open_inputs
from delis.pipeline import PipelineConfig, segment_scan

SHARED = Path(__file__).resolve().parents[2] / "shared" / "kitti"
TARGET = {"Car", "Van", "Truck", "Pedestrian", "Cyclist"}


def recall(scans, cfg):
    recs = []
    for scan in scans:
        segs = segment_scan(scan, cfg)
        recs += [dict(r, frame=scan.frame) for r in match_objects(segs.labels, object_point_sets(scan), SegEvalConfig())]
    recs = [r for r in recs if r["type"] in TARGET and r["status"] != "sparse" and r["range"] < 40]
    found = sum(r["status"] == "found" for r in recs)
    return found, len(recs), recs


def main(argv):
    inputs = argv or [str(SHARED / "object" / "training"), str(SHARED / "semantic" / "sequences" / "00")]
    scans = [s for ds in open_inputs(inputs) for s in ds]
    base = PipelineConfig()
    grid = {"radius": [0.3, 0.4, 0.5, 0.6], "ground_distance": [0.1, 0.15, 0.2]}
    for radius, gd in itertools.product(*grid.values()):
        cfg = dataclasses.replace(base, segment=dataclasses.replace(base.segment, radius=radius),
                                  ground=dataclasses.replace(base.ground, distance=gd))
        f, n, recs = recall(scans, cfg)
        bad = [(r["frame"], r["type"], round(r["range"]), r["status"], round(r["iou"], 2)) for r in recs
               if r["status"] != "found"]
        print(f"radius={radius} ground_distance={gd}: {f}/{n} = {100 * f / max(n, 1):.1f}%  misses: {bad}",
              flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
