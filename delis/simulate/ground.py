"""The ground of a street: a sloped road, raised sidewalks behind kerbs, and terrain beyond.

The street runs along its own axis ``u`` (the road frame is the Velodyne frame turned by
``yaw`` about z), ``v`` across it (to the left). The road surface is the height field
``H(u, v) = -mount_height + slope*u + curvature*u^2 + cross*v`` (so the road under the sensor
is at ``z = -mount_height``); the sidewalks are ``kerb`` higher, from the road edges out to
``sidewalk`` metres; beyond them lies terrain (or other ground) at the sidewalk height plus
gentle bumps. The kerbs are vertical faces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .labels_sem import ROAD, SIDEWALK, TERRAIN


@dataclass(frozen=True)
class Ground:
    """A street's ground; see the module docstring. Lengths in metres, angles in radians."""

    yaw: float = 0.0
    mount_height: float = 1.73
    slope: float = 0.0
    curvature: float = 0.0
    cross: float = 0.0
    v_left: float = 5.0        # road edge on the left (> 0)
    v_right: float = -5.0      # road edge on the right (< 0)
    sidewalk_left: float = 3.0
    sidewalk_right: float = 3.0
    kerb: float = 0.15
    bump: float = 0.0          # amplitude of the terrain bumps
    bump_k: tuple[float, float, float] = (0.3, 0.4, 0.2)
    bump_phase: tuple[float, float, float] = (0.0, 0.0, 0.0)
    outer_left_sem: int = TERRAIN
    outer_right_sem: int = TERRAIN
    lane_width: float = 3.5
    refl_road: float = 0.22
    refl_marking: float = 0.7
    refl_sidewalk: float = 0.3
    refl_terrain: float = 0.4

    # --- frames ------------------------------------------------------------------------------
    def to_road(self, x, y):
        """Velodyne (x, y) -> road (u, v)."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return c * x + s * y, -s * x + c * y

    def to_velo(self, u, v):
        """Road (u, v) -> Velodyne (x, y)."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return c * u - s * v, s * u + c * v

    # --- heights -----------------------------------------------------------------------------
    def road_height(self, u, v):
        return -self.mount_height + self.slope * u + self.curvature * u * u + self.cross * v

    def _bump(self, u, v):
        k1, k2, k3 = self.bump_k
        p1, p2, p3 = self.bump_phase
        return self.bump * (np.sin(k1 * u + p1) * np.cos(k2 * v + p2) + 0.5 * np.sin(k3 * (u + v) + p3))

    def _outer_ramp(self, v):
        edge_l = self.v_left + self.sidewalk_left
        edge_r = self.v_right - self.sidewalk_right
        return np.clip(np.maximum(v - edge_l, edge_r - v) / 3.0, 0.0, 1.0)

    def height(self, u, v):
        """Height of the ground surface at road coordinates (u, v) (arrays), metres."""
        u = np.asarray(u, float)
        v = np.asarray(v, float)
        h = self.road_height(u, v)
        off_road = (v > self.v_left) | (v < self.v_right)
        return h + np.where(off_road, self.kerb + self._bump(u, v) * self._outer_ramp(v), 0.0)

    def height_at(self, x, y) -> float:
        """Ground height under a Velodyne (x, y) point, metres."""
        u, v = self.to_road(x, y)
        return float(self.height(u, v))

    def region_sem(self, v):
        """SemanticKITTI class of the ground at cross-position v (arrays)."""
        v = np.asarray(v, float)
        sem = np.full(v.shape, ROAD, dtype=np.int32)
        sem = np.where((v > self.v_left) & (v <= self.v_left + self.sidewalk_left), SIDEWALK, sem)
        sem = np.where((v < self.v_right) & (v >= self.v_right - self.sidewalk_right), SIDEWALK, sem)
        sem = np.where(v > self.v_left + self.sidewalk_left, self.outer_left_sem, sem)
        sem = np.where(v < self.v_right - self.sidewalk_right, self.outer_right_sem, sem)
        return sem

    # --- rays --------------------------------------------------------------------------------
    def intersect(self, d: np.ndarray):
        """First hit of rays from the sensor with the ground.

        d: (n, 3) float64 unit directions. Returns ``t (n,)`` (inf on a miss), ``cos (n,)``
        incidence cosine, ``sem (n,)`` int32 class, ``refl (n,)`` reflectivity.
        """
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        du = c * d[:, 0] + s * d[:, 1]
        dv = -s * d[:, 0] + c * d[:, 1]
        dz = d[:, 2]
        n = len(d)
        best_t = np.full(n, np.inf)
        best_cos = np.zeros(n)
        edge_l = self.v_left + self.sidewalk_left
        edge_r = self.v_right - self.sidewalk_right

        def solve(offset: float, bumps: bool):
            # Newton on f(t) = t dz - h(t du, t dv), from the flat-ground guess
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(dz < -1e-4, (-self.mount_height + offset) / dz, 150.0)
            t = np.clip(t, 0.0, 400.0)
            for _ in range(8):
                u, v = t * du, t * dv
                h = self.road_height(u, v) + offset
                hu = self.slope + 2 * self.curvature * u
                hv = np.full(n, self.cross)
                if bumps and self.bump:
                    k1, k2, k3 = self.bump_k
                    p1, p2, p3 = self.bump_phase
                    ramp = self._outer_ramp(v)
                    h = h + self._bump(u, v) * ramp
                    hu = hu + ramp * self.bump * (k1 * np.cos(k1 * u + p1) * np.cos(k2 * v + p2)
                                                  + 0.5 * k3 * np.cos(k3 * (u + v) + p3))
                    hv = hv + ramp * self.bump * (-k2 * np.sin(k1 * u + p1) * np.sin(k2 * v + p2)
                                                  + 0.5 * k3 * np.cos(k3 * (u + v) + p3))
                f = t * dz - h
                fp = dz - hu * du - hv * dv
                with np.errstate(divide="ignore", invalid="ignore"):
                    step = np.where(np.abs(fp) > 1e-9, f / fp, 0.0)
                t = np.clip(t - step, 0.0, 400.0)
            u, v = t * du, t * dv
            resid = np.abs(f)
            ok = (resid < 1e-3) & (t > 0) & (t < 400.0)
            # incidence: normal (-hu, -hv, 1) in the road frame
            nn = np.sqrt(hu * hu + hv * hv + 1.0)
            cosv = np.abs(-hu * du - hv * dv + dz) / nn
            return t, v, u, ok, cosv

        t, v, u, ok, cosv = solve(0.0, False)
        road = ok & (v >= self.v_right) & (v <= self.v_left)
        best_t = np.where(road, t, best_t)
        best_cos = np.where(road, cosv, best_cos)

        t, v, u, ok, cosv = solve(self.kerb, False)
        walk = ok & (((v > self.v_left) & (v <= edge_l)) | ((v < self.v_right) & (v >= edge_r))) & (t < best_t)
        best_t = np.where(walk, t, best_t)
        best_cos = np.where(walk, cosv, best_cos)

        if self.bump:
            t, v, u, ok, cosv = solve(self.kerb, True)
        outer = ok & ((v > edge_l) | (v < edge_r)) & (t < best_t)
        best_t = np.where(outer, t, best_t)
        best_cos = np.where(outer, cosv, best_cos)

        # kerb faces: the vertical planes v = v_left and v = v_right between road and walk height
        with np.errstate(divide="ignore", invalid="ignore"):
            for edge, sign in ((self.v_left, 1.0), (self.v_right, -1.0)):
                tk = edge / dv
                kz = tk * dz
                h0 = self.road_height(tk * du, edge)
                kerb = (sign * dv > 1e-9) & (tk > 0) & (kz >= h0) & (kz <= h0 + self.kerb) & (tk < best_t)
                best_t = np.where(kerb, tk, best_t)
                best_cos = np.where(kerb, np.abs(dv), best_cos)

        hit_u, hit_v = best_t * du, best_t * dv
        fin = np.isfinite(best_t)
        hit_u = np.where(fin, hit_u, 0.0)
        hit_v = np.where(fin, hit_v, 0.0)
        sem = self.region_sem(hit_v)
        refl = np.select([sem == ROAD, sem == SIDEWALK, sem == TERRAIN], [self.refl_road, self.refl_sidewalk,
                         self.refl_terrain], 0.3)
        # lane markings: dashed lane lines every lane_width from the ego lane, solid edge lines
        on_road = sem == ROAD
        rel = (hit_v - self.lane_width / 2) / self.lane_width
        near_line = np.abs(rel - np.round(rel)) * self.lane_width < 0.075
        dashed = (np.mod(hit_u, 9.0) < 3.0)
        edge_line = (np.abs(hit_v - (self.v_left - 0.3)) < 0.075) | (np.abs(hit_v - (self.v_right + 0.3)) < 0.075)
        inner = (hit_v < self.v_left - 0.8) & (hit_v > self.v_right + 0.8)
        marking = on_road & ((near_line & dashed & inner) | edge_line)
        refl = np.where(marking, self.refl_marking, refl)
        sem = np.where(fin, sem, 0)
        return best_t, best_cos, sem.astype(np.int32), refl
