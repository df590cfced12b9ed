"""Options of the simulator: the sensor and the scene generator.

Both are frozen dataclasses with documented defaults; ``delis simulate`` maps its flags onto
them and nothing else holds a default.

Measured on the real KITTI scans in ``../shared/kitti`` (``scripts/eval/compare_sim_real.py``):
consecutive points of one ring are 0.18 deg apart in azimuth (about 2000 points per ring,
1900 returned), so the default is 2000 columns. The HDL-64E data sheet's finer 0.08 deg step
(4500 columns, 288k rays) would give well over twice KITTI's 110-130k points per scan; set
``n_columns=4500`` to get it anyway.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sensors import SensorProfile, hdl64_elevations_deg, load_profile

__all__ = ["SensorConfig", "SceneConfig", "hdl64_elevations_deg", "sensor_config"]


@dataclass(frozen=True)
class SensorConfig:
    """A spinning LiDAR, mounted as KITTI mounted its Velodyne HDL-64E.

    The Velodyne frame has its origin at the sensor (x forward, y left, z up); the ground
    under the car is at ``z = -mount_height``.
    """

    #: Beam elevations in degrees, top first; ``None`` = :func:`hdl64_elevations_deg`.
    elevations_deg: tuple[float, ...] | None = None
    #: Columns per revolution (azimuth step = 360 / n_columns deg; 2000 = 0.18 deg as in KITTI).
    n_columns: int = 2000
    #: Height of the sensor above the road under the car, metres.
    mount_height: float = 1.73
    #: Maximum range, metres; nothing further returns.
    max_range: float = 120.0
    #: Minimum range, metres (returns closer than this are dropped).
    min_range: float = 0.9
    #: Gaussian range noise (standard deviation), metres.
    range_noise: float = 0.02
    #: Probability that any return is lost at random.
    drop_random: float = 0.02
    #: Weak-return model: a return of reflectivity ``rho`` hit at incidence cosine ``c`` at
    #: range ``r`` is kept with probability ``sigmoid((ln(rho * c / r^2) - ln(q)) / width)``
    #: where ``q = weak_return_threshold``; the default keeps asphalt (rho 0.22) at 50 m and
    #: 2 deg grazing incidence half the time, as the real scans' far ground rings show.
    weak_return_threshold: float = 2.0e-6
    #: Softness of the weak-return cut (natural-log units).
    weak_return_width: float = 0.5
    #: Probability that a ray hitting glass (car windows, building windows) returns a point
    #: from the glass itself.
    glass_return: float = 0.25
    #: A ray that goes through a building window (glass of class building) and is not returned
    #: by the glass goes on into the room behind it: it returns from a curtain, wall or piece of
    #: furniture ``window_interior_depth`` metres (uniform, min, max) behind the glass with
    #: this probability (and then passes the weak-return model at its longer range). Real
    #: KITTI facades show these points behind the window panes; without them every
    #: ground-floor window band at the sensor's height swallowed three quarters of the
    #: near-horizontal beams. Car windows stay as ``glass_return`` alone.
    window_interior_return: float = 0.7
    #: A ray through a vehicle's window that the pane does not return goes on through the
    #: cabin and returns from whatever lies behind the vehicle (ground, buildings, other
    #: objects), as real scans show the background through parked cars' windows.
    glass_through: bool = True
    window_interior_depth: tuple[float, float] = (0.3, 5.0)
    #: Model the recording car itself (roof, bonnet and boot under the sensor swallow the
    #: lowest beams to the front and back, as in KITTI).
    ego_vehicle: bool = True
    #: Standard deviation of the multiplicative (log-normal) reflectance noise.
    reflectance_noise: float = 0.15

    def elevations(self) -> np.ndarray:
        """(B,) float64 beam elevations in radians, top first."""
        e = hdl64_elevations_deg() if self.elevations_deg is None else np.asarray(self.elevations_deg, float)
        return np.radians(e)

    def azimuths(self) -> np.ndarray:
        """(C,) float64 column azimuths in radians, from -pi, counter-clockwise."""
        return -np.pi + (np.arange(self.n_columns) + 0.5) * (2 * np.pi / self.n_columns)


@dataclass(frozen=True)
class SceneConfig:
    """How random street scenes are drawn (counts are expected values of Poisson draws
    per 100 m of street unless stated otherwise)."""

    #: Street extent along the road, metres behind (negative) and ahead of the sensor.
    extent_back: float = 60.0
    extent_ahead: float = 90.0
    #: Road half-width range on each side of the ego lane, metres (min, max).
    road_half_width: tuple[float, float] = (3.5, 8.0)
    #: Sidewalk width range, metres.
    sidewalk_width: tuple[float, float] = (1.5, 4.0)
    #: Kerb height (sidewalk above road), metres.
    kerb_height: tuple[float, float] = (0.12, 0.18)
    #: Largest road yaw relative to the car, radians.
    max_road_yaw: float = 0.25
    #: Largest longitudinal slope (rise per metre) and curvature (1/m) of the road profile.
    max_slope: float = 0.04
    max_curvature: float = 2.0e-4
    #: Parked vehicles per 100 m per side of the street (each side is either parked-up or not).
    parked_per_100m: float = 14.0
    #: The smallest gap between two parked vehicles' boxes, metres (the gaps are this plus an
    #: exponential draw). The labelled KITTI streets in ../shared show none under 0.78 m: 336
    #: aligned pairs of Car and Van boxes within 40 m (object, object_fov, raw drive 0001 and
    #: tracking 0000 labels; 10% under 0.98-1.47 m by source). 0.4 m until 2026-12-23, which put
    #: 7% of the simulated gaps under 0.6 m, where the real streets have none.
    parked_gap_min: float = 0.8
    #: Probability that a side of the street has a parking row.
    parking_side_prob: float = 0.7
    #: Moving vehicles on the road, per 100 m.
    moving_per_100m: float = 4.0
    #: Share of vehicles that are vans / trucks (the rest are cars).
    van_share: float = 0.12
    truck_share: float = 0.05
    #: Pedestrians on the sidewalks per 100 m (singles; groups add more), and groups per 100 m.
    pedestrians_per_100m: float = 6.0
    groups_per_100m: float = 1.5
    #: Share of pedestrians that are children.
    child_share: float = 0.15
    #: The gap between two pedestrians of a group, box to box, metres: a uniform draw per
    #: pedestrian (labelled boxes never overlap). (0.0, 0.5) since 2026-12-24; until then the
    #: members' circles could overlap and 67% of them stood within 0.1 m of another.
    group_gap: tuple[float, float] = (0.0, 0.5)
    #: Spots tried for each member of a group before it is left out.
    group_tries: int = 5
    #: Cyclists per 100 m.
    cyclists_per_100m: float = 2.0
    #: Of the 70% of cyclists that ride in the road: their centre's distance from the parked
    #: row's outer edge (the kerb where the side has no row), metres. The row is taken as
    #: ``parked_row_width`` wide (a vehicle 0.15-0.45 m off the kerb, up to 2.5 m wide). Until
    #: 2026-12-24 they rode 0.8-1.6 m off the kerb, inside the row, and 10% of them stood within
    #: 0.1 m of a labelled box, where none of the real cyclists in ../shared do (0 of 178 views).
    cyclist_road_offset: tuple[float, float] = (0.6, 1.5)
    parked_row_width: float = 2.6
    #: Misc objects (trailers) per 100 m.
    misc_per_100m: float = 0.5
    #: Poles and signs per 100 m per side.
    poles_per_100m: float = 6.0
    #: Trees and bushes per 100 m per side (on a side that has no buildings right at the walk).
    trees_per_100m: float = 12.0
    bushes_per_100m: float = 6.0
    #: Probability that a side of the street is lined with buildings (else terrain, fence, trees).
    building_side_prob: float = 0.75
    #: Free radius around the sensor where no object is placed, metres.
    ego_clearance: float = 3.0
    #: Objects beyond this range (m), or whose 2D box is lower than ``dontcare_min_height``
    #: pixels, are written as DontCare, as KITTI does for far and tiny objects.
    label_max_range: float = 70.0
    dontcare_min_height: float = 18.0


def sensor_config(sensor: "str | SensorProfile" = "hdl64", **changes) -> SensorConfig:
    """The :class:`SensorConfig` of a sensor profile (:func:`delis.sensors.load_profile`: a
    built-in name or a file): its beam elevations, columns, mounting height and maximum range;
    ``changes`` replace fields after that. ``hdl64`` gives ``SensorConfig()`` itself."""
    from dataclasses import replace

    p = load_profile(sensor)
    hdl = load_profile("hdl64")
    elev = None if p.elevations_deg == hdl.elevations_deg else tuple(p.elevations_deg)
    fields = dict(elevations_deg=elev, n_columns=p.n_columns, mount_height=p.mount_height, max_range=p.max_range)
    return replace(SensorConfig(), **{**fields, **changes})
