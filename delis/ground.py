"""Ground removal: which points are ground.

Two methods, one signature ``ground_mask(points, cfg) -> (N,) bool`` (True = ground):

- ``"z"``: the DELIS cut, every point below ``z_cut`` metres (Velodyne frame) is ground.
  Simple, and wrong on slopes: uphill ground survives, downhill objects lose their feet.
- ``"sectors"`` (default): a plane per polar bin. The scan is split into ``n_sectors`` azimuth
  sectors by ``n_rings`` range rings. In each bin the lowest points are the seeds (within
  ``seed_band`` of the mean of the lowest ``n_lowest``), a plane z = a x + b y + c is fitted to
  them by least squares, and the points within ``distance`` of it are ground. A bin's plane is
  taken only if it is no steeper than ``max_slope_deg`` and its height at the bin's middle is
  within ``max_step`` (+ the slope allowance over the ring's width) of the ground found in the
  next ring inward of the same sector; otherwise the inner ring's ground height carries on,
  flat. The innermost reference is ``-sensor_height``. This follows ramps and hills, and
  keeps a car roof or a wall base from being taken for ground.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GroundConfig:
    """Ground removal options.

    method: ``"sectors"`` (plane per polar bin, default) or ``"z"`` (height cut) or ``"none"``.
    z_cut: for ``"z"``: points with z below this are ground (DELIS: -1.64 m, the sensor is 1.73 m up).
    sensor_height: height of the sensor above the road, metres (KITTI: 1.73).
    n_sectors, n_rings, max_range: the polar grid; rings grow with range (square-root spacing).
    n_lowest, seed_band: seeds are points within seed_band of the mean z of the n_lowest lowest.
    distance: points within this height of their bin's plane are ground, metres.
    max_slope_deg: steeper planes are rejected.
    max_step: largest height change of the ground from one ring to the next, metres.
    """

    method: str = "sectors"
    z_cut: float = -1.64
    sensor_height: float = 1.73
    n_sectors: int = 64
    n_rings: int = 24
    max_range: float = 80.0
    n_lowest: int = 10
    seed_band: float = 0.2
    distance: float = 0.15
    max_slope_deg: float = 12.0
    max_step: float = 0.35


def ground_mask(points: np.ndarray, cfg: GroundConfig = GroundConfig()) -> np.ndarray:
    """(N, >=3) points -> (N,) bool, True where the point is ground."""
    if cfg.method == "none":
        return np.zeros(len(points), dtype=bool)
    if cfg.method == "z":
        return np.asarray(points[:, 2] < cfg.z_cut)
    if cfg.method == "sectors":
        # float32 is ample for heights and halves the memory traffic; the plane sums are float64
        return _sector_planes(np.asarray(points[:, :3], dtype=np.float32), cfg)
    raise ValueError(f"unknown ground method {cfg.method!r} (expected sectors, z or none)")


def _ring_edges(cfg: GroundConfig) -> np.ndarray:
    # square-root spacing: fine rings near the sensor where points are dense, coarse far away
    return cfg.max_range * (np.linspace(0.0, 1.0, cfg.n_rings + 1) ** 2)


def _bins(x: np.ndarray, y: np.ndarray, cfg: GroundConfig) -> np.ndarray:
    """(N,) int64 polar bin of every point: ring * n_sectors + sector."""
    r = np.sqrt(x * x + y * y)
    # the inverse of the square-root spacing, instead of a search over the edges
    ring = np.minimum((cfg.n_rings * np.sqrt(r / cfg.max_range)).astype(np.int64), cfg.n_rings - 1)
    sector = ((np.arctan2(y, x) + np.pi) * (cfg.n_sectors / (2 * np.pi))).astype(np.int64) % cfg.n_sectors
    return ring * cfg.n_sectors + sector


def _sector_planes(p: np.ndarray, cfg: GroundConfig) -> np.ndarray:
    from ._native import ground_heights, ground_seed_sums

    x, y, z = (np.ascontiguousarray(p[:, d]) for d in range(3))
    edges = _ring_edges(cfg)
    nb = cfg.n_rings * cfg.n_sectors
    b = _bins(x, y, cfg)

    # per bin: the seeds (below the mean z of the n_lowest lowest points + seed_band) and the sums
    # of their least-squares plane's normal equations (compiled: one pass, no sort)
    sums = np.empty((nb, 9))
    ground_seed_sums(x, y, z, b, nb, int(cfg.n_lowest), float(cfg.seed_band), sums)
    n, sx, sy, sz, sxx, sxy, syy, sxz, syz = sums.T
    A = np.stack([np.stack([sxx, sxy, sx], -1), np.stack([sxy, syy, sy], -1), np.stack([sx, sy, n], -1)], -2)
    rhs = np.stack([sxz, syz, sz], -1)
    A = A + np.eye(3) * 1e-6
    enough = n >= 5
    coef = np.zeros((nb, 3))
    coef[enough] = np.linalg.solve(A[enough], rhs[enough][..., None])[..., 0]

    # bin middles, for the height of each plane there
    rm = 0.5 * (edges[:-1] + edges[1:])
    am = (np.arange(cfg.n_sectors) + 0.5) / cfg.n_sectors * 2 * np.pi - np.pi
    mx = (rm[:, None] * np.cos(am)[None, :]).ravel()
    my = (rm[:, None] * np.sin(am)[None, :]).ravel()
    plane_h = coef[:, 0] * mx + coef[:, 1] * my + coef[:, 2]
    slope_ok = np.hypot(coef[:, 0], coef[:, 1]) <= np.tan(np.radians(cfg.max_slope_deg))

    # walk outward ring by ring, every sector at once
    tan_s = np.tan(np.radians(cfg.max_slope_deg))
    ref = np.full(cfg.n_sectors, -cfg.sensor_height)
    use_plane = np.zeros(nb, dtype=bool)
    flat_h = np.zeros(nb)
    for k in range(cfg.n_rings):
        sl = slice(k * cfg.n_sectors, (k + 1) * cfg.n_sectors)
        dr = edges[k + 1] - edges[k]
        ok = enough[sl] & slope_ok[sl] & (np.abs(plane_h[sl] - ref) <= cfg.max_step + tan_s * dr)
        use_plane[sl] = ok
        flat_h[sl] = ref
        ref = np.where(ok, plane_h[sl], ref)

    # a point is ground when it lies less than `distance` above its bin's plane (or flat height)
    out = np.empty(len(z), dtype=bool)
    ground_heights(x, y, z, b, coef, use_plane, flat_h, float(cfg.distance), out.view(np.uint8))
    return out
