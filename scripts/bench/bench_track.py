"""Benchmark `delis track` per real scan on one core: read, segment, classify, track, write.

    python scripts/bench/bench_track.py [INPUT ...] [--odometry none|oxts|kiss-icp] [--cpu K]

Default inputs: tracking sequence 0000 (54 scans, sensor frame) and the raw drive 0001 (108 scans,
oxts poses) in ../shared/kitti. Each sequence is tracked once to warm caches and lazy imports, then
timed scan by scan in a running process, the way `delis track` does it (Detector.detect, then
SequenceTracker.add, then the npz and KITTI .txt written; the KITTI tracking file at the end of the
sequence is included in the last scan's time). torch and BLAS are pinned to one thread, the process
to one core (the last, or --cpu K; -1: not pinned). Prints the
median, the 90th percentile and Hz as a Markdown table, and the tracking step alone.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from delis.experiments.bench import add_cpu_option, pin_cpu  # noqa: E402
from delis.experiments.data import data_root  # noqa: E402

SHARED = data_root()  # $DELIS_DATA, else ../shared/kitti beside the repository


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("inputs", nargs="*")
    ap.add_argument("--odometry", choices=["auto", "clusters", "none", "kiss-icp"], default="auto")
    ap.add_argument("--max-scans", type=int, default=0, help="at most this many scans per input (0 = all)")
    add_cpu_option(ap)
    a = ap.parse_args(argv)
    pinned = pin_cpu(a.cpu)
    if pinned:
        print(f"({pinned})")

    from delis.api import Detector
    from delis.heap import keep_freed_memory
    from delis.io.readers import open_input
    from delis.io.tracking import frame_number, write_tracking
    from delis.io.writers import write_classified
    from delis.track import SequenceTracker
    from delis.track.ego import EgoMotion

    inputs = a.inputs or [str(SHARED / "tracking" / "training" / "velodyne" / "0000"),
                          str(SHARED / "raw" / "2011_09_26" / "2011_09_26_drive_0001_sync")]
    keep_freed_memory()   # as `delis track` does
    det = Detector(threads=1)
    rows = []
    for spec in inputs:
        ds = open_input(spec)
        ds.read_labels = False
        n = len(ds) if a.max_scans <= 0 else min(a.max_scans, len(ds))
        for _rep in range(2):                     # the first pass warms up
            st = SequenceTracker()
            ego = EgoMotion(a.odometry, ds)
            total, track = [], []
            with tempfile.TemporaryDirectory() as out:
                for i in range(n):
                    t0 = time.perf_counter()
                    scan = ds[i]
                    segs = det.detect(scan)
                    t1 = time.perf_counter()
                    pose = ego(i, segs, lambda s=scan: s.points)
                    segs = st.add(segs, pose, frame_number(ds, i, i))
                    t2 = time.perf_counter()
                    write_classified(segs, out)
                    if i == n - 1:
                        write_tracking(os.path.join(out, "t.txt"), st.kitti_rows(segs.calib))
                    total.append(time.perf_counter() - t0)
                    track.append(t2 - t1)
        med = statistics.median(total)
        p90 = sorted(total)[int(0.9 * (len(total) - 1))]
        rows.append((spec, n, ego.kind, med, p90, statistics.median(track)))
    print("| input | scans | ego motion | median ms | p90 ms | Hz (median) | tracking step ms |")
    print("|---|---:|---|---:|---:|---:|---:|")
    for spec, n, ego, med, p90, tr in rows:
        print(f"| {Path(spec).name} | {n} | {ego} | {1e3 * med:.1f} | {1e3 * p90:.1f} | {1 / med:.1f} | {1e3 * tr:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
