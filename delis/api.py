"""The Python surface of delis, for notebooks and other programs.

>>> import delis
>>> scan = delis.read_scan("kitti/object/training/velodyne/000076.bin")   # .bin .pcd .ply .npy, roots ...
>>> det = delis.Detector(radius=0.35)            # the pipeline options of `delis run`, same defaults
>>> objects = det.detect(scan)                   # Segments: clusters with class, score and box
>>> objects.records()[0]                         # the JSON Lines dicts `delis run` prints
>>> objects.to_kitti()                           # KITTI label objects (camera frame), as the .txt holds

``Detector().detect(points)`` goes through the very functions ``delis run`` calls (the commands
call this class), so its result is what ``delis run`` writes for the same scan.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Iterator

import numpy as np

from .errors import InputError
from .io.base import Calib, Scan
from .io.segments import Segments

__all__ = ["Detector", "read_scan", "scans"]


def read_scan(path: str | os.PathLike, frame: str | int | None = None, *, index: int | None = None) -> Scan:
    """Read one scan, from any input the command line takes.

    path: a scan file (KITTI ``.bin``, ``.pcd``, ``.ply``, ``.npy``; a ``.bin`` inside an object
        root's ``velodyne/`` brings its calib and labels), or a KITTI object root, raw drive,
        sequence or directory of scans together with ``frame`` or ``index``.
    frame: the frame id: ``"000076"``, or the KITTI number as an int (``76``: the frame whose id
        ends in that number, ``000076`` in an object root, ``..._0000000076`` in a raw drive).
    index: the scan's position within ``path`` instead (0 = the first, -1 = the last).
    One of them is needed when ``path`` holds more than one scan (see :func:`scans` to go through
    them all).

    Returns a :class:`~delis.io.base.Scan`: ``points`` (N, 4) float32 x y z intensity in the
    Velodyne frame, and ``calib``, ``gt_boxes``, ``gt_types`` where the input has them.
    Raises :class:`~delis.errors.InputError` naming the file and the fault.
    """
    from .io.readers import open_input

    spec = os.fspath(path)
    if frame is not None and index is not None:
        raise TypeError("read_scan() takes frame= or index=, not both")
    if index is not None and (isinstance(index, bool) or not isinstance(index, (int, np.integer))):
        raise TypeError(f"read_scan(): index must be an int (a position), not {index!r}")
    if frame is not None and (isinstance(frame, bool) or not isinstance(frame, (str, int, np.integer))):
        raise TypeError(f"read_scan(): frame must be a frame id (str) or a KITTI number (int), not {frame!r}")
    ds = open_input(spec)
    if frame is None and index is None:
        if len(ds) != 1:
            raise InputError(f"holds {len(ds)} scans; pick one with frame= (e.g. {ds.frames[0]!r}) or index=, or "
                             "go through them with delis.scans()", spec)
        return ds[0]
    if index is not None:
        if not -len(ds) <= index < len(ds):
            raise InputError(f"index {index} out of range: it holds {len(ds)} scans", spec)
        return ds[int(index)]
    if isinstance(frame, (int, np.integer)):
        import re

        hits = [i for i, f in enumerate(ds.frames) if (m := re.search(r"(\d+)$", f)) and int(m.group(1)) == frame]
        if len(hits) != 1:
            some = f"{', '.join(ds.frames[:5])}{', ...' if len(ds) > 5 else ''}"
            raise InputError(f"no frame numbered {int(frame)} (it holds {some})" if not hits else
                             f"{len(hits)} frames are numbered {int(frame)} ({', '.join(ds.frames[i] for i in hits[:5])}"
                             f"); pick one by its id", spec)
        return ds[hits[0]]
    if frame not in ds.frames:
        raise InputError(f"no frame {frame!r} (it holds {', '.join(ds.frames[:5])}"
                         f"{', ...' if len(ds) > 5 else ''})", spec)
    return ds[ds.frames.index(frame)]


def scans(*inputs: str | os.PathLike) -> Iterator[Scan]:
    """Every scan of every input (what the command line takes), read lazily one at a time."""
    from .io.readers import iter_scans

    yield from iter_scans([os.fspath(p) for p in inputs])


class Detector:
    """Segment and classify scans, as ``delis segment``, ``classify`` and ``run`` do.

    model: a checkpoint path, or None for the bundled model. It is loaded once, on the first
        :meth:`classify` or :meth:`detect` (segmenting alone never loads torch).
    threads: torch CPU threads (None: 1, as ``delis run``; the scores' last bits depend on the
        thread count; the bundled model runs in numpy, on one thread). misc_bias: added to the
        Misc logit (None: the model's own). shape_model: combine the PointNet with the bundled
        shape model (True, ``--shape-model``, default), with the one at a path, or not (False).
        complete_boxes: grow Car/Pedestrian/Cyclist boxes to their class's size away from the
        sensor (``--complete-boxes``, default) or keep the fitted ones.
    **options: the pipeline options of ``delis segment``/``run`` under their flag names
        (``method="hdbscan"``, ``radius=0.3``, ``ground="z"``, ``z_cut=-1.6``, ``camera_fov=True``,
        ``seed=0`` ...), with the same defaults (:data:`delis.config.OPTIONS`); see :attr:`options`.
        A value the option does not take, or an unknown name, is a :class:`delis.config.OptionError`
        (a ConfigError, ValueError and TypeError) naming the option and what it takes, raised here.

    Attributes: ``config`` (the :class:`~delis.config.PipelineConfig` the options make),
    ``options`` (every option's value), ``classifier`` (the loaded model), ``backend`` (``"numpy"``
    or ``"torch"``, known before the model loads). A Detector pickles without its loaded model and
    with its checkpoint's bytes, so worker processes and Ray workers elsewhere load their own.
    """

    def __init__(self, model: str | os.PathLike | None = None, *, threads: int | None = None,
                 misc_bias: float | None = None, complete_boxes: bool = True,
                 shape_model: bool | str | os.PathLike = True, **options):
        from .config import BY_NAME, OptionError, option_values, pipeline_config

        unknown = sorted(set(options) - set(BY_NAME))
        if unknown:
            raise OptionError(f"Detector() got unknown option(s) {', '.join(unknown)}; the options are "
                              f"{', '.join(sorted(BY_NAME))}")
        self.config = pipeline_config(options)
        self.model = None if model is None else os.fspath(model)
        self.threads, self.misc_bias, self.complete_boxes = threads, misc_bias, bool(complete_boxes)
        self.shape_model = shape_model if isinstance(shape_model, bool) else os.fspath(shape_model)
        self.options = option_values(self.config)   # the sensor's defaults filled in
        self._given = {k: (os.fspath(v) if isinstance(v, os.PathLike) else v) for k, v in options.items()
                       if v is not None and v != BY_NAME[k].default}
        self._classifier = None
        self._model_bytes: bytes | None = None   # the checkpoint's bytes, in a copy unpickled elsewhere

    @property
    def classifier(self):
        """The :class:`~delis.classify.classifier.Classifier`, loaded on first use and kept."""
        if self._classifier is None:
            from .classify.classifier import Classifier

            # one torch thread unless told otherwise, as the command line: the float rounding of the
            # network depends on the thread count, and detect() must equal what `delis run` writes
            self._classifier = Classifier(self.model, threads=self.threads or 1, misc_bias=self.misc_bias,
                                          shape_model=self.shape_model, data=self._model_bytes)
        return self._classifier

    @property
    def backend(self) -> str:
        """What :meth:`classify` runs the network on, known before the model is loaded: ``"numpy"``
        (the bundled model's export: no torch import, it loads in milliseconds) or ``"torch"``
        (any other checkpoint: torch is imported and the checkpoint read on the first classify)."""
        if self._classifier is not None:
            return self._classifier.backend
        from .classify.numpy_net import bundled_export_ok

        return "numpy" if self.model is None and bundled_export_ok() else "torch"

    def load(self) -> "Detector":
        """Load the model now (else it is loaded by the first :meth:`classify`); returns self."""
        _ = self.classifier  # the property loads it
        return self

    def __getstate__(self) -> dict:
        """Pickled (for worker processes and Ray) without the loaded model, which each process
        loads for itself, but with a checkpoint's bytes: a worker on another machine need not see
        the path."""
        state = dict(self.__dict__)
        state["_classifier"] = None
        if self.model is not None and state["_model_bytes"] is None:
            from .errors import ModelError

            try:
                with open(self.model, "rb") as f:
                    state["_model_bytes"] = f.read()
            except OSError as e:
                raise ModelError(f"cannot read the model: {e.strerror}", self.model) from None
        return state

    def segment(self, points, calib: Calib | None = None, frame: str = "") -> Segments:
        """Ground removal, crop and segmentation of one scan -> :class:`~delis.io.segments.Segments`.

        points: a :class:`~delis.io.base.Scan` (its calib and frame id travel with it), a path
            (read with :func:`read_scan`), or an array (N, 3) or (N, 4) of x y z [intensity] in the
            Velodyne frame (metres); ``calib`` and ``frame`` then go with it.
        Returns labels (N,) per input point (-1 = none) and, per cluster, centroids (K, 3),
        n_points (K,), boxes (K, 7) ``x y z l w h yaw`` and the resampled points (K, 128, 3).
        """
        from .pipeline import segment_scan

        return segment_scan(_as_scan(points, calib, frame), self.config)

    def classify(self, segments: Segments) -> Segments:
        """Name every cluster: a copy of ``segments`` with ``class_names`` (C,), ``class_ids`` (K,),
        ``scores`` (K,), ``class_scores`` (K, C) and, with ``complete_boxes``, completed ``boxes``
        (the fitted ones in ``fitted_boxes``). ``segments`` itself is left as it was."""
        from .pipeline import classify_segments

        return classify_segments(dataclasses.replace(segments), self.classifier, complete=self.complete_boxes)

    def detect(self, points, calib: Calib | None = None, frame: str = "") -> Segments:
        """:meth:`segment` then :meth:`classify`: exactly what ``delis run`` writes for the scan."""
        from .pipeline import detect

        return detect(_as_scan(points, calib, frame), self.config, self.classifier, complete=self.complete_boxes)

    def run(self, inputs, out: str | os.PathLike | None = None, *, jsonl=None, min_score: float = 0.0,
            kitti_misc: bool = True, overwrite: bool = False, skip_existing: bool = False, keep_going: bool = False,
            jobs: int | None = None, executor: str = "local", ray_address: str | None = None,
            frame: str | None = None, topic: str | None = None, mcap: str | os.PathLike | None = None):
        """Detect every scan of ``inputs`` and write what ``delis run INPUTS --out OUT`` writes: the
        same batch (:func:`delis.batch.run_scans`), writers and checks, so the same bytes.

        inputs: one input or a list of them, anything the command line takes (scan files, globs,
            folders, KITTI roots, drives, sequences, ROS bags with ``topic``).
        out: the folder of ``<frame>.npz`` and, where the scan has a calib, ``<frame>.txt`` (KITTI
            labels; clusters scoring under ``min_score`` left out, and the Misc ones unless
            ``kitti_misc``: ``--min-score``, ``--no-kitti-misc``).
        jsonl: None (no JSON Lines), a text stream (``sys.stdout``, an open file: the lines ``delis
            run`` prints, scan by scan), or a path: the whole batch's JSON Lines in one file, written
            when the batch ends (all of it or nothing; an existing file is replaced only with
            ``overwrite``). mcap: also write an MCAP (``--mcap``, ``pip install 'delis[mcap]'``).
        overwrite, skip_existing, keep_going, jobs, executor, ray_address, frame: as the flags of
            ``delis run`` (existing outputs are refused unless ``overwrite`` or skipped with
            ``skip_existing``; ``keep_going`` reports a bad input on stderr and goes on).

        Returns a :class:`~delis.batch.BatchReport` (``done``, ``skipped``, ``failed``, ``classes``,
        ``summary``). Raises the :class:`~delis.errors.DelisError` that stops the batch (naming the
        file), e.g. :class:`~delis.errors.OutputExistsError`. The Detector is not changed (its
        model is loaded, as by :meth:`detect`).
        """
        from .batch import Batch, check_model, run_scans, scan_items
        from .errors import ConfigError

        if isinstance(inputs, (str, os.PathLike)):
            inputs = [inputs]
        out = None if out is None else os.fspath(out)
        if out is None and jsonl is None and mcap is None:
            raise ConfigError("run(): nothing to write: give out=, jsonl= or mcap=")
        if self._classifier is None:
            check_model(self.model, self._model_bytes)
        batch = Batch(overwrite, skip_existing, keep_going, jobs, executor, ray_address)
        items = scan_items(list(inputs), frame, topic)

        def go(stream):
            run_scans(self, items, batch, out, stream, min_score, kitti_misc, mcap)

        if jsonl is None or hasattr(jsonl, "write"):
            go(jsonl)
        else:
            from .io.writers import atomic_write

            atomic_write(jsonl, go, overwrite=overwrite, mode="w")
        return batch.report()

    def __repr__(self) -> str:
        parts = [f"model={self.model!r}" if self.model else "model=None (bundled)"]
        parts += [f"{k}={v!r}" for k, v in self._given.items()]
        if self.threads is not None:
            parts.append(f"threads={self.threads}")
        if self.misc_bias is not None:
            parts.append(f"misc_bias={self.misc_bias}")
        if not self.complete_boxes:
            parts.append("complete_boxes=False")
        if self.shape_model is not True:
            parts.append(f"shape_model={self.shape_model!r}")
        return f"Detector({', '.join(parts)})"


def _as_scan(points, calib: Calib | None, frame: str) -> Scan:
    if isinstance(points, Scan):
        if calib is not None or frame:
            return dataclasses.replace(points, calib=calib or points.calib, frame=frame or points.frame)
        return points
    if isinstance(points, (str, os.PathLike)):
        s = read_scan(points)
        if s.path and os.path.isfile(s.path):
            s.path = os.path.abspath(s.path)   # as `delis run` keeps it in the npz (delis.batch.load_scan)
        return dataclasses.replace(s, calib=calib or s.calib, frame=frame or s.frame)
    a = np.asarray(points)
    if a.ndim != 2 or a.shape[1] not in (3, 4) or a.dtype.kind not in "iuf":
        raise ValueError(f"points: expected an (N, 3) or (N, 4) array of numbers, got {a.shape} {a.dtype}")
    if len(a) == 0:
        raise InputError("empty scan (0 points)", frame or None)
    pts = np.zeros((len(a), 4), np.float32)
    pts[:, :a.shape[1]] = a
    return Scan(frame, frame or "<array>", pts, calib=calib)
