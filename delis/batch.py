"""Batches of scans with the output rules of the commands, for the command line and the Python API.

``delis segment``, ``classify`` and ``run`` (:mod:`delis.cli`) and :meth:`delis.Detector.run` go
through this module: the same items, tasks, writers and checks, so that ``Detector().run(inputs,
out=DIR)`` writes the very files ``delis run INPUTS --out DIR`` writes. No click here (the API
must not need it); the command line adds its flags' wording (:mod:`delis.cli._common`).

Top level imports only the standard library: numpy and the pipeline come in when a batch runs.
"""

from __future__ import annotations

import os
import sys
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Callable, Iterable

from .errors import ConfigError, DelisError, OutputExistsError


def _say(msg: str) -> None:
    """A line on stderr (the command line writes the same lines through click)."""
    sys.stderr.write(msg + "\n")
    sys.stderr.flush()


def _warn(msg: str) -> None:
    warnings.warn(msg, stacklevel=3)


# -- the items of a batch of scans ------------------------------------------------------------

def scan_items(inputs, frame: str | None = None, topic: str | None = None, usage_error=ConfigError) -> list:
    """(dataset, index) for every scan of every input; the scans themselves are read later.

    ``frame`` renames the one scan of a single-scan input (``--frame``); ``topic`` is a ROS
    bag's PointCloud2 topic (``--topic``). A misuse of them is ``usage_error(message)`` (the
    command line's is click's UsageError).
    """
    from .io.readers import open_inputs

    inputs = [os.fspath(p) for p in inputs]
    if inputs.count("-") > 1:
        raise usage_error("- (standard input) is given twice; it holds one scan")
    datasets = open_inputs(inputs, topic)
    if topic is not None and not any(ds.kind == "ROS bag" for ds in datasets):
        raise usage_error("--topic picks a ROS bag's topic, and no input is a ROS bag")
    for ds in datasets:
        ds.read_labels = False   # inference: points and calib; the labels are read where they are used
    items = [(ds, i) for ds in datasets for i in range(len(ds))]
    if frame is not None:
        if len(items) != 1:
            raise usage_error(f"--frame names a single scan; the input holds {len(items)}")
        if not frame or os.sep in frame or frame in (".", ".."):
            raise usage_error(f"--frame {frame!r}: not a usable file name")
        ds, i = items[0]
        ds.frames = list(ds.frames)
        ds.frames[i] = frame
    return items


def load_scan(item):
    """The scan of a (dataset, index) item, under the frame id the dataset lists for it."""
    ds, i = item
    scan = ds[i]
    scan.frame = ds.frames[i]
    if scan.path and os.path.isfile(scan.path):
        # the npz keeps where its scan is, for `delis view` run from anywhere (made absolute here,
        # where the inputs were named, not in a worker, whose folder may differ)
        scan.path = os.path.abspath(scan.path)
    return scan


def scan_outputs(out: str | None) -> Callable:
    """``outputs(item)`` for a scan command: ``[<out>/<frame>.npz]``, or nothing without an out folder."""
    def outputs(item):
        ds, i = item
        return [os.path.join(out, f"{ds.frames[i]}.npz")] if out else []

    return outputs


def item_name(item) -> str:
    ds, i = item
    return ds.path_of(i) if hasattr(ds, "path_of") else f"{ds.root}[{i}]"


def class_counts(segments) -> dict[str, int]:
    """{class: clusters} of classified segments, {"clusters": K} of unclassified ones (batch summary)."""
    if segments.class_ids is None:
        return {"clusters": len(segments)}
    out: dict[str, int] = {}
    for k in segments.class_ids:
        c = str(segments.class_names[k])
        out[c] = out.get(c, 0) + 1
    return out


def check_model(model_path, model_bytes: bytes | None = None) -> None:
    """A missing model file, or a missing torch to run a checkpoint, is found before any work
    starts (ModelError, DependencyError; torch is not imported here)."""
    from .errors import MODEL_NEEDS_TORCH, MODEL_NOTE, ModelError, require_torch

    if model_path is None:
        return
    if model_bytes is None and not os.path.isfile(model_path):
        raise ModelError("model file not found", model_path)
    require_torch(MODEL_NEEDS_TORCH, model_path, note=MODEL_NOTE, load=False)


# -- the per-item work (picklable: it runs in worker processes and on Ray) --------------------

class SegmentTask:
    """The per-scan work of ``delis segment`` (picklable; runs in a worker): Scan -> Segments,
    through the Python API's :class:`~delis.api.Detector` (``Detector().segment(scan)`` is what
    this writes)."""

    def __init__(self, det):
        self.det = det

    def setup(self) -> None:
        pass

    def __call__(self, scan):
        return self.det.segment(scan)


