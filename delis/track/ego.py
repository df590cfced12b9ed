"""Ego motion: each scan's pose (Velodyne -> a fixed world frame), so that tracks live in the world.

Where it comes from, in order (``--odometry auto``):

1. **oxts**: a raw drive's ``oxts/`` (pykitti's ``T_w_imu`` and the drive's ``calib_imu_to_velo``)
   or a tracking sequence's ``oxts/SSSS.txt`` with its calib's ``Tr_imu_velo``;
2. otherwise the scans' own clusters (:class:`ClusterOdometry`, ``--odometry clusters``): the small
   compact clusters (poles, trunks, signs) of each scan aligned with the last scan's, a
   rigid 2-D fit, under a millisecond a scan.

``--odometry none`` tracks in the sensor frame (no pose): the tracker then follows relative motion,
which a constant-velocity model handles while the ego car drives straight, and headings are not
taken from motion. ``--odometry kiss-icp`` estimates the poses from the points with KISS-ICP (``pip
install 'delis[odometry]'``), more closely over long drives but at 0.08-0.38 s a scan on one core,
which alone breaks the 10 Hz budget (docs/results/tracking.md, docs/results/odometry.md).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..errors import ConfigError

ODOMETRY = ("auto", "oxts", "clusters", "kiss-icp", "none")


def oxts_poses(ds) -> Callable[[int], np.ndarray | None] | None:
    """``pose(i)`` (4, 4) Velodyne -> world of scan ``i`` of a dataset with oxts, or None when
    the dataset has none."""
    if hasattr(ds, "pose") and hasattr(ds, "poses_of"):          # a tracking sequence
        if all(ds.poses_of(s) is None for s in ds.sequences):
            return None
        return ds.pose
    data = getattr(ds, "data", None)                               # a raw drive (pykitti)
    if data is None:
        return None
    try:
        oxts = data.oxts
        T_imu_velo = np.linalg.inv(np.asarray(data.calib.T_velo_imu))
    except (AttributeError, OSError, ValueError, IndexError):
        return None
    if not oxts or len(oxts) != len(ds):
        return None
    poses = [np.asarray(o.T_w_imu) @ T_imu_velo for o in oxts]
    return lambda i: poses[i]


class KissOdometry:
    """Poses from the scans with KISS-ICP (the first scan's frame is the world)."""

    def __init__(self, max_range: float = 100.0, voxel_size: float = 1.0):
        try:
            from kiss_icp.config import KISSConfig
            from kiss_icp.kiss_icp import KissICP
        except ImportError:
            raise ConfigError("--odometry kiss-icp needs KISS-ICP: pip install 'delis[odometry]'") from None
        cfg = KISSConfig()
        cfg.data.max_range = max_range
        cfg.data.deskew = False
        cfg.mapping.voxel_size = voxel_size
        self.icp = KissICP(cfg)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, np.float64)[:, :3]
        p = p[np.isfinite(p).all(1)]
        self.icp.register_frame(p, np.zeros(len(p)))
        return np.asarray(self.icp.last_pose, np.float64).copy()


def _se2(theta: float, t) -> np.ndarray:
    T = np.eye(3)
    c, s = np.cos(theta), np.sin(theta)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 2] = t
    return T


