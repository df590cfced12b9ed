"""Where the per-scan work of a batch runs: in this process, in local worker processes, or on Ray.

A batch is split in three (see :class:`delis.batch.Batch`):

* ``load(item) -> payload`` reads an input: in a local worker where the platform forks, in the
  driver (this process) otherwise, so that Ray workers need not see the input files;
* a *task* turns a payload into a result: a picklable object with ``setup()`` (called once per
  worker, before its first payload: load the model there) and ``__call__(payload) -> result``;
* optionally a second stage, ``post(result)``, runs in the driver on each result (``delis run``
  with local workers: the workers segment, the driver classifies, see :func:`local_workers`);
* the driver writes each result (files, JSON Lines) in input order.

Every executor runs the same task code on the same payloads, and all files are written by the
driver with the same writers, so the outputs do not depend on the executor or on the number of
workers. Workers never touch the output folder: with Ray on a cluster, the scans travel to the
workers and the results travel back to the machine that runs ``delis``.

:func:`make_executor` picks one:

* ``jobs == 1``: :class:`SerialExecutor`, in this process;
* ``jobs > 1`` (``0`` = every core): :class:`ProcessExecutor`, local worker processes;
* ``executor="ray"``: :class:`RayExecutor`, Ray actors (``pip install 'delis[ray]'``), on a
  local Ray instance or, with ``address``, on a cluster.

A :class:`~delis.errors.DelisError` raised by the task is returned with its item (the batch decides
whether to stop or go on); warnings the task raised are recorded in the worker and shown by the
driver. Workers ignore SIGINT: Ctrl-C reaches the driver, which stops them and writes nothing more.

:func:`map_in_order` is the same machinery for a loop whose results the driver merges rather than
writes one by one (``delis eval``'s frames, ``delis train``'s scans): a list of results in input
order, the first error raised.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Iterable, Iterator

from .errors import ConfigError, DelisError, ModelError

#: Payloads in flight per worker: enough to keep every worker busy while the driver waits for the
#: oldest result (results come back in input order), few enough that scans do not pile up in memory.
IN_FLIGHT_PER_WORKER = 3
#: At least this many in flight: while the driver starts its own stage (``delis run`` imports torch
#: and loads the model, about 2 s) the workers go on; a result is about 1 MB.
MIN_IN_FLIGHT = 32


def window_size(workers: int) -> int:
    return max(IN_FLIGHT_PER_WORKER * workers, MIN_IN_FLIGHT)


@dataclass
class Outcome:
    """What one payload gave: ``result``, or the :class:`DelisError` it raised; ``warnings`` are
    (message, category) pairs raised while it ran."""

    result: Any = None
    error: DelisError | None = None
    warnings: list = field(default_factory=list)


@dataclass
class Job:
    """One item on its way: a payload for the task, or the error its loading raised."""

    payload: Any = None
    error: DelisError | None = None


def cpu_count() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def resolve_jobs(jobs: int) -> int:
    """``--jobs``: 0 = every core, otherwise at least 1."""
    if jobs < 0:
        raise ConfigError("--jobs must be 0 (every core) or a positive number")
    return cpu_count() if jobs == 0 else jobs


def run_task(task, payload) -> Outcome:
    """Run ``task(payload)`` recording warnings; a DelisError becomes ``Outcome.error``.

    A :class:`ModelError` or :class:`ConfigError` is about the whole batch, not the item, and is
    raised (so a batch stops on it even with --keep-going).
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            out = Outcome(result=task(payload))
        except (ModelError, ConfigError):
            raise
        except DelisError as e:
            out = Outcome(error=e)
        except ImportError:   # the installation, not the item: stops the batch
            raise
        except Exception as e:  # noqa: BLE001 - a bug on one item: reported with it, --keep-going goes on
            out = Outcome(error=_internal_error(e))
    out.warnings = [(str(w.message), w.category) for w in caught]
    return out


def _internal_error(e: Exception) -> DelisError:
    """An unexpected exception as one line: its type, message and the innermost delis line."""
    import traceback

    from .errors import InternalError

    where = ""
    for fr in reversed(traceback.extract_tb(e.__traceback__)):
        if os.sep + "delis" + os.sep in fr.filename:
            where = f" at {os.path.basename(fr.filename)}:{fr.lineno}"
            break
    msg = str(e).splitlines()[0][:200] if str(e) else ""
    return InternalError(f"internal error {type(e).__name__}{where}: {msg} (a bug in delis: please report it "
                         f"with this input)")


