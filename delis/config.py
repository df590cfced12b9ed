"""Every pipeline option once: the config dataclasses, the option table, and its validation.

Each stage keeps its options in a frozen dataclass beside its code (:class:`~delis.ground.GroundConfig`,
:class:`~delis.crop.CropConfig`, :class:`~delis.segment.SegmentConfig`,
:class:`~delis.sample.SampleConfig`, :class:`~delis.context.ContextConfig`): the dataclass field's
default is the one default there is. :class:`PipelineConfig` holds one of each and the seed.

:data:`OPTIONS` is the table of the options a user sets: the keyword (``z_cut``; on the command
line the flag ``--z-cut``), the section (the PipelineConfig field that holds the stage's
dataclass) and the field in it, the type, the allowed values and the help text. The command line
makes its click options from it (:mod:`delis.cli._common`), :class:`delis.Detector` its
keywords; :func:`pipeline_config` checks the values and builds the PipelineConfig for both, and its
errors (:class:`OptionError`) name the keywords (the command line words them as its flags).

This module imports no click and nothing above the stages.
"""

from __future__ import annotations

import dataclasses
import numbers
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

from .crop import CropConfig
from .errors import ConfigError
from .ground import GroundConfig
from .sample import SampleConfig
from .segment import SegmentConfig

if TYPE_CHECKING:
    from .context import ContextConfig


def _context_config():
    from .context import ContextConfig   # on first use: the command line's start-up needs no context

    return ContextConfig()


@dataclass(frozen=True)
class PipelineConfig:
    """All stage options. ``seed`` drives the resampling; ``sensor`` names the profile that set the
    sensor-dependent defaults (:data:`SENSOR_OPTIONS`)."""

    ground: GroundConfig = field(default_factory=GroundConfig)
    crop: CropConfig = field(default_factory=CropConfig)
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    sample: SampleConfig = field(default_factory=SampleConfig)
    context: ContextConfig = field(default_factory=_context_config)
    seed: int = 0
    #: the sensor profile the sensor-dependent defaults were taken from (:mod:`delis.sensors`):
    #: a built-in name or a profile file's path
    sensor: str = "hdl64"


#: The dataclass of each section of :class:`PipelineConfig` that options set.
SECTIONS: dict[str, type] = {"ground": GroundConfig, "crop": CropConfig, "segment": SegmentConfig,
                             "sample": SampleConfig}


class Option:
    """One user-settable option.

    name: the keyword (``Detector(z_cut=...)``); the command line's flag is ``--`` + name with
        ``-`` for ``_`` (a bool is ``--name/--no-name``). section, field: where its value goes
        (``PipelineConfig().<section>.<field>``; section ``""`` for the PipelineConfig's own
        field, the seed). type: ``float``, ``int``, ``bool`` or ``str``; choices: the allowed
        values of a ``str`` option, or the words a ``float`` option takes besides a number
        (``sensor_height``: ``auto``); minimum: the smallest allowed value of an ``int`` (None: any).

    A plain class, not a dataclass: the command line builds its options from these at start-up.
    """

    __slots__ = ("name", "section", "field", "type", "help", "choices", "minimum")

    def __init__(self, name: str, section: str, field: str, type: type, help: str,
                 choices: tuple[str, ...] | None = None, minimum: int | None = None):
        self.name, self.section, self.field, self.type, self.help = name, section, field, type, help
        self.choices, self.minimum = choices, minimum

    def __repr__(self) -> str:
        return f"Option({self.name!r}, section={self.section!r}, field={self.field!r})"

    @property
    def default(self):
        """The dataclass field's default (the one place defaults live)."""
        cls = SECTIONS[self.section] if self.section else PipelineConfig
        return {f.name: f for f in dataclasses.fields(cls)}[self.field].default

    @property
    def flag(self) -> str:
        """The command line's flag: ``--z-cut``, or ``--camera-fov/--no-camera-fov`` for a bool."""
        f = "--" + self.name.replace("_", "-")
        return f"{f}/--no-{f[2:]}" if self.type is bool else f


