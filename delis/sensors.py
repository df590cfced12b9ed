"""Sensor profiles: the beam pattern, range and mounting of a spinning LiDAR, and the pipeline
defaults that follow from them.

Every delis default was tuned on KITTI's Velodyne HDL-64E, 1.73 m above the road. A profile
describes another sensor: :data:`PROFILES` holds the built-in ones (``hdl64``, the default,
``hdl32``, ``vlp16``, ``os1-64``, ``os1-128``), and :func:`load_profile` reads one from a small
JSON or TOML file. :func:`segment_defaults` and :func:`context_defaults` give the defaults a
profile sets; for ``hdl64`` they are exactly the dataclasses' own defaults.

The rule for the segmenter's reach (:class:`delis.segment.SegmentConfig`'s ``adaptive_*``). At
range r, rings that are ``d`` radians apart hit a surface ``r * d`` apart in height. The HDL-64E's
defaults (vertical reach 0.35 m up to 10 m, growing in proportion to range up to 3 times) reach
0.035 r beyond 10 m: five of its ring gaps (mean ring spacing 0.42 deg). With ``f`` = the
profile's mean ring spacing over the HDL-64E's, the profile keeps the vertical reach at the
knee (0.35 m) and moves the knee in to ``10 / f`` m, so that beyond it the vertical reach spans
the same five ring gaps at every range, up to the same range as today (30 m, the cap ``3 f``):

    adaptive_z_radius = 0.35,  adaptive_reach_range = 10 / f,  adaptive_max_scale = 3 f,
    adaptive_radius = 0.3 / f  (the horizontal reach is today's beyond 10 m, less nearer)

The reaches share one growth factor (:mod:`delis.segment.adaptive`), so the horizontal base
shrinks by ``f`` to keep the horizontal reach beyond 10 m what it is today (a sensor with denser
rings, ``f`` < 1, keeps the HDL-64E's reach: :func:`segment_defaults`); the column spacing
(0.18-0.35 deg for these sensors, 0.0031-0.0061 m per metre of range) stays far below it
(0.03 m per metre) and enters only the context's range image. The ground grid follows the ring spacing too
(:func:`ground_defaults`), and the context's range image its rows and columns
(:func:`context_defaults`). The rules are measured in ``docs/results/sensors.md``
(``scripts/eval/eval_sensors.py``).

This module imports only numpy and the standard library (row 2 of docs/developing.md).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError


def hdl64_elevations_deg(top: float = 2.7, split: float = -7.6, bottom: float = -23.7) -> np.ndarray:
    """(64,) float64 beam elevation angles in degrees, top beam first.

    The HDL-64E's two blocks of 32 lasers: a dense upper block (1/3 deg apart) from ``top`` to
    ``split`` and a sparser lower block (1/2 deg apart) from ``split - 0.5`` to ``bottom``.
    The data sheet gives +2.0 / -8.33 / -24.8 deg; the defaults are what the real KITTI scans
    show (elevation of the points seen from the origin of the Velodyne frame: 99.99th
    percentile +2.73 deg, 0.01st percentile -23.7 deg in training frames 000000-000003).
    """
    return np.concatenate([np.linspace(top, split, 32), np.linspace(split - 0.5, bottom, 32)])


@dataclass(frozen=True)
class SensorProfile:
    """A spinning LiDAR.

    name: the profile's name (a built-in one, or the file's stem). elevations_deg: the beams'
    elevations, degrees, top first. n_columns: columns (firings) per revolution. max_range:
    metres, nothing farther returns. mount_height: the sensor's height above the road, metres
    (used by ``delis simulate``; the pipeline finds the height in each scan, ``--sensor-height``).
    source: the file it was read from (None: built in).
    """

    name: str
    elevations_deg: tuple[float, ...]
    n_columns: int
    max_range: float
    mount_height: float = 1.73
    source: str | None = None

    @property
    def n_beams(self) -> int:
        return len(self.elevations_deg)

    @property
    def ring_spacing_deg(self) -> float:
        """Mean angle between neighbouring rings, degrees: (top - bottom) / (beams - 1)."""
        e = self.elevations_deg
        return (max(e) - min(e)) / (len(e) - 1)

    @property
    def column_spacing_deg(self) -> float:
        return 360.0 / self.n_columns


def _uniform(top: float, bottom: float, n: int) -> tuple[float, ...]:
    return tuple(float(v) for v in np.linspace(top, bottom, n))


#: The built-in profiles. Published beam layouts: Velodyne HDL-32E (32 beams, +10.67 to -30.67 deg;
#: 0.16 deg at 10 Hz = 2250 columns; 100 m), VLP-16 (16 beams, +15 to -15 deg, 2 deg apart; 0.2 deg at
#: 10 Hz = 1800 columns; 100 m), Ouster OS1-64 and OS1-128 (45 deg field of view, +22.5 to -22.5 deg,
#: uniform; 1024 and 2048 columns; 120 m). HDL-64E: the layout the KITTI scans show
#: (:func:`hdl64_elevations_deg`, 2000 columns as measured, 120 m). Every one is mounted 1.73 m up,
#: as KITTI's: a roof mount on a car; a file, or ``--sensor-height``, gives another height.
PROFILES: dict[str, SensorProfile] = {
    "hdl64": SensorProfile("hdl64", tuple(float(v) for v in hdl64_elevations_deg()), 2000, 120.0),
    "hdl32": SensorProfile("hdl32", _uniform(10.67, -30.67, 32), 2250, 100.0),
    "vlp16": SensorProfile("vlp16", _uniform(15.0, -15.0, 16), 1800, 100.0),
    "os1-64": SensorProfile("os1-64", _uniform(22.5, -22.5, 64), 1024, 120.0),
    "os1-128": SensorProfile("os1-128", _uniform(22.5, -22.5, 128), 2048, 120.0),
}
DEFAULT = "hdl64"

#: the keys a profile file may hold
FILE_KEYS = ("name", "elevations_deg", "min_elevation_deg", "max_elevation_deg", "beams", "columns",
             "max_range", "mount_height")


def load_profile(sensor: "str | os.PathLike | SensorProfile") -> SensorProfile:
    """A built-in profile by name, or one read from a ``.json`` / ``.toml`` file.

    A file holds ``columns`` (per revolution), ``max_range`` (m), ``mount_height`` (m, default
    1.73), and either ``elevations_deg`` (every beam's elevation, degrees) or
    ``min_elevation_deg``, ``max_elevation_deg`` and ``beams`` (uniform); ``name`` is optional.
    An unknown name, or a file that is missing or malformed, is a :class:`ConfigError` that names
    the file and what is wrong.
    """
    if isinstance(sensor, SensorProfile):
        return sensor
    text = os.fspath(sensor)
    if text in PROFILES:
        return PROFILES[text]
    low = text.lower()
    if not low.endswith((".json", ".toml")):
        raise ConfigError(f"unknown sensor {text!r}: the built-in profiles are {', '.join(PROFILES)}, or give "
                          f"a .json or .toml file with the beam elevations, columns, max_range and mount_height")
    try:
        with open(text, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise ConfigError(f"cannot read the sensor profile: {e.strerror}", text) from None
    try:
        if low.endswith(".json"):
            data = json.loads(raw.decode("utf-8"))
        else:
            import tomllib

            data = tomllib.loads(raw.decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as e:
        raise ConfigError(f"the sensor profile is not valid {'JSON' if low.endswith('.json') else 'TOML'}: {e}",
                          text) from None
    if not isinstance(data, dict):
        raise ConfigError("the sensor profile must be a table of keys (columns, max_range, ...)", text)
    return profile_from_dict(data, text)


def _number(data: dict, key: str, path: str, default=None, integer: bool = False):
    if key not in data:
        if default is None:
            raise ConfigError(f"the sensor profile has no {key!r}", path)
        return default
    v = data[key]
    ok = isinstance(v, int) if integer else isinstance(v, (int, float))
    if isinstance(v, bool) or not ok or not math.isfinite(v) or v <= 0:
        raise ConfigError(f"the sensor profile's {key!r} must be a positive {'whole ' if integer else ''}number, "
                          f"not {v!r}", path)
    return v


def profile_from_dict(data: dict, path: str = "<profile>") -> SensorProfile:
    """A :class:`SensorProfile` of a file's keys (:data:`FILE_KEYS`); ConfigError naming ``path``."""
    unknown = sorted(set(data) - set(FILE_KEYS))
    if unknown:
        raise ConfigError(f"the sensor profile has unknown key(s) {', '.join(unknown)}; it takes "
                          f"{', '.join(FILE_KEYS)}", path)
    if "elevations_deg" in data:
        if any(k in data for k in ("min_elevation_deg", "max_elevation_deg", "beams")):
            raise ConfigError("the sensor profile gives elevations_deg and min/max_elevation_deg or beams: "
                              "give one or the other", path)
        e = data["elevations_deg"]
        if (not isinstance(e, list) or len(e) < 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in e)):
            raise ConfigError("the sensor profile's 'elevations_deg' must be a list of two or more numbers "
                              "(degrees)", path)
        elev = tuple(sorted((float(v) for v in e), reverse=True))
    else:
        missing = [k for k in ("min_elevation_deg", "max_elevation_deg", "beams") if k not in data]
        if missing:
            raise ConfigError("the sensor profile needs 'elevations_deg', or 'min_elevation_deg', "
                              "'max_elevation_deg' and 'beams'; it has no " + ", ".join(map(repr, missing)), path)
        lo, hi = data["min_elevation_deg"], data["max_elevation_deg"]
        for k, v in (("min_elevation_deg", lo), ("max_elevation_deg", hi)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"the sensor profile's {k!r} must be a number (degrees), not {v!r}", path)
        beams = _number(data, "beams", path, integer=True)
        if beams < 2 or not hi > lo:
            raise ConfigError("the sensor profile needs beams >= 2 and max_elevation_deg > min_elevation_deg", path)
        elev = _uniform(float(hi), float(lo), beams)
    if not elev[0] > elev[-1]:
        raise ConfigError("the sensor profile's beams all have the same elevation", path)
    if not (-90 <= elev[-1] and elev[0] <= 90):
        raise ConfigError("the sensor profile's elevations must lie within -90..90 degrees", path)
    cols = _number(data, "columns", path, integer=True)
    if cols < 16:
        raise ConfigError(f"the sensor profile's 'columns' must be at least 16, not {cols}", path)
    name = data.get("name", os.path.splitext(os.path.basename(path))[0])
    if not isinstance(name, str):
        raise ConfigError(f"the sensor profile's 'name' must be a string, not {name!r}", path)
    return SensorProfile(name, elev, cols, float(_number(data, "max_range", path)),
                         float(_number(data, "mount_height", path, default=1.73)), source=path)


