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
  flat. The innermost reference is ``-profile_height``. This follows ramps and hills, and
  keeps a car roof or a wall base from being taken for ground.

Every height here (``z_cut``, the innermost reference) and in the later stages (the crop band, the
context's fallback ground, the trained models' height features) is written for a sensor
``profile_height`` (1.73 m, KITTI's) above the road. :func:`mounting` finds the road's height under
the sensor from the scan itself, and :func:`mount_offset` says by how much the pipeline shifts a
scan's z so that its road lies where those heights expect (:func:`delis.pipeline.segment_scan`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .angles import _edge, azimuth_bins, azimuth_bins_numpy
from .geometry import float32_rows


@dataclass(frozen=True)
class GroundConfig:
    """Ground removal options.

    method: ``"sectors"`` (plane per polar bin, default) or ``"z"`` (height cut) or ``"none"``.
    z_cut: for ``"z"``: points with z below this are ground (DELIS: -1.64 m, the sensor is 1.73 m up).
    profile_height: the sensor's height above the road that every height option and the trained
        models are written for, metres (KITTI: 1.73).
    sensor_height: the scan's sensor height above the road: ``"auto"`` (default) finds it in each
        scan (:func:`mounting`) and shifts the scan in z so that its road lies ``profile_height``
        below the sensor; a number (metres) shifts every scan by ``sensor_height -
        profile_height`` (1.73: never).
    mount_tolerance: a found height further than this from ``profile_height`` is warned of
        (:class:`~delis.errors.MountingWarning`: another mounting?), metres.
    n_sectors, n_rings, max_range: the polar grid; rings grow with range (square-root spacing).
    n_lowest, seed_band: seeds are points within seed_band of the mean z of the n_lowest lowest.
    distance: points within this height of their bin's plane are ground, metres.
    max_slope_deg: steeper planes are rejected.
    max_step: largest height change of the ground from one ring to the next, metres.
    """

    method: str = "sectors"
    z_cut: float = -1.64
    profile_height: float = 1.73
    sensor_height: float | str = "auto"
    mount_tolerance: float = 0.3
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
        return _sector_planes(np.asarray(points), cfg)
    raise ValueError(f"unknown ground method {cfg.method!r} (expected sectors, z or none)")


def _ring_edges(cfg: GroundConfig) -> np.ndarray:
    # square-root spacing: fine rings near the sensor where points are dense, coarse far away
    return cfg.max_range * (np.linspace(0.0, 1.0, cfg.n_rings + 1) ** 2)


def _bins(x: np.ndarray, y: np.ndarray, cfg: GroundConfig, azimuth=azimuth_bins) -> np.ndarray:
    """(N,) int64 polar bin of every point: ring * n_sectors + sector (``azimuth``: the sectors'
    function, compiled; its numpy reference gives the same). :func:`_polar_bins` is this, compiled."""
    r = np.sqrt(x * x + y * y)
    # the inverse of the square-root spacing, instead of a search over the edges
    ring = np.minimum((cfg.n_rings * np.sqrt(r / cfg.max_range)).astype(np.int64), cfg.n_rings - 1)
    # ((arctan2(y, x) + pi) * (n / 2 pi)).astype(int64) % n in float32, compiled (delis/angles.py)
    sector = azimuth(x, y, cfg.n_sectors)
    return ring * cfg.n_sectors + sector


def _polar_bins(x: np.ndarray, y: np.ndarray, cfg: GroundConfig) -> np.ndarray:
    """:func:`_bins` in one compiled pass (x, y contiguous float32), the same bins: the ring in
    numpy's float32 steps, the sector as :func:`delis.angles.azimuth_bins` finds it (a point near a
    sector edge, or not finite, gets :func:`_bins` with numpy's own azimuth)."""
    from ._native import polar_bins

    n = cfg.n_sectors
    out = np.empty(len(x), np.int64)
    unsure = np.empty(len(x), np.uint8)
    if polar_bins(x, y, int(cfg.n_rings), int(n), float(cfg.max_range), float(np.float32(np.pi)),
                  float(np.float32(n / (2 * np.pi))), _edge(n), out, unsure):
        i = np.flatnonzero(unsure)
        out[i] = _bins(x[i], y[i], cfg, azimuth=azimuth_bins_numpy)
    return out


def _sector_planes(p: np.ndarray, cfg: GroundConfig) -> np.ndarray:
    from ._native import ground_heights, ground_seed_sums, ground_walk, xyz_columns

    if float32_rows(p):
        x, y, z = np.empty((3, len(p)), np.float32)  # the columns in one pass
        xyz_columns(p, x, y, z)
    else:
        # float32 is ample for heights and halves the memory traffic; the plane sums are float64
        p = np.asarray(p[:, :3], dtype=np.float32)
        x, y, z = (np.ascontiguousarray(p[:, d]) for d in range(3))
    edges = _ring_edges(cfg)
    nb = cfg.n_rings * cfg.n_sectors
    b = _polar_bins(x, y, cfg)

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

    # walk outward ring by ring, every sector at once: a bin's plane is used where it lies within
    # the ring's step of the last used height in its sector (compiled; delis/native/reference.py's
    # sector_ground spells it out)
    tan_s = np.tan(np.radians(cfg.max_slope_deg))
    thr = cfg.max_step + tan_s * np.diff(edges)
    use_plane = np.empty(nb, dtype=bool)
    flat_h = np.empty(nb)
    ground_walk(plane_h, (enough & slope_ok).view(np.uint8), thr, float(-cfg.profile_height),
                use_plane.view(np.uint8), flat_h)

    # a point is ground when it lies less than `distance` above its bin's plane (or flat height)
    out = np.empty(len(z), dtype=bool)
    ground_heights(x, y, z, b, coef, use_plane, flat_h, float(cfg.distance), out.view(np.uint8))
    return out


# -- the mounting height, found from the scan ---------------------------------------------------

#: which points :func:`mounting` looks at: every ``MOUNT_STEP``-th, ``MOUNT_RING`` metres from the
#: sensor in BEV (beyond the ego vehicle, near enough for the road to be about flat)
MOUNT_STEP = 8
MOUNT_RING = (3.0, 15.0)
#: the mode of z is taken over bins this high; the road is the points within ``MOUNT_BAND`` of it
MOUNT_BIN = 0.1
MOUNT_BAND = 0.2
#: fewer road points than this (of the every-``MOUNT_STEP``-th) and no height is found
MOUNT_MIN_POINTS = 50


@dataclass(frozen=True)
class Mounting:
    """What :func:`mounting` finds in a scan.

    height: the road's depth below the sensor, metres (positive; NaN when the scan shows too
        little road near the sensor). far_share, near_share: the shares of the (finite) points
        beyond ``max_range`` (BEV) and within 1 m of the sensor: near 1 is a scan in another unit.
    """

    height: float
    far_share: float
    near_share: float


def mounting(points: np.ndarray, max_range: float = 60.0) -> Mounting:
    """The road's height under the sensor and the unit shares of a scan (N, >=3), Velodyne frame.

    The height is the median z of the road points near the sensor, negated: of every
    :data:`MOUNT_STEP`-th point within :data:`MOUNT_RING` metres (BEV), the densest
    :data:`MOUNT_BIN` m layer of z (the road: near the sensor it holds more returns than any
    wall, car side or kerb, which spread over many layers), then the median of the points within
    :data:`MOUNT_BAND` of it. Some 0.1 ms per 120k-point scan (the sample compiled). On the 25 KITTI object frames and
    the 108 scans of raw drive 0001 it finds 1.60 to 1.83 m (the HDL-64E is 1.73 m up).
    """
    n, n_far, n_near, zz = _mount_sample(points, max_range)
    n = max(n, 1)
    far, near = float(n_far) / n, float(n_near) / n
    if len(zz) < MOUNT_MIN_POINTS:
        return Mounting(float("nan"), far, near)
    z0 = zz.min()
    mode = z0 + (np.argmax(np.bincount(((zz - z0) / MOUNT_BIN).astype(np.int64))) + 0.5) * MOUNT_BIN
    road = zz[np.abs(zz - mode) <= MOUNT_BAND]
    if len(road) < MOUNT_MIN_POINTS:
        return Mounting(float("nan"), far, near)
    return Mounting(-float(_median(road)), far, near)


def _mount_sample(points: np.ndarray, max_range: float):
    """What :func:`mounting` counts in every :data:`MOUNT_STEP`-th point: (the finite, those beyond
    ``max_range`` in BEV, those within 1 m, the z (float32) of those within :data:`MOUNT_RING`);
    compiled for float32 points (``delis._native.mount_sample``, the same arithmetic)."""
    lo, hi = MOUNT_RING
    p = np.asarray(points)
    if float32_rows(p):
        from ._native import mount_sample

        zz = np.empty(len(p) // MOUNT_STEP + 1, np.float32)
        n, far, near, m = mount_sample(p, MOUNT_STEP, float(max_range), lo, hi, zz)
        return n, far, near, zz[:m]
    return _mount_sample_numpy(p, max_range)


def _mount_sample_numpy(points: np.ndarray, max_range: float):
    """:func:`_mount_sample` in numpy: its definition."""
    s = np.asarray(points[::MOUNT_STEP, :3], dtype=np.float32)
    x, y, z = s[:, 0], s[:, 1], s[:, 2]
    r2 = x * x + y * y
    d2 = r2 + z * z
    lo, hi = MOUNT_RING
    zz = z[(r2 >= lo * lo) & (r2 <= hi * hi) & (np.abs(z) <= 50.0)]
    return int(np.isfinite(d2).sum()), int((r2 > max_range ** 2).sum()), int((d2 < 1.0).sum()), zz


def _median(a: np.ndarray):
    """``np.median(a)`` of a 1-D array, the same value, without the numpy.ma import its first call
    costs (10 ms: ``delis run`` on one scan in a shell loop pays it every time)."""
    k = len(a) // 2
    if len(a) % 2:
        return np.partition(a, k)[k]
    part = np.partition(a, [k - 1, k])
    return np.mean(part[k - 1:k + 1])


def mount_offset(cfg: GroundConfig, found: float | None) -> float:
    """Metres added to every z of a scan so that its road lies ``profile_height`` below the
    sensor: ``sensor_height - profile_height`` for a given height; for ``"auto"``, the found
    height (:func:`mounting`) minus ``profile_height`` (0 where none was found). Every scan is
    shifted by its own found height, also one near the profile's: a scan and the same scan
    from a sensor mounted higher are then seen alike, to the float."""
    if cfg.sensor_height == "auto":
        if found is None or not np.isfinite(found):
            return 0.0
        return float(found) - cfg.profile_height
    return float(cfg.sensor_height) - cfg.profile_height