class ClassifyTask:
    """Classify Segments with a model loaded once per worker: the Python API's
    :class:`~delis.api.Detector` (``Detector().classify(segments)``). Picklable as the Detector is
    (without its loaded model, with its checkpoint's bytes), so Ray workers on other machines need
    not see the model's path."""

    def __init__(self, det):
        self.det = det

    def setup(self) -> None:
        self.det.load()

    def __call__(self, segs):
        return self.det.classify(segs)


class RunTask(ClassifyTask):
    """The per-scan work of ``delis run``: Scan -> classified Segments (``Detector().detect(scan)``)."""

    def __call__(self, scan):
        return self.det.detect(scan)


def classified_writer(out, jsonl, overwrite: bool, min_score: float, kitti_misc: bool = True, warn=_warn):
    """``write(item, segs)`` for classify and run: npz (+ KITTI .txt with a calib) under ``out``,
    JSON Lines to the text stream ``jsonl`` (None: none). ``warn(message)`` says, once a batch,
    that scans without a calib get no .txt."""
    from .io.writers import write_classified, write_jsonl

    no_calib = []

    def write(item, segs):
        if out:
            write_classified(segs, out, overwrite=overwrite, min_score=min_score, misc=kitti_misc)
            if segs.calib is None and not no_calib:
                warn(f"{segs.source}: no calib, so no KITTI {segs.frame}.txt, only the npz (said once for "
                     f"every scan without calib in this batch)")
            if segs.calib is None:
                no_calib.append(segs.frame)
        if jsonl is not None:
            write_jsonl(segs.records(), jsonl)
        return class_counts(segs)

    return write


# -- the batch loop ---------------------------------------------------------------------------

class DeferInterrupt:
    """Hold Ctrl-C back while one item's outputs are written, so an item has all of its files
    (npz and .txt) or none; the KeyboardInterrupt comes right after."""

    def __enter__(self):
        import signal
        import threading

        self._old, self._hit = None, False
        if threading.current_thread() is threading.main_thread():
            def handler(signum, frame):
                self._hit = True

            self._old = signal.signal(signal.SIGINT, handler)
        return self

    def __exit__(self, *exc):
        import signal

        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
        if self._hit and exc[0] is None:
            raise KeyboardInterrupt
        return False


class _Chain:
    """``second(first(payload))`` as one task (a two-stage batch run in one process)."""

    def __init__(self, first, second):
        self.first, self.second = first, second

    def setup(self) -> None:
        self.first.setup()

    def __call__(self, payload):
        return self.second(self.first(payload))


@dataclass
class BatchReport:
    """What a batch did: items ``done``, ``skipped`` (output exists), ``failed`` (their names; only
    with ``keep_going``), clusters per class (``classes``), wall time ``seconds``, ``workers``;
    ``summary`` is the line ``delis run`` ends with on stderr."""

    done: int = 0
    skipped: int = 0
    failed: list[str] = field(default_factory=list)
    classes: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    workers: int = 1
    summary: str = ""


