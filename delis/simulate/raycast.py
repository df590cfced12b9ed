"""Cast every beam of a spinning LiDAR into a :class:`Scene` and keep the first hit.

Rays are laid out as a (B beams, C columns) grid, flattened beam-major (ray ``b * C + c``),
which is also the order of the returned points (ring by ring, as KITTI stores them).

Each object is tested only against the rays that can reach it: its BEV bounding circle gives
the columns (an azimuth interval) and its z range the beams (an elevation interval), so one
object costs a few thousand ray tests, not the whole scan's. Occlusion is the ray casting
itself: a ray's point is its first hit over the ground and all objects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import SensorConfig
from .labels_sem import BUILDING
from .scene import Scene
from .shapes import intersect, intersect_box


@dataclass
class CastResult:
    """What one scan saw.

    points: (N, 4) float32 x y z reflectance (Velodyne frame) of the returned rays;
    sem: (N,) uint16 SemanticKITTI class; obj: (N,) int32 index into ``scene.objects`` of the
    object hit (-1 for the ground); ray: (N,) int64 flat ray index of each point;
    n_alone: (M,) int64 rays that would hit object m were it alone in the scene;
    n_first: (M,) int64 rays whose first hit is object m (before any dropout);
    n_points: (M,) int64 points returned from object m.
    """

    points: np.ndarray
    sem: np.ndarray
    obj: np.ndarray
    ray: np.ndarray
    n_alone: np.ndarray
    n_first: np.ndarray
    n_points: np.ndarray


#: The recording car under the sensor, Velodyne frame ``(x0, x1, y0, y1, z0, z1)``: roof, bonnet, boot.
EGO_BOXES = ((-0.9, 0.4, -0.7, 0.7, -1.5, -0.45), (0.4, 2.3, -0.85, 0.85, -1.5, -0.85),
             (-2.5, -0.9, -0.85, 0.85, -1.5, -0.8))


def ray_directions(sensor: SensorConfig) -> np.ndarray:
    """(B, C, 3) float64 unit directions of every beam and column."""
    el = sensor.elevations()[:, None]
    az = sensor.azimuths()[None, :]
    return np.stack(np.broadcast_arrays(np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)), axis=-1)


def _rays_for(bounds, elev: np.ndarray, n_columns: int) -> np.ndarray:
    """Flat indices of the rays that can reach a bounding cylinder ``(cx, cy, r, zmin, zmax)``."""
    cx, cy, r, z0, z1 = bounds
    d = math.hypot(cx, cy)
    step = 2 * math.pi / n_columns
    if d <= r + 1e-3:
        cols = np.arange(n_columns)
        dmin, dmax = 1e-3, d + r
    else:
        phi = math.atan2(cy, cx)
        half = math.asin(r / d)
        j0 = math.ceil((phi - half + math.pi) / step - 0.5)
        j1 = math.floor((phi + half + math.pi) / step - 0.5)
        cols = np.arange(j0, j1 + 1) % n_columns
        dmin, dmax = d - r, d + r
    hi = math.atan2(z1, dmin if z1 > 0 else dmax)
    lo = math.atan2(z0, dmin if z0 < 0 else dmax)
    beams = np.flatnonzero((elev >= lo - 1e-9) & (elev <= hi + 1e-9))
    if cols.size == 0 or beams.size == 0:
        return np.zeros(0, dtype=np.int64)
    return (beams[:, None] * n_columns + cols[None, :]).ravel()


def _first_hit(o, d: np.ndarray):
    """First hit of rays ``d`` (R, 3) over one object's primitives: (t (R,), cos (R,), primitive (R,))."""
    t_o = np.full(len(d), np.inf)
    cos_o = np.zeros(len(d))
    k_o = np.full(len(d), -1, dtype=np.int32)
    for k, p in enumerate(o.prims):
        t, c = intersect(p, d)
        better = t < t_o
        t_o = np.where(better, t, t_o)
        cos_o = np.where(better, c, cos_o)
        k_o = np.where(better, k, k_o)
    return t_o, cos_o, k_o


def _take(o, m, rays, t, cos, prim, t_best, cos_best, obj_best, sem_best, refl_best, glass_best) -> None:
    """Object ``o`` (index m) is now the first hit of ``rays``: write its hits into the ``*_best`` arrays."""
    t_best[rays] = t
    cos_best[rays] = cos
    obj_best[rays] = m
    sem_best[rays] = np.array([p.sem for p in o.prims], dtype=np.int32)[prim]
    refl_best[rays] = np.array([p.refl for p in o.prims])[prim]
    glass_best[rays] = np.array([p.glass for p in o.prims], dtype=bool)[prim]


def _cast_behind(scene, D, rays, obj_best, obj_rays, ground, max_range, t_best, cos_best, sem_best, refl_best,
                 glass_best) -> None:
    """Recast ``rays`` (flat indices whose first hit is a vehicle's window) past that vehicle:
    their first hit over the ground and every other object, written into the ``*_best``
    arrays and ``obj_best`` in place (``n_first``, counted before, keeps the window's object)."""
    obj_glass = obj_best.copy()
    obj_best[rays] = -1
    t_g, c_g, s_g, r_g = ground
    t_best[rays] = np.where(t_g[rays] <= max_range, t_g[rays], np.inf)
    cos_best[rays], sem_best[rays], refl_best[rays] = c_g[rays], s_g[rays], r_g[rays]
    glass_best[rays] = False
    pending = np.zeros(len(D), dtype=bool)
    pending[rays] = True
    for m, o in enumerate(scene.objects):
        idx = obj_rays[m]
        if idx.size == 0:
            continue
        idx = idx[pending[idx] & (obj_glass[idx] != m)]
        if idx.size == 0:
            continue
        t_o, cos_o, k_o = _first_hit(o, D[idx])
        win = t_o < t_best[idx]
        if not win.any():
            continue
        _take(o, m, idx[win], t_o[win], cos_o[win], k_o[win], t_best, cos_best, obj_best, sem_best, refl_best,
              glass_best)


