"""Ego motion from the scans against a raw drive's oxts: `delis track --odometry clusters` and kiss-icp.

    python scripts/eval/eval_odometry.py [RAW_DRIVE] [--no-kiss-icp] [--no-results]
        (default: raw drive 0001 of $DELIS_DATA, ../shared/kitti; writes docs/results/odometry.md)

Each scan is segmented as `delis track` segments it (the default pipeline); ClusterOdometry, the
fallback of `--odometry auto` where a sequence has no oxts, takes its poses from the segments,
KISS-ICP (`pip install 'delis[odometry]'`, delis's settings) from the points. Both are compared,
in the plane, with the oxts poses (Velodyne -> world, as `delis track` reads them): the error of
each scan-to-scan motion (translation, heading) and the drift at the drive's end. The time is the
odometry's own, per scan, on this process (one thread).
"""

from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from delis.experiments.data import data_root  # noqa: E402
from delis.experiments.report import recording  # noqa: E402
from delis.io.readers import open_input  # noqa: E402
from delis.pipeline import PipelineConfig, segment_scan  # noqa: E402
from delis.track.ego import ClusterOdometry, KissOdometry, oxts_poses  # noqa: E402


def planar(T: np.ndarray) -> np.ndarray:
    """(3, 3) the plane's part (x, y, heading) of a (4, 4) pose."""
    out = np.eye(3)
    th = np.arctan2(T[1, 0], T[0, 0])
    out[:2, :2] = [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]
    out[:2, 2] = T[:2, 3]
    return out


def errors(truth: list[np.ndarray], est: list[np.ndarray]) -> dict:
    """Scan-to-scan motion errors of ``est`` against ``truth`` (both (4, 4) poses, in order)."""
    G = [planar(np.linalg.inv(truth[0]) @ g) for g in truth]
    E = [planar(np.linalg.inv(est[0]) @ e) for e in est]
    trans, turn, steps = [], [], []
    for i in range(1, len(G)):
        dg, de = np.linalg.inv(G[i - 1]) @ G[i], np.linalg.inv(E[i - 1]) @ E[i]
        e = np.linalg.inv(dg) @ de
        trans.append(np.hypot(e[0, 2], e[1, 2]))
        turn.append(abs(np.degrees(np.arctan2(e[1, 0], e[0, 0]))))
        steps.append(np.hypot(dg[0, 2], dg[1, 2]))
    end = np.linalg.inv(G[-1]) @ E[-1]
    return {"trans": np.array(trans), "turn": np.array(turn), "path": float(np.sum(steps)),
            "drift": float(np.hypot(end[0, 2], end[1, 2])), "step": float(np.mean(steps))}


def measure(drive: str, kiss: bool) -> None:
    ds = open_input(drive)
    pose = oxts_poses(ds)
    if pose is None:
        raise SystemExit(f"{drive}: no oxts poses to compare with")
    truth = [pose(i) for i in range(len(ds))]
    methods = {"clusters (`--odometry clusters`, the `auto` fallback)": ClusterOdometry()}
    if kiss:
        methods["KISS-ICP (`--odometry kiss-icp`)"] = KissOdometry()
    est = {k: [] for k in methods}
    secs = {k: [] for k in methods}
    cfg = PipelineConfig()
    for i in range(len(ds)):
        scan = ds[i]
        segs = segment_scan(scan, cfg)
        for name, odo in methods.items():
            t = time.perf_counter()
            est[name].append(odo(segs if isinstance(odo, ClusterOdometry) else scan.points))
            secs[name].append(time.perf_counter() - t)
    print(f"{len(ds)} scans of {drive}, in the plane against its oxts. Error of each scan-to-scan motion: the "
          "translation (cm) and heading (degrees) of the estimated motion composed with the inverse of the true one; "
          "drift: the distance between the estimated and the true last pose, the first aligned.\n")
    print("| odometry | translation error, mean / median / p90 (cm) | heading error, mean (deg) | drift at the end (m) "
          "| time per scan, median (ms) |")
    print("|---|---|---:|---:|---:|")
    for name in methods:
        e = errors(truth, est[name])
        t = 100 * e["trans"]
        print(f"| {name} | {t.mean():.1f} / {np.median(t):.1f} / {np.percentile(t, 90):.1f} | {e['turn'].mean():.3f} | "
              f"{e['drift']:.2f} of {e['path']:.0f} | {1000 * np.median(secs[name]):.2f} |")
    print(f"\nThe car moves {100 * e['step']:.0f} cm a scan on average. The time does not include the segmentation, "
          "which `delis track` runs anyway.")


def main(argv) -> int:
    no_results = "--no-results" in argv
    kiss = "--no-kiss-icp" not in argv
    if kiss:
        import importlib.util

        kiss = importlib.util.find_spec("kiss_icp") is not None
    args = [a for a in argv if not a.startswith("--")]
    drive = args[0] if args else str(data_root() / "raw" / "2011_09_26" / "2011_09_26_drive_0001_sync")
    with recording("odometry", "Ego motion from the scans, against oxts", "scripts/eval/eval_odometry.py", drive, argv,
                   folder=False if no_results else None):
        measure(drive, kiss)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
