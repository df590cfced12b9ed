"""Range crop: which points are kept, by distance, height and (optionally) the camera's view."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import CalibError
from .calib import KITTI_IMAGE_SIZE, Calib
from .geometry import float32_rows


@dataclass(frozen=True)
class CropConfig:
    """Range crop options.

    min_range, max_range: kept points lie this far from the sensor in BEV, metres.
        min_range drops the ego vehicle's own returns.
    min_z, max_z: kept height band, metres in the Velodyne frame (the sensor is at 0, the road near -1.73).
    camera_fov: keep only points that project into the camera image (P2); needs a calib.
    image_size: (width, height) of the image for the camera crop.
    """

    min_range: float = 2.5
    max_range: float = 60.0
    min_z: float = -3.0
    max_z: float = 1.5
    camera_fov: bool = False
    image_size: tuple[int, int] = KITTI_IMAGE_SIZE


def crop_mask(points: np.ndarray, cfg: CropConfig = CropConfig(), calib: Calib | None = None,
              path: str | None = None) -> np.ndarray:
    """(N, >=3) points -> (N,) bool, True where the point is kept."""
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    r2 = x * x + y * y
    keep = (r2 >= cfg.min_range ** 2) & (r2 <= cfg.max_range ** 2) & (z >= cfg.min_z) & (z <= cfg.max_z)
    if cfg.camera_fov:
        if calib is None:
            raise CalibError("the camera field-of-view crop needs a calib, and this scan has none", path)
        idx = np.flatnonzero(keep)
        uv, depth = calib.cam_to_image(calib.velo_to_cam(points[idx, :3]))
        W, H = cfg.image_size
        inside = (depth > 0.1) & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
        keep[idx[~inside]] = False
    return keep


def crop_points(points: np.ndarray, drop: np.ndarray, cfg: CropConfig = CropConfig(), calib: Calib | None = None,
                path: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The points :func:`crop_mask` keeps, less those where ``drop`` (N,) bool is True: their
    indices (M,) int64 and their x y z (M, 3) float64, the segmenter's input. One compiled pass
    for float32 points without the camera crop (``delis._native.crop_rows``, numpy's comparisons);
    :func:`crop_points_numpy` is its definition."""
    p = np.asarray(points)
    if float32_rows(p) and not cfg.camera_fov:
        from ._native import crop_rows

        kept, xyz = np.empty(len(p), np.int64), np.empty((len(p), 3))
        m = crop_rows(p, np.ascontiguousarray(drop, dtype=bool).view(np.uint8), float(cfg.min_range ** 2),
                      float(cfg.max_range ** 2), float(cfg.min_z), float(cfg.max_z), kept, xyz)
        return kept[:m], xyz[:m]
    return crop_points_numpy(p, drop, cfg, calib, path)


def crop_points_numpy(points: np.ndarray, drop: np.ndarray, cfg: CropConfig = CropConfig(),
                      calib: Calib | None = None, path: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`crop_points` in numpy."""
    kept = np.flatnonzero(~np.asarray(drop, bool) & crop_mask(points, cfg, calib, path))
    # take: 10x faster than points[kept]
    return kept, np.ascontiguousarray(np.take(np.asarray(points), kept, axis=0)[:, :3], dtype=np.float64)
