"""The per-stage timing of scripts/bench/bench_stages.py: a worker run in each checkout, and the table.

The worker is Python source run as ``python -c`` with the checkout as its working folder, so
that it imports that checkout's delis first; it keeps each stage's fastest run per frame.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

WORKER = r'''
import os, sys, json, time, tempfile
os.environ["OMP_NUM_THREADS"] = "1"; os.environ["OPENBLAS_NUM_THREADS"] = "1"
import numpy as np
from delis.io.readers import open_input
from delis.pipeline import PipelineConfig, segment_scan
from delis.classify.classifier import Classifier
try:
    from delis.pipeline import classify_segments
except ImportError:  # before the stages moved into the pipeline
    from delis.classify.classifier import classify_segments
from delis.io.writers import write_classified
from delis import _native
try:  # as the commands do (delis/heap.py); a checkout from before it has none
    from delis.heap import keep_freed_memory
    keep_freed_memory()
except ImportError:
    pass
root, repeat = sys.argv[1], int(sys.argv[2])
ds = open_input(root)
cfg, clf = PipelineConfig(), Classifier(None, threads=1)
res = {}
with tempfile.TemporaryDirectory() as out:
    for i in range(len(ds)):
        best = {}
        def keep(k, v):
            best[k] = min(best.get(k, 1e9), v)
        for r in range(repeat + 1):
            t0 = time.perf_counter(); scan = ds[i]; t1 = time.perf_counter()
            tim = {}
            segs = segment_scan(scan, cfg, timings=tim); t2 = time.perf_counter()
            classify_segments(segs, clf); t3 = time.perf_counter()
            write_classified(segs, out, overwrite=True); t4 = time.perf_counter()
            p = scan.points
            t5 = time.perf_counter(); raw = np.fromfile(scan.path, np.float32); t6 = time.perf_counter()
            x, y = p[:, 0], p[:, 1]; m = (x * x + y * y) < 3600.0; t7 = time.perf_counter()
            z = np.ascontiguousarray(p[:, 2]); zero = np.zeros(len(z), np.int64); o = np.empty(len(z), np.uint8)
            t8 = time.perf_counter()
            _native.ground_heights(z, z, z, zero, np.zeros((1, 3)), np.zeros(1, np.uint8), np.zeros(1), 0.2, o)
            t9 = time.perf_counter()
            if r == 0:
                continue  # warm-up
            keep("read", t1 - t0)
            for k, v in tim.items():
                keep(k, v)
            keep("segment_scan", t2 - t1); keep("classify", t3 - t2); keep("write", t4 - t3); keep("all", t4 - t0)
            keep("floor: np.fromfile", t6 - t5); keep("floor: numpy pass", t7 - t6); keep("floor: compiled pass", t9 - t8)
        best["n_points"] = len(scan.points); best["n_clusters"] = len(segs)
        res[scan.frame] = best
print("RESULT" + json.dumps(res))
'''

#: the floor beside each stage: what touching every point once costs on this machine
FLOOR = {"read": "floor: np.fromfile", "finite": "floor: numpy pass", "crop": "floor: numpy pass",
         "ground": "floor: compiled pass", "segment": "floor: compiled pass", "clusters": "floor: compiled pass",
         "context": "floor: compiled pass", "segment_scan": "floor: compiled pass",
         "all": "floor: np.fromfile"}
ORDER = ["read", "finite", "ground", "crop", "segment", "clusters", "context", "segment_scan", "classify", "write",
         "all"]


def run_one(checkout: Path, frames: Path, repeat: int) -> dict:
    """{frame: {stage: best seconds, n_points, n_clusters}} for ``checkout`` on the scans of ``frames``."""
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    code = WORKER  # python -c in cwd=checkout imports that checkout's delis first
    p = subprocess.run([sys.executable, "-c", code, str(frames), str(repeat)], cwd=checkout, env=env,
                       capture_output=True, text=True)
    if p.returncode:
        sys.exit(f"{checkout}: the benchmark failed:\n{p.stderr[-3000:]}")
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT")][-1]
    return json.loads(line[6:])




def stage_table(runs: dict[Path, list[dict]], frames_root: Path, repeat: int, rounds: int) -> str:
    """The Markdown table: per stage, the median over frames of each checkout's per-frame best (ms),
    the first checkout over the second, and the physical floor beside it."""
    checkouts = list(runs)
    # per frame, the best over rounds; then the median (and p90 for "all") over frames
    best = {}
    for c, rs in runs.items():
        frames = rs[0].keys()
        best[c] = {f: {k: min(r[f][k] for r in rs) for k in rs[0][f]} for f in frames}
    first = checkouts[0]
    frames = sorted(best[first])
    keys = [k for k in ORDER if k in best[first][frames[0]]] + sorted(k for k in best[first][frames[0]]
                                                                      if k.startswith("floor"))
    med = {c: {k: statistics.median(best[c][f][k] for f in frames) for k in keys} for c in checkouts}
    p90 = {c: sorted(best[c][f]["all"] for f in frames)[int(0.9 * (len(frames) - 1))] for c in checkouts}
    n_pts = statistics.median(best[first][f]["n_points"] for f in frames)
    n_cl = statistics.median(best[first][f]["n_clusters"] for f in frames)
    names = [c.name for c in checkouts]
    lines = [f"{len(frames)} object frames ({frames_root}), median {n_pts:.0f} points and {n_cl:.0f} clusters; one "
             f"thread; per frame the best of {repeat} runs x {rounds} rounds, then the median over frames (ms)",
             "", "| stage | " + " | ".join(names) + (" | ratio |" if len(names) > 1 else " |") + " floor | x floor |",
             "|---|" + "---:|" * len(names) + ("---:|" if len(names) > 1 else "") + "---:|---:|"]
    for k in keys + ["all p90", "Hz (median)", "Hz (p90)"]:
        if k == "all p90":
            vals = [p90[c] for c in checkouts]
        elif k.startswith("Hz"):
            vals = [1 / (med[c]["all"] if "median" in k else p90[c]) for c in checkouts]
        else:
            vals = [med[c][k] for c in checkouts]
        fmt = (lambda v: f"{v:.1f}") if k.startswith("Hz") else (lambda v: f"{1000 * v:.2f}")
        row = f"| {k} | " + " | ".join(fmt(v) for v in vals)
        if len(vals) > 1:
            row += f" | {vals[0] / vals[1]:.2f}"
        fl = med[first].get(FLOOR.get(k, ""))
        row += f" | {1000 * fl:.2f} | {vals[0] / fl:.0f}" if fl else " | | "
        lines.append(row + " |")
    return "\n".join(lines) + "\n"
