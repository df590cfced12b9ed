"""Street scenes: a :class:`Ground` and a list of :class:`SimObject` made of analytic shapes.

Object builders (``car``, ``van``, ``truck``, ``trailer``, ``pedestrian``, ``cyclist``,
``pole``, ``sign``, ``tree``, ``bush``, ``fence``, ``building``) make the shapes in the
object's own frame (x along its heading, z = 0 on the ground) and :func:`place` moves them
into the Velodyne frame. :func:`generate_scene` draws a random street from a seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import labels_sem as S
from ..evaluate.iou import bev_gap_pairs
from .config import SceneConfig
from .ground import Ground
from .shapes import Prim, box_prim


@dataclass
class SimObject:
    """One object: its shapes (Velodyne frame), and for labelled objects the KITTI ``type`` and
    the annotation box ``(x, y, z, l, w, h, yaw)`` (centre, Velodyne frame, as delis.geometry)."""

    prims: list[Prim]
    type: str | None = None
    box: np.ndarray | None = None
    name: str = ""

    def bounds(self) -> tuple[float, float, float, float, float]:
        """BEV bounding circle and z range of all shapes: ``(cx, cy, radius, zmin, zmax)``."""
        b = np.array([p.bounds() for p in self.prims])
        lo = (b[:, :2] - b[:, 2:3]).min(0)
        hi = (b[:, :2] + b[:, 2:3]).max(0)
        c = 0.5 * (lo + hi)
        r = float(np.max(np.hypot(b[:, 0] - c[0], b[:, 1] - c[1]) + b[:, 2]))
        return float(c[0]), float(c[1]), r, float(b[:, 3].min()), float(b[:, 4].max())


@dataclass
class Scene:
    ground: Ground
    objects: list[SimObject] = field(default_factory=list)


# --- moving shapes into place ------------------------------------------------------------------

def place(prims: list[Prim], x: float, y: float, z: float, yaw: float) -> list[Prim]:
    """Shapes built in an object frame -> the Velodyne frame (turned by yaw, moved to x, y, z)."""
    c, s = math.cos(yaw), math.sin(yaw)
    out = []
    for p in prims:
        q = list(p.params)
        q[0], q[1] = x + c * p.params[0] - s * p.params[1], y + s * p.params[0] + c * p.params[1]
        if p.kind == "cyl":
            q[2] += z
            q[3] += z
        else:
            q[2] += z
            q[6] += yaw
        out.append(Prim(p.kind, tuple(float(v) for v in q), p.sem, p.refl, p.glass))
    return out


def _wheels(rng, l, w, r, sem, xs=None):
    xs = xs if xs is not None else (l / 2 - r - 0.35, -(l / 2 - r - 0.35))
    out = []
    for xw in xs:
        for yw in (w / 2 - 0.12, -(w / 2 - 0.12)):
            out.append(Prim("ell", (xw, yw, r, r, 0.1, r, 0.0), sem, 0.08))
    return out


_PAINT = np.array([0.04, 0.12, 0.25, 0.4, 0.6, 0.75])
_PAINT_P = np.array([0.2, 0.2, 0.2, 0.15, 0.15, 0.1])


def _paint(rng) -> float:
    return float(rng.choice(_PAINT, p=_PAINT_P) * rng.uniform(0.85, 1.15))


def car(rng) -> tuple[list[Prim], tuple[float, float, float]]:
    """A car: wheels, a lower body, a glass cabin with a roof; returns (shapes, (l, w, h))."""
    style = rng.choice(["sedan", "hatch", "suv"], p=[0.5, 0.3, 0.2])
    l = {"sedan": rng.uniform(4.2, 4.9), "hatch": rng.uniform(3.6, 4.2), "suv": rng.uniform(4.3, 4.9)}[style]
    w = rng.uniform(1.62, 1.85) if style != "suv" else rng.uniform(1.8, 1.95)
    h = {"sedan": rng.uniform(1.38, 1.5), "hatch": rng.uniform(1.42, 1.55), "suv": rng.uniform(1.6, 1.8)}[style]
    paint = _paint(rng)
    belt = h * rng.uniform(0.52, 0.6)
    prims = _wheels(rng, l, w, 0.31, S.CAR)
    prims.append(box_prim(0, 0, 0.28, belt, l, w, 0, S.CAR, paint))
    # cabin: length and position by style; glass all round under a roof
    lc = l * {"sedan": rng.uniform(0.45, 0.52), "hatch": rng.uniform(0.55, 0.62), "suv": rng.uniform(0.62, 0.7)}[style]
    xc = -l / 2 + lc / 2 + l * {"sedan": 0.22, "hatch": 0.08, "suv": 0.05}[style]
    roof = 0.07
    prims.append(box_prim(xc, 0, belt, h - roof, lc, w - 0.12, 0, S.CAR, paint, glass=True))
    prims.append(box_prim(xc, 0, h - roof, h, lc * 0.92, w - 0.16, 0, S.CAR, paint))
    # pillars between the windows
    for xp in (xc + lc / 2 - 0.05, xc - lc / 2 + 0.05):
        prims.append(box_prim(xp, 0, belt, h - roof, 0.1, w - 0.1, 0, S.CAR, paint))
    return prims, (l, w, h)


def van(rng):
    l, w, h = rng.uniform(4.6, 5.6), rng.uniform(1.85, 2.05), rng.uniform(1.9, 2.4)
    paint = _paint(rng)
    belt = h * 0.5
    prims = _wheels(rng, l, w, 0.33, S.OTHER_VEHICLE)
    prims.append(box_prim(0, 0, 0.3, belt, l, w, 0, S.OTHER_VEHICLE, paint))
    lg = 0.9  # front glass section
    prims.append(box_prim(l / 2 - lg / 2 - 0.3, 0, belt, h - 0.1, lg, w - 0.08, 0, S.OTHER_VEHICLE, paint, True))
    prims.append(box_prim(-0.3 - lg / 2, 0, belt, h, l - lg - 0.6, w, 0, S.OTHER_VEHICLE, paint))
    prims.append(box_prim(0, 0, h - 0.1, h, l - 0.6, w - 0.04, 0, S.OTHER_VEHICLE, paint))
    return prims, (l, w, h)


def truck(rng):
    l, w, h = rng.uniform(6.5, 10.0), rng.uniform(2.3, 2.5), rng.uniform(2.9, 3.6)
    cab_l = 2.0
    paint = _paint(rng)
    prims = _wheels(rng, l, w, 0.5, S.OTHER_VEHICLE, xs=(l / 2 - 1.0, -(l / 2 - 1.4), -(l / 2 - 2.6)))
    prims.append(box_prim(l / 2 - cab_l / 2, 0, 0.5, 1.7, cab_l, w, 0, S.OTHER_VEHICLE, paint))
    prims.append(box_prim(l / 2 - cab_l / 2 + 0.2, 0, 1.7, 2.5, cab_l - 0.4, w - 0.1, 0, S.OTHER_VEHICLE, paint, True))
    prims.append(box_prim(l / 2 - cab_l / 2 - 0.2, 0, 1.7, 2.7, 0.4, w, 0, S.OTHER_VEHICLE, paint))
    prims.append(box_prim(-cab_l / 2, 0, 1.0, h, l - cab_l - 0.1, w, 0, S.OTHER_VEHICLE, rng.uniform(0.2, 0.7)))
    prims.append(box_prim(-cab_l / 2, 0, 0.5, 1.0, l - cab_l - 0.1, w * 0.7, 0, S.OTHER_VEHICLE, 0.1))
    return prims, (l, w, h)


def trailer(rng):
    l, w, h = rng.uniform(2.5, 4.0), rng.uniform(1.5, 2.0), rng.uniform(1.0, 2.2)
    prims = [Prim("ell", (0, yw, 0.3, 0.3, 0.1, 0.3, 0.0), S.OTHER_VEHICLE, 0.08) for yw in (w / 2 - 0.1, -w / 2 + 0.1)]
    prims.append(box_prim(0, 0, 0.4, h, l - 0.6, w, 0, S.OTHER_VEHICLE, rng.uniform(0.2, 0.6)))
    prims.append(box_prim(l / 2 - 0.3, 0, 0.35, 0.45, 0.6, 0.1, 0, S.OTHER_VEHICLE, 0.3))  # drawbar
    return prims, (l, w, h)


def pedestrian(rng, child: bool = False, walking: bool = True, sem: int = S.PERSON):
    """Legs and arms (cylinders), torso (ellipsoid), head (sphere); returns (shapes, (l, w, h))."""
    h = rng.uniform(1.0, 1.35) if child else rng.normal(1.74, 0.08)
    k = h / 1.75
    cloth_top, cloth_legs = rng.uniform(0.08, 0.5), rng.uniform(0.05, 0.4)
    stride = rng.uniform(0.25, 0.55) * k if walking else rng.uniform(0.0, 0.08)
    leg_r, leg_h = 0.075 * k, 0.47 * h
    prims = [Prim("cyl", (sx * stride / 2, sy * 0.1 * k, 0.0, leg_h, leg_r), sem, cloth_legs)
             for sx, sy in ((1, 1), (-1, -1))]
    torso_z, torso_a = 0.66 * h, 0.16 * h
    sh = rng.uniform(0.2, 0.25) * h / 2 + 0.02
    prims.append(Prim("ell", (0.0, 0.0, torso_z, 0.13 * k, sh, torso_a, 0.0), sem, cloth_top))
    prims.append(Prim("ell", (0.02 * k, 0.0, h - 0.11 * k, 0.1 * k, 0.085 * k, 0.115 * k, 0.0), sem, 0.3))
    swing = stride * 0.6
    for sx, sy in ((-1, 1), (1, -1)):
        prims.append(Prim("cyl", (sx * swing / 2, sy * (sh + 0.04 * k), 0.43 * h, 0.8 * h, 0.04 * k), sem, cloth_top))
    if rng.random() < 0.15 and not child:  # a bag or backpack
        prims.append(box_prim(-0.17 * k, 0, 0.55 * h, 0.8 * h, 0.15, 0.3 * k, 0, sem, rng.uniform(0.1, 0.5)))
    l = max(stride + 2 * leg_r, 0.26 * k) + rng.uniform(0.25, 0.5)
    w = 2 * sh + 0.1 + rng.uniform(0.0, 0.15)
    return prims, (l, w, h)


def cyclist(rng):
    """A bicycle (disc wheels, frame) and its rider; returns (shapes, (l, w, h))."""
    r = rng.uniform(0.32, 0.36)
    prims = [Prim("ell", (xw, 0.0, r, r, 0.03, r, 0.0), S.BICYCLE, 0.25) for xw in (0.55, -0.55)]
    prims.append(box_prim(0.0, 0, r + 0.05, r + 0.45, 0.95, 0.06, 0, S.BICYCLE, rng.uniform(0.2, 0.6)))
    prims.append(box_prim(0.42, 0, r + 0.45, r + 0.7, 0.08, 0.5, 0, S.BICYCLE, 0.3))  # handlebar
    h = rng.uniform(1.6, 1.85)
    cloth = rng.uniform(0.08, 0.5)
    for sy in (1, -1):
        prims.append(Prim("cyl", (-0.05, sy * 0.12, r + 0.05, r + 0.6, 0.065), S.BICYCLIST, cloth))
    prims.append(Prim("ell", (-0.1, 0.0, h - 0.5, 0.22, 0.19, 0.3, 0.0), S.BICYCLIST, cloth))
    prims.append(Prim("ell", (0.08, 0.0, h - 0.12, 0.1, 0.09, 0.12, 0.0), S.BICYCLIST, 0.3))
    for sy in (1, -1):
        prims.append(box_prim(0.2, sy * 0.2, h - 0.65, h - 0.55, 0.45, 0.07, 0, S.BICYCLIST, cloth))
    return prims, (rng.uniform(1.7, 1.9), rng.uniform(0.55, 0.7), h)


def pole(rng, lamp: bool = True):
    hgt = rng.uniform(3.0, 8.0)
    r = rng.uniform(0.06, 0.15)
    prims = [Prim("cyl", (0.0, 0.0, 0.0, hgt, r), S.POLE, rng.uniform(0.25, 0.5))]
    if lamp and hgt > 5:
        prims.append(box_prim(0.9, 0, hgt - 0.15, hgt, 1.8, 0.15, 0, S.POLE, 0.3))
    return prims


def sign(rng):
    hgt = rng.uniform(2.0, 3.0)
    prims = [Prim("cyl", (0.0, 0.0, 0.0, hgt, 0.04), S.POLE, 0.35)]
    size = rng.uniform(0.5, 0.8)
    if rng.random() < 0.5:
        prims.append(box_prim(0, 0, hgt, hgt + size, 0.03, size, 0, S.TRAFFIC_SIGN, 0.95))
    else:
        prims.append(Prim("ell", (0.0, 0.0, hgt + size / 2, 0.02, size / 2, size / 2, 0.0), S.TRAFFIC_SIGN, 0.95))
    return prims


def tree(rng):
    th = rng.uniform(1.5, 3.5)
    tr = rng.uniform(0.1, 0.3)
    a = rng.uniform(1.2, 3.5)
    c = rng.uniform(1.3, 4.0)
    return [Prim("cyl", (0.0, 0.0, 0.0, th + c * 0.5, tr), S.TRUNK, 0.35),
            Prim("ell", (0.0, 0.0, th + c, a, a * rng.uniform(0.8, 1.2), c, rng.uniform(0, np.pi)), S.VEGETATION,
                 rng.uniform(0.35, 0.55))]


def bush(rng):
    a = rng.uniform(0.4, 1.3)
    c = rng.uniform(0.4, 1.0)
    return [Prim("ell", (0.0, 0.0, c * 0.75, a, a * rng.uniform(0.6, 1.2), c, rng.uniform(0, np.pi)),
                 S.VEGETATION, rng.uniform(0.35, 0.55))]


# --- the street --------------------------------------------------------------------------------

class _Layout:
    """Placed objects' BEV circles, to keep new objects from overlapping old ones, and the labelled
    objects' BEV boxes ``(x, y, l, w, yaw)``, to keep labelled objects apart by a stated gap (two
    circles may overlap by ``1 - slack`` of their radii, which lets a cyclist's box reach into a
    parked car's)."""

    def __init__(self, clearance: float):
        self.circles = [(0.0, 0.0, clearance)]
        self.boxes: list[tuple[float, float, float, float, float]] = []

    def free(self, x, y, r, slack=0.8) -> bool:
        return all(math.hypot(x - cx, y - cy) >= slack * (r + cr) for cx, cy, cr in self.circles)

    def box_free(self, box, gap: float) -> bool:
        """Whether the BEV box ``(x, y, l, w, yaw)`` is at least ``gap`` metres from every
        labelled box placed (``gap`` 0: apart from each, however little)."""
        if not self.boxes:
            return True
        others = np.array(self.boxes)
        near = np.hypot(others[:, 0] - box[0], others[:, 1] - box[1]) < gap + 0.5 * (
            np.hypot(others[:, 2], others[:, 3]) + math.hypot(box[2], box[3]))
        if not near.any():
            return True
        b = np.repeat(np.asarray(box, dtype=np.float64)[None], int(near.sum()), axis=0)
        g = bev_gap_pairs(b, others[near])
        return bool((g > 0).all() and (g >= gap).all())

    def add(self, x, y, r, box=None):
        self.circles.append((x, y, r))
        if box is not None:
            self.boxes.append(tuple(float(v) for v in box))


