"""Azimuth and elevation bins of points, as the ground's sectors and the context's range image use them.

The bins are defined by numpy's float32 formulas (:func:`azimuth_bins_numpy`,
:func:`elevation_rows_numpy`). numpy's float32 ``arctan2`` calls the C library's ``atan2f`` one
point at a time here (about 4 ms for a 116k-point scan); the compiled kernels
(``delis._native.azimuth_bins``, ``elevation_rows``, in ``delis/native/angles.c``) compute the
angle with a polynomial good to about 1e-9 rad, which decides the bin of every point that is not
within :data:`EDGE` of a bin edge (in bin units). Those few, under 1 in 100, are recomputed
with the numpy formula, so the result is numpy's bin for every point, whatever the C library.
"""

from __future__ import annotations

import numpy as np

#: how near a bin edge (in bin units) a point's fast angle must lie for numpy to decide its bin:
#: at least this, and 16 float32 steps of the largest bin value (azimuths: 0.004 bin for 2,048
#: columns). numpy's float32 result is off the true value by a few such steps (the angle, the
#: sum and the product are each rounded); the fast angle's error is under 1e-6 bin.
EDGE = 1e-3


def _edge(top: int) -> float:
    return max(EDGE, 16.0 * top * 2.0 ** -23)


def azimuth_bins_numpy(x: np.ndarray, y: np.ndarray, n: int) -> np.ndarray:
    """(m,) int64: ``((arctan2(y, x) + pi) * (n / 2 pi)).astype(int64) % n`` in float32 (x, y float32)."""
    x = np.asarray(x, np.float32)
    y = np.asarray(y, np.float32)
    return ((np.arctan2(y, x) + np.float32(np.pi)) * np.float32(n / (2 * np.pi))).astype(np.int64) % n


def elevation_rows_numpy(z: np.ndarray, rb: np.ndarray, low_deg: float, step_deg: float, h: int) -> np.ndarray:
    """(m,) int64: ``clip(((arctan2(z, rb) * 180 / pi - low) / step).astype(int64), 0, h - 1)`` in
    float32 (z, rb float32: height and distance in the xy plane)."""
    el = np.arctan2(np.asarray(z, np.float32), np.asarray(rb, np.float32)) * np.float32(180 / np.pi)
    return np.clip(((el - np.float32(low_deg)) / np.float32(step_deg)).astype(np.int64), 0, h - 1)


def azimuth_bins(x: np.ndarray, y: np.ndarray, n: int) -> np.ndarray:
    """:func:`azimuth_bins_numpy`, compiled: the same bins."""
    from ._native import azimuth_bins as kernel

    x = np.ascontiguousarray(x, dtype=np.float32)
    y = np.ascontiguousarray(y, dtype=np.float32)
    out = np.empty(len(x), np.int64)
    unsure = np.empty(len(x), np.uint8)
    if kernel(x, y, float(np.float32(np.pi)), float(np.float32(n / (2 * np.pi))), int(n), _edge(n), out, unsure):
        i = np.flatnonzero(unsure)
        out[i] = azimuth_bins_numpy(x[i], y[i], n)
    return out


def elevation_rows(z: np.ndarray, rb: np.ndarray, low_deg: float, step_deg: float, h: int) -> np.ndarray:
    """:func:`elevation_rows_numpy`, compiled: the same rows."""
    from ._native import elevation_rows as kernel

    z = np.ascontiguousarray(z, dtype=np.float32)
    rb = np.ascontiguousarray(rb, dtype=np.float32)
    out = np.empty(len(z), np.int64)
    unsure = np.empty(len(z), np.uint8)
    if kernel(z, rb, float(np.float32(180 / np.pi)), float(np.float32(low_deg)), float(np.float32(step_deg)), int(h),
              _edge(h), out, unsure):
        i = np.flatnonzero(unsure)
        out[i] = elevation_rows_numpy(z[i], rb[i], low_deg, step_deg, h)
    return out
