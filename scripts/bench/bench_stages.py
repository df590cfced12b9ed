"""Per-stage time of `delis run` on the shared object frames, beside the physical floor, for one
or more checkouts side by side (one thread).

    python scripts/bench/bench_stages.py [--checkout PATH ...] [--repeat N] [--rounds R] [--cpu K] [--results DIR | --no-results]

Each checkout (default: this one) is timed in its own subprocess (``python -c`` run in the checkout,
which puts it first on the import path), the checkouts taking turns for R rounds so that a machine
shared with other work slows them alike, all on one core (the last, or --cpu K; -1: not pinned);
every round reads each frame, runs the stages N times and keeps each
stage's fastest run per frame. Stages: read (the .bin), and the pipeline's own timings (finite,
ground, crop, segment, clusters, context), then classify (bundled model) and write (npz + KITTI
.txt), as ``delis run`` does them. The floor, measured in the same subprocess: reading the file
(``np.fromfile``), one numpy pass over the points (x*x + y*y, float32), one compiled pass (the
ground-height kernel: a load and a compare per point). Prints a Markdown table (median over
frames of the per-frame best, in ms; the ratio columns the first checkout's time over each other's)
and writes it to docs/results/bench_stages.md (``--results DIR``: another folder).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from delis.experiments.bench import add_cpu_option, pin_cpu
from delis.experiments.bench.stages import run_one, stage_table
from delis.experiments.data import data_root
from delis.experiments.report import recording

ROOT = Path(__file__).resolve().parents[2]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkout", action="append", type=Path, help="a delis checkout (repeatable; default: this one)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--results", default=None, help="folder of the result file [docs/results]")
    ap.add_argument("--no-results", action="store_true", help="write no result file")
    add_cpu_option(ap)
    a = ap.parse_args()
    pinned = pin_cpu(a.cpu)  # the checkouts' processes inherit the core
    frames = data_root() / "object" / "training"  # $DELIS_DATA, else ../shared/kitti beside the repository
    checkouts = [c.resolve() for c in (a.checkout or [ROOT])]
    runs = {c: [] for c in checkouts}
    for _ in range(a.rounds):   # the checkouts take turns, so that a busy machine slows them alike
        for c in checkouts:
            runs[c].append(run_one(c, frames, a.repeat))
    names = ", ".join(str(c) for c in checkouts)
    with recording("bench_stages", "delis run per stage, beside the floor, one core", "scripts/bench/bench_stages.py",
                   f"{frames}; checkouts {names}" + (f"; {pinned}" if pinned else ""), sys.argv[1:], folder=False if a.no_results else a.results):
        print(stage_table(runs, frames, a.repeat, a.rounds))


if __name__ == "__main__":
    main()
