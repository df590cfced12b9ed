"""Shared machinery of the commands: pipeline options, and the batch loop over scans
(:mod:`delis.batch`, which the Python API runs too) in the command line's wording.

Top level imports only click and the standard library (start-up time); numpy and the
pipeline come in when a command runs.
"""

from __future__ import annotations

import os
import sys
from typing import Callable

import click

from ..batch import Batch as _Batch
from ..batch import class_counts, item_name, load_scan, scan_outputs  # noqa: F401 - the commands import them here
from ..batch import scan_items as _scan_items
from ..errors import ConfigError


def default(cls, name):
    """The documented default of a config dataclass field (the one place defaults live)."""
    import dataclasses

    return {f.name: f for f in dataclasses.fields(cls)}[name].default


def segment_options(f: Callable) -> Callable:
    """Decorator: every pipeline option of :data:`delis.config.OPTIONS`, under its keyword (the
    command gets ``z_cut=...``, what ``Detector(**options)`` takes), its default shown in --help."""
    from ..config import OPTIONS, SENSOR_OPTIONS

    for opt in reversed(OPTIONS):
        if opt.choices and opt.type is float:
            kind = dict(type=_NumberOr(opt.choices))
        elif opt.choices:
            kind = dict(type=click.Choice(list(opt.choices)))
        elif opt.type is bool:
            kind = {}
        elif opt.minimum is not None:
            kind = dict(type=click.IntRange(min=opt.minimum))
        else:
            kind = dict(type=opt.type)
        if opt.name in SENSOR_OPTIONS:   # None: the --sensor profile's (a flag given wins)
            f = click.option(opt.flag, opt.name, default=None,
                             help=f"{opt.help}  [default: {opt.default:g} for --sensor hdl64, else the sensor's]",
                             **kind)(f)
            continue
        f = click.option(opt.flag, opt.name, default=opt.default, show_default=True, help=opt.help, **kind)(f)
    return f


class _NumberOr(click.ParamType):
    """A number, or one of a few words (``--sensor-height auto|<m>``)."""

    def __init__(self, words):
        self.words = tuple(words)
        self.name = "|".join(self.words) + "|NUMBER"

    def convert(self, value, param, ctx):
        if value in self.words or isinstance(value, float):
            return value
        try:
            return float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number nor {' or '.join(self.words)}", param, ctx)


def flag_of(name: str) -> str:
    """The command line's flag of an option keyword (``z_cut`` -> ``--z-cut``)."""
    return "--" + name.replace("_", "-")


def pipeline_config(**opts):
    """The keyword arguments of :func:`segment_options` -> :class:`delis.config.PipelineConfig`;
    an option's fault is a ConfigError that names its flag."""
    from ..config import OptionError
    from ..config import pipeline_config as make

    try:
        return make(opts)
    except OptionError as e:
        raise ConfigError(e.worded(flag_of)) from None


def batch_options(f: Callable) -> Callable:
    """Decorator: --overwrite, --skip-existing, --keep-going (see :class:`Batch`)."""
    f = click.option("--keep-going", is_flag=True, help="On a bad input, report it and go on; exit 1 at the end.")(f)
    f = click.option("--skip-existing", is_flag=True, help="Skip inputs whose output already exists.")(f)
    f = click.option("--overwrite", is_flag=True, help="Replace outputs that already exist.")(f)
    return f


def jobs_option(note: str = "", default_note: str = "") -> Callable:
    """Decorator: ``--jobs/-j N``, local worker processes, 0 = every core (default 1), as every
    command that has it declares it; ``note`` says what the workers do, ``default_note`` adds to
    the default. The command gets ``jobs`` (None when not given: one process)."""
    def deco(f: Callable) -> Callable:
        return click.option("--jobs", "-j", type=click.IntRange(min=0), default=None,
                            help=f"Local worker processes{note}; 0 = every core [default: 1{default_note}].")(f)

    return deco


def parallel_options(f: Callable) -> Callable:
    """Decorator: --jobs, --executor, --ray-address (see :class:`Batch` and :mod:`delis.parallel`)."""
    f = click.option("--ray-address", default=None, metavar="HOST:PORT",
                     help="With --executor ray: the head of a running Ray cluster (ray start --head); "
                          "without it a local Ray instance is started.")(f)
    f = click.option("--executor", type=click.Choice(["local", "ray"]), default="local", show_default=True,
                     help="Where the scans are processed: local worker processes (--jobs) or a Ray cluster "
                          "(pip install 'delis[ray]'). Outputs are the same either way.")(f)
    f = jobs_option("",
                    "; with --executor ray every CPU of the cluster")(f)
    return f