def show_warnings(outcome: Outcome) -> None:
    """Re-issue in the driver the warnings a task raised in a worker."""
    for msg, cat in outcome.warnings:
        warnings.warn(msg, cat if isinstance(cat, type) and issubclass(cat, Warning) else UserWarning,
                      stacklevel=2)


def load_jobs(load, items) -> Iterator[Job]:
    """``load(item)`` for each item in this process; a DelisError it raises travels as the job's error."""
    for item in items:
        try:
            yield Job(payload=load(item))
        except DelisError as e:
            yield Job(error=e)
        except ImportError:   # the installation, not the item: stops the batch
            raise
        except Exception as e:  # noqa: BLE001 - a bug on one item: reported with it
            yield Job(error=_internal_error(e))


def load_and_run(task, load, item) -> Outcome:
    """Read an item and process it, in one place (a worker that reads its own inputs)."""
    try:
        payload = load(item)
    except DelisError as e:
        return Outcome(error=e)
    except ImportError:
        raise
    except Exception as e:  # noqa: BLE001 - a bug on one item: reported with it
        return Outcome(error=_internal_error(e))
    return run_task(task, payload)


class SerialExecutor:
    """Everything in this process: ``setup()`` once, then each item in turn."""

    name = "serial"
    workers = 1

    def __init__(self, task):
        self.task = task
        task.setup()

    def map(self, load, items, started=None) -> Iterator[Outcome]:
        """``task(load(item))`` for each item, in order."""
        if started is not None:
            started()
        for item in items:
            yield load_and_run(self.task, load, item)

    def close(self, cancel: bool = False) -> None:
        pass


# --- local processes -------------------------------------------------------------------------

_WORKER_TASK = None
_WORKER_LOAD = None     # with fork: the batch's load() and items, inherited by the workers,
_WORKER_ITEMS = None    # which then read their own inputs and get only an index


def _limit_threads() -> None:
    """One thread per worker for BLAS/OpenMP (the workers are the parallelism)."""
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[k] = "1"
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except Exception:  # pragma: no cover - threadpoolctl is optional
        pass


def _worker_init(task) -> None:
    import signal

    global _WORKER_TASK
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's to handle
    _limit_threads()
    from .heap import keep_freed_memory

    keep_freed_memory()   # a spawned worker starts with glibc's bounds (delis/heap.py)
    _WORKER_TASK = task


def _worker_task():
    task = _WORKER_TASK
    if not getattr(task, "_ready", False):
        task.setup()
        task._ready = True
    return task


def _worker_call(payload) -> Outcome:
    return run_task(_worker_task(), payload)


def _worker_call_index(index: int) -> Outcome:
    return load_and_run(_worker_task(), _WORKER_LOAD, _WORKER_ITEMS[index])


def _window(submit, jobs: Iterable[Job], size: int, started=None) -> Iterator[Outcome]:
    """Keep up to ``size`` jobs in flight; yield their outcomes in input order.

    ``submit(payload)`` returns a handle with ``.result()`` (blocking). ``started()``, when given,
    is called once the first jobs are on their way (work this process does meanwhile).
    """
    pending: deque = deque()
    it = iter(jobs)
    done = False
    first = True
    while True:
        while not done and len(pending) < size:
            try:
                job = next(it)
            except StopIteration:
                done = True
                break
            pending.append(job.error if job.error is not None else submit(job.payload))
        if first and started is not None:
            started()
        first = False
        if not pending:
            return
        head = pending.popleft()
        yield Outcome(error=head) if isinstance(head, DelisError) else head.result()


