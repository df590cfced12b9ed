"""Benchmark `delis run` per real scan: reading the .bin to written KITTI labels, on one core.

    python scripts/bench/bench_run.py [INPUT ...] [--repeat N] [--cpu K]

Default inputs: the real full scans with a calib in ../shared/kitti (the labelled object frames
and the first 20 scans of the raw drive), so every scan ends in a KITTI label file. Times, per scan,
what `delis run` does for it in a running process: read, segment, classify with the bundled
model, write `<frame>.npz` and `<frame>.txt`; torch and BLAS are pinned to one thread, and freed
memory stays in the process as the commands keep it (delis/heap.py); the process runs on one core
(the last, or --cpu K; -1: not pinned). Prints
the median, the 90th percentile and Hz as a Markdown table, plus the stages.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from delis.experiments.bench import add_cpu_option, pin_cpu  # noqa: E402
from delis.experiments.data import data_root  # noqa: E402
from delis.experiments.report import recording  # noqa: E402

SHARED = data_root()  # $DELIS_DATA, else ../shared/kitti beside the repository


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("inputs", nargs="*")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--results", default=None, help="folder of the result file [docs/results]")
    ap.add_argument("--no-results", action="store_true", help="write no result file")
    add_cpu_option(ap)
    a = ap.parse_args()
    pinned = pin_cpu(a.cpu)
    with recording("bench_run", "delis run per scan, one core", "scripts/bench/bench_run.py",
                   str(data_root()) + (f"; {pinned}" if pinned else ""), sys.argv[1:],
                   folder=False if a.no_results else a.results) as rec:

        from delis.heap import keep_freed_memory
        from delis.io.readers import open_inputs
        from delis.classify.classifier import Classifier
        from delis.pipeline import classify_segments
        from delis.io.writers import write_classified
        from delis.pipeline import PipelineConfig, segment_scan

        drive = SHARED / "raw" / "2011_09_26" / "2011_09_26_drive_0001_sync"
        inputs = a.inputs or [str(SHARED / "object" / "training"), str(drive)]
        datasets = open_inputs(inputs)
        # the raw drive (read with its calib) contributes its first 20 scans only
        items = [(ds, i) for ds in datasets for i in range(len(ds) if a.inputs or ds.kind != "raw drive" else 20)]
        keep_freed_memory()   # as the commands do
        cfg = PipelineConfig()
        clf = Classifier(None, threads=1)
        total, stages, n_clusters = [], {"read": [], "segment": [], "classify": [], "write": []}, []
        with tempfile.TemporaryDirectory() as out:
            for rep in range(a.repeat + 1):  # the first pass warms caches and lazy imports
                for ds, i in items:
                    t0 = time.perf_counter()
                    scan = ds[i]
                    if scan.calib is None:
                        continue
                    t1 = time.perf_counter()
                    segs = segment_scan(scan, cfg)
                    t2 = time.perf_counter()
                    classify_segments(segs, clf)
                    t3 = time.perf_counter()
                    write_classified(segs, out, overwrite=True)
                    t4 = time.perf_counter()
                    if rep == 0:
                        continue
                    total.append(t4 - t0)
                    n_clusters.append(len(segs))
                    for k, v in zip(stages, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                        stages[k].append(v)
        if not total:
            sys.exit("no scan with a calib found")
        med = statistics.median(total)
        p90 = sorted(total)[int(0.9 * (len(total) - 1))]
        print(f"{len(total) // a.repeat} scans with calib, {a.repeat} repeats, one thread; "
              f"{min(n_clusters)}-{max(n_clusters)} clusters per scan (median {statistics.median(n_clusters):.0f})\n")
        print("| delis run, per scan | median ms | p90 ms | Hz |")
        print("|---|---:|---:|---:|")
        print(f"| read .bin -> KITTI label .txt written | {1000 * med:.1f} | {1000 * p90:.1f} | {1 / med:.1f} |")
        rec.summary = {"median_ms": 1000 * med, "p90_ms": 1000 * p90, "hz": 1 / med, "scans": len(total) // a.repeat}
        for k, v in stages.items():
            print(f"| &nbsp;&nbsp;{k} | {1000 * statistics.median(v):.1f} | | |")


if __name__ == "__main__":
    main()