def cast(scene: Scene, sensor: SensorConfig, rng: np.random.Generator) -> CastResult:
    """Cast the sensor's rays into the scene; dropout, noise and reflectance drawn from rng."""
    D = ray_directions(sensor).reshape(-1, 3)
    elev = sensor.elevations()
    n = len(D)
    ground = scene.ground.intersect(D)
    t_best, cos_best, sem_best, refl_best = (a.copy() for a in ground)
    t_best = np.where(t_best <= sensor.max_range, t_best, np.inf)
    if sensor.ego_vehicle:  # rays that hit the car itself return nothing
        for x0, x1, y0, y1, z0, z1 in EGO_BOXES:
            t, _ = intersect_box(D, (0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (z0 + z1),
                                     0.5 * (x1 - x0), 0.5 * (y1 - y0), 0.5 * (z1 - z0), 0.0))
            t_best = np.where(t < t_best, -1.0, t_best)
    obj_best = np.full(n, -1, dtype=np.int32)
    glass_best = np.zeros(n, dtype=bool)
    M = len(scene.objects)
    n_alone = np.zeros(M, dtype=np.int64)

    obj_rays = []
    for m, o in enumerate(scene.objects):
        idx = _rays_for(o.bounds(), elev, sensor.n_columns)
        obj_rays.append(idx)
        if idx.size == 0:
            continue
        t_o, cos_o, k_o = _first_hit(o, D[idx])
        n_alone[m] = int(np.count_nonzero(t_o <= sensor.max_range))
        win = (t_o < t_best[idx]) & (t_best[idx] >= 0)
        if not win.any():
            continue
        _take(o, m, idx[win], t_o[win], cos_o[win], k_o[win], t_best, cos_best, obj_best, sem_best, refl_best,
              glass_best)

    n_first = np.bincount(obj_best + 1, minlength=M + 1)[1:].astype(np.int64)

    # --- returns: dropout, noise, reflectance (one draw of each per ray, so the stream is fixed)
    u_drop, u_weak, u_glass = rng.random(n), rng.random(n), rng.random(n)
    noise = rng.standard_normal(n)
    rnoise = rng.standard_normal(n)
    hit = np.isfinite(t_best) & (t_best >= sensor.min_range)  # (-1 marks a ray the ego car swallowed)
    r = np.where(hit, t_best, 1.0)
    rho = np.clip(refl_best, 1e-3, 1.0)
    cosc = np.clip(cos_best, 1e-3, 1.0)
    # glass: returned by the pane itself, or, for building windows, by the room behind it
    # (two more draws per ray, after the others, so the streams above are unchanged)
    u_room, u_depth = rng.random(n), rng.random(n)
    from_glass = u_glass < sensor.glass_return
    if sensor.glass_through:  # through a vehicle's windows: the ray goes on to what lies behind
        through = glass_best & ~from_glass & (sem_best != BUILDING) & hit
        if through.any():
            _cast_behind(scene, D, np.flatnonzero(through), obj_best, obj_rays, ground, sensor.max_range,
                         t_best, cos_best, sem_best, refl_best, glass_best)
            from_glass &= ~through  # a second pane does not return the ray either
            hit = np.isfinite(t_best) & (t_best >= sensor.min_range)
            r = np.where(hit, t_best, 1.0)
            rho = np.clip(refl_best, 1e-3, 1.0)
            cosc = np.clip(cos_best, 1e-3, 1.0)
    room = glass_best & ~from_glass & (sem_best == BUILDING) & hit & (u_room < sensor.window_interior_return)
    d0, d1 = sensor.window_interior_depth
    r = np.where(room, r + d0 + (d1 - d0) * u_depth, r)
    hit &= r <= sensor.max_range
    q = np.log(rho * cosc / (r * r)) - math.log(sensor.weak_return_threshold)
    p_keep = 1.0 / (1.0 + np.exp(-q / sensor.weak_return_width))
    keep = hit & (u_drop >= sensor.drop_random) & (u_weak < p_keep)
    keep &= ~glass_best | from_glass | room
    sel = np.flatnonzero(keep)
    rr = r[sel] + sensor.range_noise * noise[sel]
    xyz = D[sel] * rr[:, None]
    refl = rho[sel] * (0.8 + 0.2 * cosc[sel]) * np.exp(sensor.reflectance_noise * rnoise[sel])
    refl = np.clip(np.round(refl, 2), 0.0, 1.0)
    points = np.column_stack([xyz, refl]).astype(np.float32)
    obj = obj_best[sel]
    n_points = np.bincount(obj + 1, minlength=M + 1)[1:].astype(np.int64)
    return CastResult(points, sem_best[sel].astype(np.uint16), obj, sel.astype(np.int64), n_alone, n_first, n_points)