class ProcessExecutor:
    """``workers`` local processes, each with the task set up once.

    Where the platform forks (Linux), the task is set up here, before the workers start, and
    the workers inherit it (the model loaded once, its memory shared copy-on-write, no import of
    torch per worker); they also inherit the items and read their own inputs, so only an index
    goes to a worker and only the result comes back. Elsewhere (spawn: macOS, Windows) each
    worker sets the task up before its first payload, and this process reads the inputs.
    """

    name = "processes"

    def __init__(self, task, workers: int):
        import multiprocessing as mp

        self.workers = workers
        self.fork = fork = "fork" in mp.get_all_start_methods() and sys.platform != "darwin"
        ctx = mp.get_context("fork" if fork else "spawn")
        task.parallel = True
        if fork:
            task.setup()
            task._ready = True
        self.ctx, self.task, self.pool = ctx, task, None

    def _start(self, initargs) -> None:
        from concurrent.futures import ProcessPoolExecutor

        with warnings.catch_warnings():
            # fork while helper threads (tqdm's monitor) may be alive: the workers touch none of them
            warnings.simplefilter("ignore", DeprecationWarning)
            self.pool = ProcessPoolExecutor(self.workers, mp_context=self.ctx, initializer=_worker_init,
                                            initargs=initargs)

    def map(self, load, items, started=None) -> Iterator[Outcome]:
        """``task(load(item))`` for each item in the workers; outcomes in input order."""
        from concurrent.futures.process import BrokenProcessPool

        global _WORKER_LOAD, _WORKER_ITEMS
        items = list(items)
        size = window_size(self.workers)
        if self.fork:
            _WORKER_LOAD, _WORKER_ITEMS = load, items
            self._start((self.task,))
            jobs = (Job(payload=i) for i in range(len(items)))
            submit = lambda i: self.pool.submit(_worker_call_index, i)  # noqa: E731
        else:
            self._start((self.task,))
            jobs = load_jobs(load, items)
            submit = lambda p: self.pool.submit(_worker_call, p)  # noqa: E731
        try:
            yield from _window(submit, jobs, size, started)
        except BrokenProcessPool:
            raise DelisError("a worker process died (out of memory?); rerun with --skip-existing to go on, "
                             "or with fewer --jobs") from None

    def close(self, cancel: bool = False) -> None:
        global _WORKER_LOAD, _WORKER_ITEMS
        _WORKER_LOAD = _WORKER_ITEMS = None
        if self.pool is None:
            return
        # Ctrl-C: drop what has not started; the scans at hand (one a worker) finish and their results
        # are dropped (the driver writes nothing more). Terminating the workers instead can leave the
        # pool's result pipe with half a message, on which its manager thread then waits for ever.
        shutdown_pool(self.pool, cancel)


def shutdown_pool(pool, cancel: bool, patience: float = 2.0) -> None:
    """``pool.shutdown(wait=True, cancel_futures=cancel)``, also after a Ctrl-C that came while the
    first ``submit`` was starting the pool's manager thread: shutdown then says "cannot join thread
    before it is started" (a traceback instead of the one-line Ctrl-C message). The thread is
    on its way, so wait for it; were it never started, stop the workers, since nothing else will."""
    import time

    for _ in range(max(1, int(patience / 0.01))):
        try:
            pool.shutdown(wait=True, cancel_futures=cancel)
            return
        except RuntimeError as e:
            if "before it is started" not in str(e):
                raise
            time.sleep(0.01)
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.terminate()


# --- Ray ---------------------------------------------------------------------------------------

class _RayWorker:
    """A Ray actor body: the task, set up once, then called per payload."""

    def __init__(self, task):
        _limit_threads()
        task.parallel = True
        task.setup()
        self.task = task

    def call(self, payload) -> Outcome:
        return run_task(self.task, payload)


class _RayHandle:
    def __init__(self, ref):
        self.ref = ref

    def result(self) -> Outcome:
        import ray

        try:
            return ray.get(self.ref)
        except ray.exceptions.RayActorError as e:
            raise DelisError(f"a Ray worker died: {str(e).splitlines()[0][:200]}") from None
        except ray.exceptions.RayTaskError as e:
            cause = getattr(e, "cause", None)
            if isinstance(cause, DelisError):
                raise cause from None
            raise


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """Raise ConfigError at once when nothing listens at a ``HOST:PORT`` (or ``ray://HOST:PORT``)
    Ray address; ``ray.init`` would retry for minutes, logging as it goes."""
    import socket

    hostport = address.split("://", 1)[1] if "://" in address else address
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        if address == "auto":
            return
        raise ConfigError(f"--ray-address {address}: expected HOST:PORT (the head's, from ray start --head)")
    try:
        socket.create_connection((host.strip("[]") or "127.0.0.1", int(port)), timeout=timeout).close()
    except OSError as e:
        why = "timed out" if isinstance(e, socket.timeout) else (e.strerror or str(e))
        raise ConfigError(f"no Ray cluster at {address} ({why}); start one there with `ray start --head "
                          f"--port {port}`, or leave out --ray-address to run a local Ray") from None