def ring_factor(profile: SensorProfile) -> float:
    """The profile's mean ring spacing over the HDL-64E's (1.0 for ``hdl64``)."""
    return profile.ring_spacing_deg / PROFILES[DEFAULT].ring_spacing_deg


#: the HDL-64E defaults the rule scales (the SegmentConfig and ContextConfig dataclasses' own)
HDL64_REACH = {"adaptive_radius": 0.3, "adaptive_z_radius": 0.35, "adaptive_reach_range": 10.0,
               "adaptive_max_scale": 3.0}


def segment_defaults(profile: SensorProfile) -> dict[str, float]:
    """SegmentConfig field -> default for ``profile`` (the rule of the module docstring; a sensor
    with denser rings than the HDL-64E's keeps its reach, which also bridges metric gaps such as
    a car's windows: on the tuning scenes a reach shrunk by ``f`` = 0.85 split one pedestrian more)."""
    f = max(1.0, ring_factor(load_profile(profile)))
    h = HDL64_REACH
    return {"adaptive_radius": h["adaptive_radius"] / f, "adaptive_z_radius": h["adaptive_z_radius"],
            "adaptive_reach_range": h["adaptive_reach_range"] / f,
            "adaptive_max_scale": max(1.0, h["adaptive_max_scale"] * f)}


