"""Timing helpers of the benchmarks under scripts/bench/."""

from __future__ import annotations

import os


def add_cpu_option(ap) -> None:
    """The benchmarks' ``--cpu``: the one core they run on (see :func:`pin_cpu`)."""
    ap.add_argument("--cpu", type=int, default=None,
                    help="run on this one core (default: the last one; -1: wherever the system puts it)")


def pin_cpu(cpu: int | None = None) -> str:
    """Keep this process, and the processes it starts, on one core: ``cpu``, by default the last
    one (on this 2-core machine the first takes the system's interrupts, and a benchmark that the
    scheduler moves between the two timed the same code up to 1.6 times apart); -1 leaves it to
    the system. Returns the words for the result file's header ("" where nothing was pinned)."""
    if cpu == -1 or not hasattr(os, "sched_setaffinity"):
        return ""
    allowed = sorted(os.sched_getaffinity(0))
    core = allowed[-1] if cpu is None else cpu
    if core not in allowed:
        raise SystemExit(f"--cpu {core}: this process may run on cores {allowed} only")
    os.sched_setaffinity(0, {core})
    return f"pinned to core {core}"
