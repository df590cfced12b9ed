"""Analytic shapes and their ray intersections, vectorised over rays.

Every ray starts at the sensor (the origin of the Velodyne frame) and has a unit direction.
Each ``intersect_*`` function takes ``d: (n, 3)`` float64 unit directions and returns
``(t, cos)``: ``t (n,)`` the distance to the first hit in front of the sensor (``inf`` on a
miss) and ``cos (n,)`` the cosine of the incidence angle there (``|n . d|``, for the
reflectance and weak-return model).

Shapes (all in the Velodyne frame, metres, radians):

- ``box``: ``(cx, cy, cz, hx, hy, hz, yaw)`` an oriented box: centre, half-sizes along its
  own axes, yaw about +z.
- ``cyl``: ``(cx, cy, z0, z1, r)`` a vertical cylinder with a top cap.
- ``ell``: ``(cx, cy, cz, ax, ay, az, yaw)`` an ellipsoid with semi-axes along its own axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_INF = np.inf


@dataclass(frozen=True)
class Prim:
    """One shape of an object: ``kind`` in {"box", "cyl", "ell"}, its ``params`` (see the module
    docstring), the SemanticKITTI class id ``sem`` of its points, its reflectivity ``refl``
    in [0, 1], and ``glass`` (a ray that hits it usually returns nothing)."""

    kind: str
    params: tuple[float, ...]
    sem: int
    refl: float
    glass: bool = False

    def bounds(self) -> tuple[float, float, float, float, float]:
        """BEV bounding circle and z range: ``(cx, cy, radius, zmin, zmax)``."""
        p = self.params
        if self.kind == "box":
            return p[0], p[1], float(np.hypot(p[3], p[4])), p[2] - p[5], p[2] + p[5]
        if self.kind == "cyl":
            return p[0], p[1], p[4], p[2], p[3]
        if self.kind == "ell":
            return p[0], p[1], max(p[3], p[4]), p[2] - p[5], p[2] + p[5]
        raise ValueError(f"unknown shape {self.kind!r}")


def _rotate(d: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """x, y components of d rotated by -yaw (into a shape's own frame)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]


def intersect_box(d: np.ndarray, p) -> tuple[np.ndarray, np.ndarray]:
    cx, cy, cz, hx, hy, hz, yaw = p
    c, s = np.cos(yaw), np.sin(yaw)
    ox, oy, oz = -(c * cx + s * cy), -(-s * cx + c * cy), -cz  # the origin in the box frame
    dx, dy = _rotate(d, yaw)
    dz = d[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_near = np.full(len(d), -_INF)
        t_far = np.full(len(d), _INF)
        axis = np.zeros(len(d), dtype=np.int8)
        cosv = np.zeros(len(d))
        for k, (o, dd, h) in enumerate(((ox, dx, hx), (oy, dy, hy), (oz, dz, hz))):
            inv = 1.0 / dd
            t1 = (-h - o) * inv
            t2 = (h - o) * inv
            lo = np.fmin(t1, t2)
            hi = np.fmax(t1, t2)
            # a ray parallel to the slab: inside it (lo = -inf, hi = inf) or outside (nan -> miss)
            par = dd == 0
            if par.any():
                inside = np.abs(o) <= h
                lo = np.where(par, -_INF if inside else _INF, lo)
                hi = np.where(par, _INF if inside else -_INF, hi)
            upd = lo > t_near
            t_near = np.where(upd, lo, t_near)
            cosv = np.where(upd, np.abs(dd), cosv)
            axis = np.where(upd, k, axis)
            t_far = np.minimum(t_far, hi)
    hit = (t_near <= t_far) & (t_near > 0)
    return np.where(hit, t_near, _INF), cosv


def intersect_cyl(d: np.ndarray, p) -> tuple[np.ndarray, np.ndarray]:
    cx, cy, z0, z1, r = p
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    a = dx * dx + dy * dy
    b = -2.0 * (cx * dx + cy * dy)
    c = cx * cx + cy * cy - r * r
    disc = b * b - 4 * a * c
    t = np.full(len(d), _INF)
    cosv = np.zeros(len(d))
    ok = (disc >= 0) & (a > 1e-12)
    if ok.any():
        with np.errstate(invalid="ignore", divide="ignore"):
            ts = (-b - np.sqrt(np.where(ok, disc, 0))) / (2 * np.where(ok, a, 1))
        z = ts * dz
        side = ok & (ts > 0) & (z >= z0) & (z <= z1)
        t = np.where(side, ts, t)
        hx, hy = ts * dx - cx, ts * dy - cy
        cosv = np.where(side, np.abs(hx * dx + hy * dy) / r, cosv)
    if z1 < 0:  # a top cap below the sensor can be seen from above
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = z1 / dz
        cap = (dz < 0) & (tc > 0) & ((tc * dx - cx) ** 2 + (tc * dy - cy) ** 2 <= r * r) & (tc < t)
        t = np.where(cap, tc, t)
        cosv = np.where(cap, np.abs(dz), cosv)
    return t, cosv


def intersect_ell(d: np.ndarray, p) -> tuple[np.ndarray, np.ndarray]:
    cx, cy, cz, ax, ay, az, yaw = p
    c, s = np.cos(yaw), np.sin(yaw)
    ox, oy, oz = -(c * cx + s * cy) / ax, -(-s * cx + c * cy) / ay, -cz / az
    dx, dy = _rotate(d, yaw)
    ux, uy, uz = dx / ax, dy / ay, d[:, 2] / az
    A = ux * ux + uy * uy + uz * uz
    B = 2 * (ox * ux + oy * uy + oz * uz)
    C = ox * ox + oy * oy + oz * oz - 1.0
    disc = B * B - 4 * A * C
    ok = disc >= 0
    t = np.full(len(d), _INF)
    cosv = np.zeros(len(d))
    if ok.any():
        ts = (-B - np.sqrt(np.where(ok, disc, 0))) / (2 * A)
        hit = ok & (ts > 0)
        # normal: gradient of the implicit function at the hit, in the shape frame
        nx = (ox + ts * ux) / ax
        ny = (oy + ts * uy) / ay
        nz = (oz + ts * uz) / az
        nn = np.sqrt(nx * nx + ny * ny + nz * nz) + 1e-12
        t = np.where(hit, ts, t)
        cosv = np.where(hit, np.abs(nx * dx + ny * dy + nz * d[:, 2]) / nn, cosv)
    return t, cosv


INTERSECT = {"box": intersect_box, "cyl": intersect_cyl, "ell": intersect_ell}


def intersect(prim: Prim, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(t, cos)`` of rays ``d: (n, 3)`` against one primitive."""
    return INTERSECT[prim.kind](d, prim.params)


def box_prim(cx, cy, z0, z1, l, w, yaw, sem, refl, glass=False) -> Prim:
    """An oriented box from its BEV centre, bottom/top z, length (along yaw) and width."""
    return Prim("box", (float(cx), float(cy), 0.5 * (z0 + z1), l / 2, w / 2, 0.5 * (z1 - z0), float(yaw)),
                sem, float(refl), glass)