OPTIONS: tuple[Option, ...] = (
    Option("seed", "", "seed", int, "Seed for the resampling.", minimum=0),
    Option("sensor", "", "sensor", str, "The LiDAR: hdl64 (KITTI's Velodyne HDL-64E), hdl32, vlp16, os1-64, "
                                        "os1-128, or a .json/.toml profile file (beam elevations, columns, "
                                        "max_range, mount_height). It sets the defaults of the options marked "
                                        "'the sensor's' (the segmenter's reach and the ground's band, from the "
                                        "ring spacing), the ground grid and the context's range image; an option given wins (docs/sensors.md)."),
    Option("ground", "ground", "method", str, "Ground removal: plane per polar sector (slopes), DELIS's z cut, or none.",
           choices=("sectors", "z", "none")),
    Option("z_cut", "ground", "z_cut", float, "For --ground z: points below this z are ground, m."),
    Option("sensor_height", "ground", "sensor_height", float, "The sensor's height above the road, m, or auto: "
                                                              "found in each scan. Every scan is shifted in z "
                                                              "inside delis so that its road lies 1.73 m below "
                                                              "the sensor, as the defaults' heights assume; "
                                                              "the outputs stay in the scan's frame.",
           choices=("auto",)),
    Option("mount_tolerance", "ground", "mount_tolerance", float, "--sensor-height auto: a found height further "
                                                                  "than this from 1.73 m is warned of, m."),
    Option("ground_distance", "ground", "distance", float, "For --ground sectors: height above the fitted plane "
                                                           "still taken as ground, m."),
    Option("min_range", "crop", "min_range", float, "Drop points nearer than this (BEV), m."),
    Option("max_range", "crop", "max_range", float, "Drop points farther than this (BEV), m."),
    Option("min_z", "crop", "min_z", float, "Drop points below this z, m."),
    Option("max_z", "crop", "max_z", float, "Drop points above this z, m."),
    Option("camera_fov", "crop", "camera_fov", bool, "Keep only points seen by the camera (needs calib)."),
    Option("method", "segment", "method", str, "Segmentation: adaptive radius graph (taller than wide, grows with "
                                                "range), the thesis's radius graph, or HDBSCAN.",
           choices=("adaptive", "radius", "hdbscan")),
    Option("radius", "segment", "radius", float, "--method radius: points closer than this share a cluster, m."),
    Option("xy_reach", "segment", "adaptive_radius", float, "--method adaptive: horizontal reach near the sensor, m."),
    Option("z_reach", "segment", "adaptive_z_radius", float, "--method adaptive: vertical reach near the sensor, m."),
    Option("reach_range", "segment", "adaptive_reach_range", float, "--method adaptive: beyond this range the "
                                                                    "reaches grow with range, m."),
    Option("max_reach_scale", "segment", "adaptive_max_scale", float, "--method adaptive: the reaches grow at most "
                                                                      "this many times."),
    Option("absorb_points", "segment", "adaptive_absorb_points", int, "--method adaptive: clusters of fewer points "
                                                                      "join their nearest cluster within "
                                                                      "--absorb-reach (0 = off)."),
    Option("absorb_reach", "segment", "adaptive_absorb_reach", float, "--method adaptive: how far a small cluster "
                                                                      "reaches, in multiples of the reach."),
    Option("radius_backend", "segment", "backend", str, "Radius/adaptive graph implementation (same clusters).",
           choices=("grid", "kdtree")),
    Option("min_cluster_size", "segment", "min_cluster_size", int, "HDBSCAN min_cluster_size."),
    Option("min_samples", "segment", "min_samples", int, "HDBSCAN min_samples."),
    Option("cluster_selection_epsilon", "segment", "cluster_selection_epsilon", float,
           "HDBSCAN cluster_selection_epsilon, m."),
    Option("min_points", "segment", "min_points", int, "Drop clusters with fewer points."),
    Option("max_points", "segment", "max_points", int, "Drop clusters with more points."),
    Option("max_extent", "segment", "max_extent", float, "Drop clusters wider than this in x or y, m."),
    Option("max_height", "segment", "max_height", float, "Drop clusters taller than this, m."),
    Option("n_points", "sample", "n_points", int, "Points per resampled cluster."),
    Option("min_resample", "sample", "min_points", int, "Clusters under this many points are dropped; between this "
                                                        "and --n-points points are duplicated."),
    Option("sampling", "sample", "method", str, "Resampling: random draw or farthest-point sampling.",
           choices=("random", "fps")),
)

#: name -> :class:`Option`
BY_NAME: dict[str, Option] = {o.name: o for o in OPTIONS}

#: The options whose default the sensor profile sets (:func:`delis.sensors.segment_defaults`,
#: :func:`~delis.sensors.ground_defaults`; the ground grid's ``n_rings``, which no option sets, too): an
#: option missing from the values, or given as None, takes the profile's; one given wins.
#: :attr:`Option.default` is the dataclass's, which is the ``hdl64`` profile's.
SENSOR_OPTIONS: tuple[str, ...] = ("xy_reach", "z_reach", "reach_range", "max_reach_scale", "ground_distance")


class OptionError(ConfigError, ValueError, TypeError):
    """An option's value is not allowed. ``str(e)`` names the options by keyword (``radius must be
    positive``); :meth:`worded` names them otherwise (the command line: ``--radius must be positive``).
    A :class:`~delis.errors.ConfigError`, and a ValueError and a TypeError, as Python expects of a
    bad argument."""

    def __init__(self, template: str, *names: str):
        self.template, self.names = template, names
        super().__init__(self.worded(lambda n: n))

    def worded(self, name: Callable[[str], str]) -> str:
        """The message with each option named ``name(keyword)``."""
        return self.template.format(*(name(n) for n in self.names)) if self.names else self.template


