"""A sensor mounted higher: the named objects of KITTI object frames, as they are and shifted.

    python scripts/eval/eval_mounting.py [OBJECT_ROOT] [--no-results]   (default: $DELIS_DATA/object/training)

Each frame is run as it is, and with every z lowered by 1.23 m (what a sensor 1.23 m higher
gives: the road at about -2.96 m), once with the height found in the scan (``--sensor-height
auto``, the default), once with it given (``--sensor-height 2.96``) and once as delis did before
it found the height (``--sensor-height 1.73``: no shift). Also the height that
:func:`delis.ground.mounting` finds in each frame, and what finding it costs.
"""

from __future__ import annotations

import sys
import time
import warnings
from collections import Counter

import numpy as np

import delis
from delis.experiments.data import data_root
from delis.experiments.report import recording
from delis.ground import mounting
from delis.io.readers import open_input

CLASSES = ("Car", "Pedestrian", "Cyclist")
SHIFT = 1.23


def named(det, points) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = det.detect(points)
    c = Counter(np.asarray(s.class_names)[s.class_ids].tolist())
    return np.array([c[k] for k in CLASSES])


def main(argv):
    no_results = "--no-results" in argv
    root = next((x for x in argv if x != "--no-results"), str(data_root() / "object" / "training"))
    with recording("mounting", "A sensor mounted 1.23 m higher: named objects", "scripts/eval/eval_mounting.py",
                   root, argv, folder=False if no_results else None):
        table(list(open_input(root)))


def table(scans):
    auto, given, fixed = delis.Detector(), delis.Detector(sensor_height=1.73 + SHIFT), delis.Detector(sensor_height=1.73)
    rows, heights, cost = [], [], []
    for s in scans:
        p = np.asarray(s.points, np.float32)
        q = p.copy()
        q[:, 2] -= SHIFT
        t = time.perf_counter()
        for _ in range(20):
            h = mounting(p).height
        cost.append((time.perf_counter() - t) / 20)
        heights.append((h, mounting(q).height))
        rows.append([named(auto, p), named(auto, q), named(given, q), named(fixed, q)])
    R = np.array(rows)                     # (scans, 3 runs, classes)
    H = np.array(heights)
    n = len(scans)
    print(f"{n} frames of {scans[0].path.rsplit('/', 2)[0] if n else '-'}; points of {np.mean([len(s.points) for s in scans]):.0f} on average\n")
    print("| class | as it is | shifted, height found (auto) | shifted, height given (2.96) | shifted, no shift (1.73) |")
    print("|---|---:|---:|---:|---:|")
    for k, c in enumerate(CLASSES):
        print(f"| {c} | " + " | ".join(str(R[:, j, k].sum()) for j in range(4)) + " |")
    tot = R.sum(2)
    print("| all three | " + " | ".join(str(tot[:, j].sum()) for j in range(4)) + " |\n")
    for j, what in ((1, "auto"), (2, "given"), (3, "no shift")):
        d = np.abs(tot[:, j] - tot[:, 0])
        e = np.abs(R[:, j] - R[:, 0]).sum(1)   # class by class: a Car become a Pedestrian counts 2
        print(f"- {what}: named objects per scan differ by 0 in {(d == 0).sum()}, 1 in {(d == 1).sum()}, "
              f"more in {(d > 1).sum()} of {n} scans (at most {d.max()}); "
              f"mean |difference| {d.mean():.2f} per scan; counted class by class, at most {e.max()}, "
              f"more than 1 in {(e > 1).sum()} scans, mean {e.mean():.2f}")
    print(f"- height found as it is: {H[:, 0].min():.2f} to {H[:, 0].max():.2f} m (median {np.median(H[:, 0]):.2f}); "
          f"shifted: {H[:, 1].min():.2f} to {H[:, 1].max():.2f} m; found shift {np.min(H[:, 1] - H[:, 0]):.3f} to "
          f"{np.max(H[:, 1] - H[:, 0]):.3f} m")
    print(f"- cost of finding it: {1000 * np.median(cost):.2f} ms per scan (median; max {1000 * np.max(cost):.2f})")


if __name__ == "__main__":
    main(sys.argv[1:])