class RayExecutor:
    """Ray actors, one CPU each: ``workers`` of them (0 = every CPU of the cluster).

    ``address`` None starts a local Ray instance (this machine's cores); ``HOST:PORT`` joins the
    cluster whose head listens there (``ray start --head --port PORT``); ``ray://HOST:10001``
    goes through the Ray client. Payloads (the scans as arrays) go to the actors through Ray's
    object store and the results come back to this process, which writes every file: the workers
    need delis installed (the same version), not the input or output folders.
    """

    name = "ray"

    def __init__(self, task, workers: int, address: str | None = None):
        if address is not None and "ray" not in sys.modules:
            _check_reachable(address)   # before Ray's import (seconds): fail fast where nothing listens
        try:
            import ray
        except ImportError:
            raise ConfigError("--executor ray needs Ray: pip install 'delis[ray]'") from None
        self._ray = ray
        self._owns = not ray.is_initialized()
        if self._owns:
            try:
                kw = dict(address=address, include_dashboard=False, log_to_driver=True,
                          logging_level="ERROR", configure_logging=True)
                if address is None:
                    kw["num_cpus"] = workers or cpu_count()
                ray.init(**kw)
            except (ConnectionError, RuntimeError, ValueError) as e:
                where = address or "a local instance"
                raise ConfigError(f"cannot start or reach Ray at {where}: {str(e).splitlines()[0][:200]}") from None
        if not workers:
            workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.workers = workers
        actor = ray.remote(num_cpus=1)(_RayWorker)
        self.actors = [actor.remote(task) for _ in range(workers)]
        self._next = 0

    def _submit(self, payload):
        # round robin: every scan costs about the same, and the results are taken in order anyway
        a = self.actors[self._next % len(self.actors)]
        self._next += 1
        return _RayHandle(a.call.remote(payload))

    def map(self, load, items, started=None) -> Iterator[Outcome]:
        """Items read here, processed by the actors; outcomes in input order."""
        yield from _window(self._submit, load_jobs(load, items), window_size(self.workers), started)

    def close(self, cancel: bool = False) -> None:
        for a in self.actors:
            try:
                self._ray.kill(a)
            except Exception:  # pragma: no cover - already gone
                pass
        self.actors = []
        if self._owns:
            self._ray.shutdown()


def _as_is(item):
    return item


def map_in_order(task, items, load=None, jobs: int | None = None, progress: dict | None = None) -> list:
    """``[task(load(item)) for item in items]``, here (``jobs`` 1 or None) or in ``jobs`` local
    worker processes (0 = every core), results in input order: the per-item loop of a command
    whose results are merged in the driver (``delis eval``'s frames, ``delis train``'s scans).

    ``task`` is as for the executors (``setup()``, ``__call__(payload)``); ``load`` (default: the
    item itself) runs in the worker where the platform forks, here otherwise (see
    :class:`ProcessExecutor`). The first :class:`DelisError` in input order is raised here (as the
    serial loop would), warnings raised in a worker are shown here, and on an error or Ctrl-C the
    workers are stopped before it propagates (they ignore SIGINT themselves). ``progress``: tqdm
    keywords for a bar over all items (shown only on a terminal, :mod:`delis.progress`); None, no bar.
    """
    items = list(items)
    ex = make_executor(task, 1 if len(items) <= 1 else jobs)
    bar = None
    if progress is not None:
        from .progress import progress as _progress

        bar = _progress(total=len(items), leave=False, **progress)
    out, ok = [], False
    try:
        for outcome in ex.map(load or _as_is, items):
            show_warnings(outcome)
            if outcome.error is not None:
                raise outcome.error
            out.append(outcome.result)
            if bar is not None:
                bar.update(1)
        ok = True
    finally:
        if bar is not None:
            bar.close()
        ex.close(cancel=not ok)
    return out


def local_workers(jobs: int | None, executor: str = "local") -> bool:
    """True when ``--jobs``/``--executor`` mean more than one local worker process."""
    return executor == "local" and jobs is not None and resolve_jobs(jobs) > 1


def make_executor(task, jobs: int | None = None, executor: str = "local", address: str | None = None):
    """The executor for ``--jobs`` / ``--executor`` / ``--ray-address`` (see the module docstring).

    jobs None: 1 locally, every CPU of the cluster with Ray; 0: every core (every CPU with Ray).
    """
    if jobs is not None and jobs < 0:
        raise ConfigError("--jobs must be 0 (every core) or a positive number")
    if executor == "ray":
        return RayExecutor(task, jobs or 0, address)
    if address is not None:
        raise ConfigError("--ray-address needs --executor ray")
    n = resolve_jobs(1 if jobs is None else jobs)
    return SerialExecutor(task) if n == 1 else ProcessExecutor(task, n)