def classifier_options(f: Callable) -> Callable:
    """Decorator: the classifier's options, shared by ``classify`` and ``run``."""
    f = click.option("--kitti-misc/--no-kitti-misc", default=True, show_default=True,
                     help="Write the Misc clusters to the KITTI <frame>.txt too, or leave them out (only Car, "
                          "Pedestrian and Cyclist lines; the npz and the JSON Lines keep them all).")(f)
    f = click.option("--min-score", type=click.FloatRange(0, 1), default=0.0, show_default=True,
                     help="Leave clusters scoring below this out of the KITTI .txt (the npz keeps them all).")(f)
    f = click.option("--misc-bias", type=float, default=None,
                     help="Added to the Misc logit (a prior against false alarms) "
                          "[default: the model's; bundled: 1.0, with the shape model and without].")(f)
    f = click.option("--shape-model/--no-shape-model", default=True, show_default=True,
                     help="Combine the PointNet with the bundled shape model (gradient-boosted trees on each "
                          "cluster's size, shape and context), or classify with the PointNet alone. With --model, "
                          "the bundled trees (trained beside the bundled PointNet) are combined with that "
                          "model too, and the summary says so, unless the checkpoint names its own trees in "
                          "meta['shape_model'] (a file beside it, or 'none').")(f)
    f = click.option("--complete-boxes/--fitted-boxes", default=True, show_default=True,
                     help="Grow Car/Pedestrian/Cyclist boxes to their class's typical size away from the sensor "
                          "(the box written to the npz and the .txt), or keep the boxes fitted to the points.")(f)
    f = click.option("--threads", type=click.IntRange(min=1), default=None,
                     help="Torch CPU threads per process [default: 1; use --jobs for more cores].")(f)
    f = click.option("--model", "model_path", type=click.Path(dir_okay=False), default=None,
                     help="Model checkpoint (default: the bundled delis/classify/weights/delis_pointnet.pt).")(f)
    return f


#: Why ``--out -`` is refused rather than streamed: the npz is a zip of arrays that classify, view and
#: eval read by name from a folder (eval matches frames by file name), a pipe holds one scan, and
#: standard output already carries the JSON Lines. A folder chains every command, for any number of scans.
CHAIN_HINT = ("chain the commands through a folder: delis segment SCAN --out segs/ --no-jsonl && "
              "delis classify segs/*.npz --out preds/ (or delis run SCAN --out preds/ in one pass)")


def refuse_stdout(out, what: str = "--out") -> None:
    """``--out -`` (or ``-`` as an npz input): one line saying how to chain through a folder."""
    from ..errors import ConfigError

    if out is not None and os.fspath(out) == "-":
        raise ConfigError(f"{what} - : delis writes folders of <frame>.npz, not a stream; {CHAIN_HINT}")


def warn(msg: str) -> None:
    click.echo(f"delis: warning: {msg}", err=True)


class InProcess:
    """A task that hands its payload on unchanged: for a batch whose work all happens in
    ``write`` (in this process), e.g. ``delis view``."""

    def setup(self) -> None:
        pass

    def __call__(self, payload):
        return payload


class Batch(_Batch):
    """:class:`delis.batch.Batch` with the command line's wording: its messages through click,
    --overwrite with --skip-existing a usage error, and :meth:`finish` (the summary, exit 1 when an
    item failed)."""

    def __init__(self, overwrite: bool, skip_existing: bool, keep_going: bool, jobs: int | None = None,
                 executor: str = "local", ray_address: str | None = None):
        if overwrite and skip_existing:
            raise click.UsageError("--overwrite and --skip-existing exclude each other")
        super().__init__(overwrite, skip_existing, keep_going, jobs, executor, ray_address)

    def say(self, msg: str) -> None:
        click.echo(msg, err=True)

    def finish(self, what: str = "scans") -> None:
        click.echo(self.summary(), err=True)
        if self.failed:
            sys.exit(1)


def frame_option(f: Callable) -> Callable:
    """Decorator: --frame NAME, the frame id of a single scan (standard input is ``stdin`` otherwise)."""
    return click.option("--frame", "frame", default=None, metavar="NAME",
                        help="Frame id for a single input scan, e.g. one read from standard input (-), "
                             "which is named 'stdin' otherwise; names <out>/NAME.npz and the JSON Lines.")(f)


def topic_option(f: Callable) -> Callable:
    """Decorator: --topic NAME, the PointCloud2 topic read from a ROS bag (see :mod:`delis.io.rosbag`)."""
    return click.option("--topic", "topic", default=None, metavar="NAME",
                        help="ROS bag input (.bag, .mcap, ROS 2 bag folder): the sensor_msgs/PointCloud2 topic "
                             "to read, one scan per message [default: the bag's only PointCloud2 topic].")(f)


def scan_items(inputs, frame: str | None = None, topic: str | None = None) -> list:
    """:func:`delis.batch.scan_items`, a misuse of --frame, --topic or - being a usage error."""
    return _scan_items(inputs, frame, topic, usage_error=click.UsageError)