def rigid_fit_2d(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(3, 3) the rotation and translation that take the points A (N, 2) closest to B (N, 2) in the
    least-squares sense (Kabsch in the plane)."""
    ma, mb = A.mean(0), B.mean(0)
    H = (A - ma).T @ (B - mb)
    theta = np.arctan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1])
    T = _se2(theta, (0.0, 0.0))
    T[:2, 2] = mb - T[:2, :2] @ ma
    return T


class ClusterOdometry:
    """Ego motion from the scans' own clusters, in the plane (the first scan's frame is the world).

    Landmarks are the small compact clusters within ``max_range`` metres (box at most
    ``max_extent`` m long and wide, ``min_points`` points or more: poles, trunks, signs, people),
    whose centres move little as the car passes them, unlike a wall's or a parked car's. Each scan
    predicts its pose from the last two (constant velocity), matches its landmarks to the last
    scan's by nearest centre within shrinking radii (``radii``, metres; wider until the motion is
    known), drops the pairs farther apart than 2.5 times their median (moving objects) and fits
    the rigid motion that aligns the rest (:func:`rigid_fit_2d`). With fewer than 3 pairs, or a
    correction beyond ``max_step`` metres or ``max_turn`` degrees, the prediction stands.
    Measured against raw drive 0001's oxts: docs/results/odometry.md.
    """

    def __init__(self, max_extent: float = 2.0, min_points: int = 8, max_range: float = 40.0,
                 radii: tuple[float, ...] = (2.0, 1.0, 0.5, 0.3), first_radii: tuple[float, ...] = (4.0, 2.0, 1.0, 0.5, 0.3),
                 max_step: float = 5.0, max_turn: float = 10.0):
        self.max_extent, self.min_points, self.max_range = max_extent, min_points, max_range
        self.radii, self.first_radii, self.max_step, self.max_turn = radii, first_radii, max_step, max_turn
        self.poses: list[np.ndarray] = []      # (3, 3) world <- Velodyne, in the plane
        self._last: np.ndarray | None = None   # the last scan's landmarks, world x y

    def landmarks(self, segs) -> np.ndarray:
        """(L, 2) the Velodyne x y of a scan's landmark clusters (see the class docstring)."""
        boxes = segs.fitted_boxes if getattr(segs, "fitted_boxes", None) is not None else segs.boxes
        b = np.asarray(boxes, np.float64).reshape(-1, 7)
        c = np.asarray(segs.centroids, np.float64).reshape(-1, 3)[:, :2]
        ok = ((np.maximum(b[:, 3], b[:, 4]) <= self.max_extent) & (np.asarray(segs.n_points) >= self.min_points)
              & (np.hypot(c[:, 0], c[:, 1]) <= self.max_range))
        return c[ok]

    def __call__(self, segs) -> np.ndarray:
        """(4, 4) the pose (Velodyne -> world) of this scan, from its segments (in time order)."""
        L = self.landmarks(segs)
        if not self.poses:
            T = np.eye(3)
        else:
            last = self.poses[-1]
            T = last @ np.linalg.inv(self.poses[-2]) @ last if len(self.poses) > 1 else last.copy()
            predicted = T.copy()
            if len(L) >= 3 and len(self._last) >= 3:
                from scipy.spatial import cKDTree

                tree = cKDTree(self._last)
                for r in (self.radii if len(self.poses) > 1 else self.first_radii):
                    W = L @ T[:2, :2].T + T[:2, 2]
                    d, j = tree.query(W, distance_upper_bound=r)
                    m = np.isfinite(d)
                    if m.sum() < 3:
                        continue
                    keep = d[m] <= max(2.5 * float(np.median(d[m])), 0.05)
                    if keep.sum() < 3:
                        continue
                    T = rigid_fit_2d(W[m][keep], self._last[j[m][keep]]) @ T
                D = np.linalg.inv(predicted) @ T
                if (np.hypot(D[0, 2], D[1, 2]) > self.max_step
                        or abs(np.degrees(np.arctan2(D[1, 0], D[0, 0]))) > self.max_turn):
                    T = predicted
        self.poses.append(T)
        self._last = L @ T[:2, :2].T + T[:2, 2]
        pose = np.eye(4)
        pose[:2, :2], pose[:2, 3] = T[:2, :2], T[:2, 2]
        return pose


def ego_source(mode: str, ds) -> tuple[str, Callable[[int], np.ndarray] | None]:
    """(kind, the oxts poses or None) of ``--odometry MODE`` (:data:`ODOMETRY`) on a dataset: ``auto``
    is ``oxts`` where the dataset has them, else ``clusters``; the others are themselves
    (``none``: the sensor frame)."""
    if mode not in ODOMETRY:
        raise ConfigError(f"--odometry must be one of {', '.join(ODOMETRY)}, not {mode!r}")
    oxts = oxts_poses(ds) if mode in ("auto", "oxts") else None
    if mode == "oxts" and oxts is None:
        raise ConfigError(f"--odometry oxts: {getattr(ds, 'root', ds)} has no oxts poses")
    return ("oxts" if oxts is not None else "clusters" if mode == "auto" else mode), oxts


class EgoMotion:
    """The poses of one sequence's scans, by ``--odometry MODE`` (:func:`ego_source`): the dataset's
    oxts, :class:`ClusterOdometry`, :class:`KissOdometry` or none (the sensor frame); ``kind`` says
    which. Call it once per scan, in
    time order, with the scan's index, its segments and a function that reads its points (only
    KISS-ICP reads them)."""

    def __init__(self, mode: str, ds):
        self.kind, self._oxts = ego_source(mode, ds)
        self._estimate = (KissOdometry() if self.kind == "kiss-icp" else
                          ClusterOdometry() if self.kind == "clusters" else None)

    def __call__(self, i: int, segs, points: Callable[[], np.ndarray]) -> np.ndarray | None:
        if self._oxts is not None:
            return self._oxts(i)
        if self.kind == "kiss-icp":
            return self._estimate(points())
        if self.kind == "clusters":
            return self._estimate(segs)
        return None


def world_xy(pose: np.ndarray | None, xyz: np.ndarray) -> np.ndarray:
    """(K, 3) Velodyne points -> (K, 2) tracking-frame x y (the points' own x y without a pose)."""
    xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
    if pose is None:
        return xyz[:, :2].copy()
    return (xyz @ pose[:3, :3].T + pose[:3, 3])[:, :2]