#: the HDL-64E ground defaults the rule scales (GroundConfig's own)
HDL64_GROUND = {"n_rings": 24, "distance": 0.15}
GROUND_DISTANCE_FLOOR = 0.08


def ground_defaults(profile: SensorProfile) -> dict[str, float | int]:
    """GroundConfig field -> default for ``profile``. For a sensor with sparser rings than the
    HDL-64E's (``f`` > 1), its ground rings lie ``f`` times as far apart on the road, so the
    sector grid's range rings are ``f`` times fewer (``n_rings`` = 24 / f, at least 4: each bin
    holds about as many of its ground rings as on the HDL-64E), and the height above the fitted
    plane still taken as ground is ``distance`` = 0.15 m / f, but not under 0.08 m: one ring holds
    ``f`` times the share of an object's points, and its lowest ring, which a plane fitted on few
    ground rings reaches, is not given away to the ground; the floor is some three times the range
    noise (2-3 cm), so the road itself stays ground. A denser sensor (``f`` <= 1) keeps the
    HDL-64E's. Chosen on simulated scenes of seed 900 (docs/results/sensors.md)."""
    g = max(1.0, ring_factor(load_profile(profile)))
    return {"n_rings": max(4, int(round(HDL64_GROUND["n_rings"] / g))),
            "distance": max(GROUND_DISTANCE_FLOOR, HDL64_GROUND["distance"] / g) if g > 1 else HDL64_GROUND["distance"]}


def context_defaults(profile: SensorProfile) -> dict[str, float | int]:
    """ContextConfig field -> default for ``profile``: the range image's rows follow the rings
    (``row_deg`` = 0.4 deg times the ring factor, so that one row is about one ring as on the
    HDL-64E, and the rows reach 2 rows past the bottom and top beams, from at most -26 deg), its
    columns the firings (the power of two nearest the profile's columns: 2048 for the HDL-64E's 2000)."""
    p = load_profile(profile)
    row = 0.4 * ring_factor(p)
    lo = min(-26.0, min(p.elevations_deg) - 2 * row)
    rows = max(90, int(math.ceil((max(p.elevations_deg) + 2 * row - lo) / row)))
    bins = 2 ** int(round(math.log2(p.n_columns)))
    return {"azimuth_bins": bins, "row_deg": row, "min_elev_deg": lo, "n_rows": rows}