def generate_scene(rng: np.random.Generator, cfg: SceneConfig = SceneConfig(), mount_height: float = 1.73) -> Scene:
    """Draw a random street scene. Same generator state -> same scene."""
    g = Ground(
        yaw=float(rng.uniform(-cfg.max_road_yaw, cfg.max_road_yaw)),
        mount_height=mount_height,
        slope=float(rng.uniform(-cfg.max_slope, cfg.max_slope)),
        curvature=float(rng.uniform(-cfg.max_curvature, cfg.max_curvature)),
        cross=float(rng.uniform(-0.01, 0.01)),
        v_left=float(rng.uniform(*cfg.road_half_width)),
        v_right=-float(rng.uniform(*cfg.road_half_width)),
        sidewalk_left=float(rng.uniform(*cfg.sidewalk_width)),
        sidewalk_right=float(rng.uniform(*cfg.sidewalk_width)),
        kerb=float(rng.uniform(*cfg.kerb_height)),
        bump=float(rng.uniform(0.0, 0.15)),
        bump_k=tuple(float(v) for v in rng.uniform(0.1, 0.5, 3)),
        bump_phase=tuple(float(v) for v in rng.uniform(0, 2 * np.pi, 3)),
        outer_left_sem=S.TERRAIN if rng.random() < 0.8 else S.OTHER_GROUND,
        outer_right_sem=S.TERRAIN if rng.random() < 0.8 else S.OTHER_GROUND,
        refl_road=float(rng.uniform(0.18, 0.3)),
    )
    scene = Scene(g)
    lay = _Layout(cfg.ego_clearance)
    u_lo, u_hi = -cfg.extent_back, cfg.extent_ahead
    length = u_hi - u_lo

    def n_of(rate):
        return int(rng.poisson(rate * length / 100.0))

    def put(prims, u, v, yaw_road, type_=None, dims=None, name="", slack=0.8, check=True, gap=0.0):
        """Place an object at road coordinates (u, v); None where it would overlap one placed
        before (``check``): their circles by more than ``slack`` allows, or, for a labelled object
        (``type_``), its box closer than ``gap`` m to a labelled box."""
        x, y = g.to_velo(u, v)
        yaw = g.yaw + yaw_road
        probe = SimObject(place(prims, x, y, 0.0, yaw))
        _, _, r, _, _ = probe.bounds()
        box = None if type_ is None else (x, y, dims[0], dims[1], yaw)
        if check and not (lay.free(x, y, r, slack) and (box is None or lay.box_free(box, gap))):
            return None
        z = g.height_at(x, y)
        obj = SimObject(place(prims, x, y, z, yaw), type_, None, name)
        if type_ is not None:
            l, w, h = dims
            obj.box = np.array([x, y, z + h / 2, l, w, h, math.atan2(math.sin(yaw), math.cos(yaw))])
        if check:
            lay.add(x, y, r, box)
        scene.objects.append(obj)
        return obj

    def vehicle():
        k = rng.random()
        if k < cfg.truck_share:
            return (*truck(rng), "Truck")
        if k < cfg.truck_share + cfg.van_share:
            return (*van(rng), "Van")
        return (*car(rng), "Car")

    sides = ((1, g.v_left, g.sidewalk_left), (-1, g.v_right, g.sidewalk_right))
    built = {side: rng.random() < cfg.building_side_prob for side, _, _ in sides}

    # parked rows along the kerbs
    parked = set()
    for side, edge, _ in sides:
        if rng.random() > cfg.parking_side_prob:
            continue
        parked.add(side)
        # the mean spacing as it was with a 0.4 m floor: 4.5 m vehicles, 100 / parked_per_100m + 0.4 m
        mean_gap = max(100.0 / cfg.parked_per_100m - 4.1 - cfg.parked_gap_min, 0.3)
        u = u_lo + rng.uniform(0, 5)
        flip = math.pi if rng.random() < 0.3 else 0.0
        while u < u_hi:
            prims, (l, w, h), t = vehicle()
            if t == "Truck" and rng.random() < 0.7:
                prims, (l, w, h) = car(rng)
                t = "Car"
            uc = u + l / 2
            v = edge - side * (w / 2 + rng.uniform(0.15, 0.45))
            put(prims, uc, v, flip + rng.normal(0, 0.04), t, (l, w, h), "parked")
            u += l + rng.exponential(mean_gap) + cfg.parked_gap_min

    # moving traffic in the lanes
    lanes = [k * 3.5 for k in range(-4, 5) if g.v_right + 1.4 < k * 3.5 < g.v_left - 1.4]
    for _ in range(n_of(cfg.moving_per_100m)):
        prims, (l, w, h), t = vehicle()
        v = float(rng.choice(lanes)) + rng.normal(0, 0.25)
        u = rng.uniform(u_lo, u_hi)
        yaw = (0.0 if v <= 0.5 or rng.random() < 0.3 else math.pi) + rng.normal(0, 0.03)
        put(prims, u, v, yaw, t, (l, w, h), "moving")

    for _ in range(n_of(cfg.misc_per_100m)):
        prims, dims = trailer(rng)
        side, edge, _ = sides[int(rng.integers(2))]
        put(prims, rng.uniform(u_lo, u_hi), edge - side * (dims[1] / 2 + 0.3), rng.normal(0, 0.05), "Misc", dims, "trailer")

    # pedestrians: singles and groups on the walks, some crossing the road
    def walk_spot():
        side, edge, sw = sides[int(rng.integers(2))]
        return rng.uniform(u_lo, u_hi), edge + side * rng.uniform(0.4, max(sw - 0.4, 0.5))

    for _ in range(n_of(cfg.pedestrians_per_100m)):
        walking = rng.random() < 0.6
        prims, dims = pedestrian(rng, rng.random() < cfg.child_share, walking)
        if rng.random() < 0.12:
            u, v = rng.uniform(u_lo, u_hi), rng.uniform(g.v_right + 0.5, g.v_left - 0.5)
            yaw = rng.choice([-1, 1]) * math.pi / 2 + rng.normal(0, 0.2)
        else:
            u, v = walk_spot()
            yaw = (0.0 if rng.random() < 0.5 else math.pi) + rng.normal(0, 0.2) if walking else rng.uniform(-math.pi, math.pi)
        put(prims, u, v, yaw, "Pedestrian", dims, "pedestrian")
    for _ in range(n_of(cfg.groups_per_100m)):
        u0, v0 = walk_spot()
        heading = (0.0 if rng.random() < 0.5 else math.pi)
        walking = rng.random() < 0.6
        for _ in range(int(rng.integers(2, 5))):
            prims, dims = pedestrian(rng, rng.random() < 0.3, walking)
            gap = float(rng.uniform(*cfg.group_gap))
            for _ in range(cfg.group_tries):   # a free spot near the others
                if put(prims, u0 + rng.uniform(-1.2, 1.2), v0 + rng.uniform(-0.6, 0.6), heading + rng.normal(0, 0.3),
                       "Pedestrian", dims, "group", slack=0.6, gap=gap) is not None:
                    break

    for _ in range(n_of(cfg.cyclists_per_100m)):
        prims, dims = cyclist(rng)
        side, edge, sw = sides[int(rng.integers(2))]
        if rng.random() < 0.7:   # in the road: beside the parked row where the side has one
            row = cfg.parked_row_width if side in parked else 0.0
            v = edge - side * (row + rng.uniform(*cfg.cyclist_road_offset))
        else:
            v = edge + side * rng.uniform(0.5, max(sw - 0.5, 0.6))
        yaw = (0.0 if side < 0 else math.pi) + rng.normal(0, 0.1)
        if rng.random() < 0.3:
            yaw += math.pi
        put(prims, rng.uniform(u_lo, u_hi), v, yaw, "Cyclist", dims, "cyclist")

    # street furniture and vegetation
    for side, edge, sw in sides:
        for _ in range(n_of(cfg.poles_per_100m)):
            u, v = rng.uniform(u_lo, u_hi), edge + side * rng.uniform(0.3, 0.6)
            if rng.random() < 0.4:
                put(sign(rng), u, v, 0.0, name="sign", slack=1.0)
            else:
                put(pole(rng), u, v, math.pi / 2 * -side, name="pole", slack=1.0)
        outer = edge + side * sw
        if built[side]:
            setback = rng.uniform(0.0, 4.0)
            u = -130.0
            while u < 130.0:
                seg = rng.uniform(10, 40)
                depth = rng.uniform(8, 20)
                hgt = rng.uniform(5, 22)
                refl = rng.uniform(0.2, 0.5)
                vb = outer + side * (setback + rng.uniform(0, 1.5) + depth / 2)
                prims = [box_prim(0, 0, -0.3, hgt, seg, depth, 0, S.BUILDING, refl)]
                floor = rng.uniform(2.8, 3.4)
                z = floor * 0.35
                while z + 1.1 < hgt:  # a band of windows on every floor, on the street face
                    prims.append(box_prim(0, -side * (depth / 2 + 0.02), z, z + 1.1, seg * 0.85, 0.06, 0,
                                          S.BUILDING, refl, glass=True))
                    z += floor
                put(prims, u + seg / 2, vb, 0.0, name="building", check=False)
                u += seg + rng.uniform(0, 6)
            if setback > 1.5:
                for _ in range(n_of(cfg.bushes_per_100m / 2)):
                    put(bush(rng), rng.uniform(u_lo, u_hi), outer + side * rng.uniform(0.5, setback - 0.5), 0.0,
                        name="bush", slack=0.5)
        else:
            if rng.random() < 0.6:  # a fence or low wall along the walk
                u = u_lo
                while u < u_hi:
                    seg = rng.uniform(5, 30)
                    hgt = rng.uniform(0.8, 2.0)
                    put([box_prim(0, 0, -0.1, hgt, seg, rng.uniform(0.04, 0.25), 0, S.FENCE, rng.uniform(0.2, 0.5))],
                        u + seg / 2, outer + side * 0.3, 0.0, name="fence", check=False)
                    u += seg + rng.uniform(0, 10)
            for _ in range(n_of(cfg.trees_per_100m)):
                put(tree(rng), rng.uniform(u_lo, u_hi), outer + side * rng.uniform(1.5, 15), 0.0, name="tree", slack=0.5)
            for _ in range(n_of(cfg.bushes_per_100m)):
                put(bush(rng), rng.uniform(u_lo, u_hi), outer + side * rng.uniform(0.8, 12), 0.0, name="bush", slack=0.6)
            # far buildings behind the greenery
            if rng.random() < 0.9:
                u = -130.0
                vb = outer + side * rng.uniform(12, 30)
                while u < 130.0:
                    seg, depth, hgt = rng.uniform(10, 40), rng.uniform(8, 20), rng.uniform(4, 15)
                    put([box_prim(0, 0, -0.3, hgt, seg, depth, 0, S.BUILDING, rng.uniform(0.2, 0.5))],
                        u + seg / 2, vb + side * depth / 2, 0.0, name="building", check=False)
                    u += seg + rng.uniform(0, 10)
        # trees in pits along the walk
        for _ in range(n_of(cfg.trees_per_100m / 3)):
            put(tree(rng), rng.uniform(u_lo, u_hi), outer - side * 0.6, 0.0, name="tree", slack=0.5)
    # the far ends of the street: facades across it, or the greenery of a bend
    for sgn in (1, -1):
        if rng.random() < 0.6:
            uf = sgn * rng.uniform(70, 115)
            width = g.v_left - g.v_right + 60
            put([box_prim(0, 0, -0.5, rng.uniform(8, 25), rng.uniform(8, 15), width, 0, S.BUILDING, rng.uniform(0.2, 0.5))],
                uf, 0.5 * (g.v_left + g.v_right), 0.0, name="building", check=False)
        else:
            for _ in range(int(rng.integers(4, 10))):
                put(tree(rng), sgn * rng.uniform(60, 110), rng.uniform(g.v_right - 20, g.v_left + 20), 0.0, name="tree",
                    slack=0.5)
    return scene