class Batch:
    """Runs a command's per-item work with the output rules every command shares.

    ``Batch(overwrite, skip_existing, keep_going, jobs=None, executor="local", ray_address=None)``;
    :meth:`run` does the work, :meth:`summary` says what it did.

    Before anything is read or written, every item's outputs (``outputs(item)``) are checked:
    two items that would write the same file stop the batch (OutputExistsError), existing
    outputs are refused unless ``overwrite``, or skipped with ``skip_existing``. Then each item
    is read (``load(item) -> payload``), processed by ``task`` (see
    :mod:`delis.parallel`: here, in ``jobs`` worker processes or on Ray) and its result written
    here by ``write(item, result) -> {class: clusters}``, in input order (``load`` runs here or
    in the worker, see :class:`delis.parallel.ProcessExecutor`). A :class:`DelisError`
    stops the batch, or with ``keep_going`` is reported and counted. After Ctrl-C, nothing more
    is written and the count of finished items is reported.
    """

    def __init__(self, overwrite: bool, skip_existing: bool, keep_going: bool, jobs: int | None = None,
                 executor: str = "local", ray_address: str | None = None):
        if overwrite and skip_existing:
            raise ConfigError("overwrite and skip_existing exclude each other")
        self.overwrite, self.skip_existing, self.keep_going = overwrite, skip_existing, keep_going
        self.jobs, self.executor, self.ray_address = jobs, executor, ray_address
        self.failed: list[str] = []
        self.done = self.skipped = 0
        self.classes: dict[str, int] = {}
        self.seconds = 0.0
        self.workers = 1

    def say(self, msg: str) -> None:
        """A line on stderr: an item's error with ``keep_going``, an interruption."""
        _say(msg)

    def _plan(self, items: list, name: Callable, outputs: Callable) -> list:
        """The items to process, after the duplicate and existing-output checks (nothing written yet)."""
        claimed: dict[str, str] = {}
        for item in items:
            for o in outputs(item):
                key = os.path.abspath(o)
                if key in claimed:
                    raise OutputExistsError(f"{name(item)} would write the same output as {claimed[key]} "
                                            f"(same frame id in two inputs); nothing was written", o)
                claimed[key] = name(item)
        todo = []
        for item in items:
            outs = outputs(item)
            existing = next((o for o in outs if os.path.exists(o)), None) if not self.overwrite else None
            if existing is None:
                todo.append(item)
            elif self.skip_existing:
                self.skipped += 1
            else:
                self._fail(name(item), OutputExistsError("output exists; pass --overwrite to replace it, or "
                                                         "--skip-existing to skip it", existing))
        return todo

    def _fail(self, who: str, e: DelisError) -> None:
        if e.path is None:
            e.path = who
        from .errors import OutputError

        if not self.keep_going or isinstance(e, OutputError):  # an unwritable --out fails every item alike
            raise e
        self.failed.append(who)
        self.say(f"delis: error: {e}")

    def run(self, items: Iterable, name: Callable, outputs: Callable, load: Callable, task, write: Callable,
            what: str = "scans", post=None) -> None:
        """Process ``items`` (see the class docstring). ``post``, when given, is a second stage run
        here on each result before it is written: an object with ``setup()`` (called once the
        workers have their first items, so that its start-up overlaps their work) and
        ``__call__(result) -> result``."""
        import time

        from .parallel import make_executor, show_warnings
        from .progress import progress

        t0 = time.perf_counter()
        self.what = what
        items = list(items)
        todo = self._plan(items, name, outputs)

        ex = None
        try:
            # one item (e.g. a scan on standard input, which a worker process cannot read) needs no workers
            jobs = 1 if len(todo) == 1 and self.executor == "local" else self.jobs
            if jobs == 1 and post is not None:
                post.setup()
                task, post = _Chain(task, post), None
            ex = make_executor(task, jobs, self.executor, self.ray_address) if todo else None
            self.workers = ex.workers if ex is not None else 1
            bar = progress(total=len(todo), unit="scan" if what == "scans" else "file", leave=False)
            try:
                started = post.setup if post is not None else None
                for item, outcome in zip(todo, ex.map(load, todo, started) if ex is not None else ()):
                    show_warnings(outcome)
                    if outcome.error is None and post is not None:
                        try:
                            outcome.result = post(outcome.result)
                        except DelisError as e:
                            outcome.error = e
                        except ImportError:
                            raise
                        except Exception as e:  # noqa: BLE001 - a bug on one item, as in a worker
                            from .parallel import _internal_error

                            outcome.error = _internal_error(e)
                    if outcome.error is not None:
                        self._fail(name(item), outcome.error)
                    else:
                        with DeferInterrupt():   # an item's files and its count, or neither
                            try:
                                counts = write(item, outcome.result) or {}
                            except DelisError as e:
                                self._fail(name(item), e)
                            else:
                                self.done += 1
                                for c, n in counts.items():
                                    self.classes[c] = self.classes.get(c, 0) + n
                    bar.update(1)
            finally:
                bar.close()
        except DelisError as e:
            from .errors import ConfigError, ModelError, OutputError

            if len(todo) > 1 and ex is not None and not isinstance(e, (ConfigError, ModelError, OutputError)):
                # a bad item stopped the batch: what was done, and how to go on
                e.delis_note = (f"delis: stopped: {self.done} of {len(todo)} {what} finished and written; "
                                f"rerun with --skip-existing to do the rest (--keep-going goes past bad inputs)")
            raise
        except KeyboardInterrupt as e:
            if ex is not None:
                ex.close(cancel=True)
                ex = None
            self.say(f"delis: interrupted: {self.done} of {len(todo)} {what} finished and written "
                     f"(no partial file); rerun with --skip-existing to do the rest")
            e.delis_reported = True   # the CLI adds no "Aborted."
            raise
        finally:
            if ex is not None:
                ex.close()
            self.seconds = time.perf_counter() - t0

    def summary(self) -> str:
        """One line: done, skipped, failed; clusters per class; time and rate."""
        what = getattr(self, "what", "scans")
        parts = [f"{self.done} {what} done", f"{self.skipped} skipped (output exists)", f"{len(self.failed)} failed"]
        line = "delis: " + ", ".join(parts)
        if self.classes:
            total = sum(self.classes.values())
            from .classes import CLASSES as order
            names = sorted((c for c in self.classes if c != "clusters"),
                           key=lambda c: (order.index(c) if c in order else len(order), c))
            per = ", ".join(f"{c} {self.classes[c]}" for c in names)
            line += f"; {total} clusters" + (f" ({per})" if per else "")
        hz = self.done / self.seconds if self.seconds > 0 else 0.0
        line += f"; {self.seconds:.1f} s, {hz:.2f} {what}/s"
        if self.workers > 1:
            line += f" on {self.workers} workers"
        return line

    def report(self) -> BatchReport:
        return BatchReport(self.done, self.skipped, list(self.failed), dict(self.classes), self.seconds,
                           self.workers, self.summary())


