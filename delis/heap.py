"""Freed memory kept in the process between scans, so that each scan does not fault its pages in anew.

glibc's malloc maps every block of over 128 KiB on its own and unmaps it when freed (the bound
grows with what is freed, but numpy's arrays of a scan go on crossing it), and it returns the
heap's top to the system beyond 128 KiB. A scan's arrays (some 100 of 0.1-2 MB) are then faulted
in page by page on every scan: 3,000 page faults a scan, measured with ``perf stat`` on the 25
object frames (82,000 in all against 20,000 with the bounds below), and 12.0 against 15.0 scans a
second for ``delis run`` on this machine, a virtual one where a fault is dear; the outputs do not
change. The process keeps what its largest scan needed (the peak resident size stayed 68 MB).

:func:`keep_freed_memory` raises both bounds. ``delis``'s commands call it (and their workers);
the API leaves the process's malloc alone, and a program that detects many scans with it may call
``delis.heap.keep_freed_memory()`` once. Without glibc it does nothing.
"""

from __future__ import annotations

#: blocks up to this size come from the heap, not from a mapping of their own
MMAP_THRESHOLD = 256 << 20
#: free memory at the heap's top up to this size stays in the process
TRIM_THRESHOLD = 512 << 20


def keep_freed_memory() -> bool:
    """Raise glibc malloc's bounds (:data:`MMAP_THRESHOLD`, :data:`TRIM_THRESHOLD`) for this
    process; True where done, False without glibc or without the compiled kernels."""
    try:
        from ._native import keep_heap
    except ModuleNotFoundError:   # the kernels not built: the commands say so where they need them
        return False
    return bool(keep_heap(MMAP_THRESHOLD, TRIM_THRESHOLD))