def _literal(text: str) -> str:
    """``text`` as it stands inside an :class:`OptionError` template (braces doubled)."""
    return text.replace("{", "{{").replace("}", "}}")


def _is_int(v) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def check_option(opt: Option, value):
    """``value`` if ``opt`` takes it, else :class:`OptionError` naming the option and what it takes."""
    if opt.type is bool:
        ok = isinstance(value, bool) or type(value).__name__ == "bool_"
        what = "True or False"
    elif opt.type is int:
        ok = _is_int(value) or (opt.name == "min_samples" and value is None)
        what = "a whole number"
    elif opt.type is float:
        if opt.choices and isinstance(value, str) and value not in opt.choices:
            try:   # the command line gives a number as its text
                value = float(value)
            except ValueError:
                pass
        ok = (isinstance(value, numbers.Real) and not isinstance(value, bool)) or (opt.choices is not None
                                                                                  and value in opt.choices)
        what = "a number" + "".join(f" or {c}" for c in opt.choices or ())
    else:
        ok = isinstance(value, str) and (opt.choices is None or value in opt.choices)
        what = "one of " + ", ".join(opt.choices) if opt.choices else "a string"
    if not ok:
        raise OptionError("{} must be " + _literal(f"{what}, not {value!r}"), opt.name)
    if opt.minimum is not None and value is not None and value < opt.minimum:
        raise OptionError("{} must be at least " + _literal(f"{opt.minimum:g}, not {value!r}"), opt.name)
    return value


def pipeline_config(values: dict) -> PipelineConfig:
    """The :class:`PipelineConfig` of option values (keyword -> value; a missing one takes its default).

    Every value is checked (:func:`check_option`), then the ranges that span options. Raises
    :class:`OptionError` naming the options; an unknown keyword is an OptionError too.
    """
    unknown = sorted(set(values) - set(BY_NAME))
    if unknown:
        raise OptionError(f"unknown option(s) {', '.join(unknown)}; the options are {', '.join(sorted(BY_NAME))}")
    per: dict[str, dict] = {s: {} for s in SECTIONS}
    own = {"seed": BY_NAME["seed"].default, "sensor": BY_NAME["sensor"].default}
    profile = None
    if values.get("sensor") is not None:
        import os

        from .sensors import load_profile

        if isinstance(values["sensor"], os.PathLike):   # a profile file's path
            values = {**values, "sensor": os.fspath(values["sensor"])}
        try:
            profile = load_profile(check_option(BY_NAME["sensor"], values["sensor"]))
        except ConfigError as e:   # the message names the file; the option is named too
            raise OptionError("{}: " + _literal(str(e)), "sensor") from None
    sensor_defaults = {}
    if profile is not None:
        from .sensors import ground_defaults, segment_defaults

        sensor_defaults = {**segment_defaults(profile), **ground_defaults(profile)}
        per["ground"]["n_rings"] = sensor_defaults.pop("n_rings")   # no option sets it
    for opt in OPTIONS:
        if opt.name in SENSOR_OPTIONS and values.get(opt.name) is None:
            v = sensor_defaults.get(opt.field, opt.default)
        else:
            v = check_option(opt, values[opt.name]) if opt.name in values else opt.default
        if opt.section:
            per[opt.section][opt.field] = v
        else:
            own[opt.name] = v
    ground, crop, seg, sample = (SECTIONS[s](**kw) for s, kw in per.items())
    if ground.sensor_height != "auto" and not ground.sensor_height > 0:
        raise OptionError("{} must be positive or auto", "sensor_height")
    if not ground.mount_tolerance >= 0:
        raise OptionError("{} must be at least 0", "mount_tolerance")
    if seg.radius <= 0:
        raise OptionError("{} must be positive", "radius")
    if min(seg.adaptive_radius, seg.adaptive_z_radius, seg.adaptive_reach_range) <= 0:
        raise OptionError("{}, {} and {} must be positive", "xy_reach", "z_reach", "reach_range")
    if seg.adaptive_max_scale < 1:
        raise OptionError("{} must be at least 1", "max_reach_scale")
    if crop.max_range <= crop.min_range:
        raise OptionError("{} must be larger than {}", "max_range", "min_range")
    if sample.n_points < 1:
        raise OptionError("{} must be at least 1", "n_points")
    if profile is not None and own["sensor"] != BY_NAME["sensor"].default:
        from dataclasses import replace

        from .sensors import context_defaults

        return PipelineConfig(ground=ground, crop=crop, segment=seg, sample=sample,
                              context=replace(_context_config(), **context_defaults(profile)), **own)
    return PipelineConfig(ground=ground, crop=crop, segment=seg, sample=sample, **own)


def option_values(cfg: PipelineConfig) -> dict:
    """keyword -> value of every option in ``cfg`` (the inverse of :func:`pipeline_config`)."""
    return {o.name: getattr(getattr(cfg, o.section) if o.section else cfg, o.field) for o in OPTIONS}