def run_scans(det, items: list, batch: Batch, out: str | None, jsonl=None, min_score: float = 0.0,
              kitti_misc: bool = True, mcap_path: str | os.PathLike | None = None, warn=_warn) -> None:
    """The work of ``delis run`` (and :meth:`delis.Detector.run`): every scan of ``items``
    (:func:`scan_items`) detected by ``det`` and written under ``out`` (npz, KITTI .txt), as JSON
    Lines to the text stream ``jsonl`` and, with ``mcap_path``, to an MCAP. ``det`` is not changed."""
    from .parallel import local_workers

    overwrite = batch.overwrite
    outputs = scan_outputs(out)
    if local_workers(batch.jobs, batch.executor) and det.backend == "torch":
        # a checkpoint that needs torch: local workers segment (the bulk of the work); this process
        # classifies (about 12 ms a scan) and writes. Its import of torch and the model load overlap
        # the workers' first scans, and the workers need no torch at all. The same functions run in
        # the same order: the same bytes.
        task, post = SegmentTask(det), ClassifyTask(det)
    else:
        # one process, Ray, or local workers with the bundled model, which runs in numpy (no torch
        # to import, the model loads in milliseconds): every worker segments and classifies, and
        # this process only writes
        task, post = RunTask(det), None
    write_files = classified_writer(out, jsonl, overwrite, min_score, kitti_misc, warn)
    with detections_mcap(mcap_path, overwrite, min_score) as mcap:

        def write(item, segs):
            if mcap is not None:
                add_to_mcap(mcap, item, segs)
            return write_files(item, segs)

        batch.run(items, item_name, outputs, load_scan, task, write, post=post)


# -- the detections MCAP (--mcap of run and track) ---------------------------------------------

def scan_stamp(item) -> tuple[int | None, str | None]:
    """(stamp in ns, sensor frame id) of a (dataset, index) item, for the detections MCAP: a ROS
    bag's message stamp and PointCloud2 ``frame_id``, a raw drive's Velodyne timestamp (the
    dataset's ``stamps_ns``); None where the input has none (the MCAP then places the scan 0.1 s
    after the one before it, in the frame ``velodyne``)."""
    ds, i = item
    stamps = getattr(ds, "stamps_ns", None)
    return (stamps[i] if stamps else None), getattr(ds, "sensor_frame", None)


def add_to_mcap(mcap, item, segs, track_ids=None) -> None:
    """One scan's Segments into the :class:`~delis.io.mcap_out.DetectionsMcap` ``mcap``, at the
    item's stamp and in its sensor frame (:func:`scan_stamp`)."""
    stamp, frame_id = scan_stamp(item)
    mcap.add(segs, stamp, track_ids, frame_id=frame_id)


@contextmanager
def detections_mcap(path, overwrite: bool, min_score: float = 0.0):
    """The :class:`~delis.io.mcap_out.DetectionsMcap` of ``--mcap`` (None without ``path``), for
    the body of a batch. An existing ``path`` is refused here, before any work, unless
    ``overwrite``. The file is written to a temporary name and moved into place when the body
    ends, also after an error or Ctrl-C (it then holds the scans written so far); a batch that
    stops before its first scan is written leaves nothing (and an old file as it was)."""
    if path is None:
        yield None
        return
    from .io.mcap_out import DetectionsMcap

    mcap = DetectionsMcap(path, overwrite=overwrite, min_score=min_score)
    try:
        yield mcap
    except BaseException:
        if mcap.scans:
            mcap.close()
        else:
            mcap.abort()
        raise
    mcap.close()
