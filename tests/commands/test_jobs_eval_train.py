"""--jobs on `delis eval` and on `delis train`'s data collection: the same report and the same
training set as --jobs 1, on real KITTI frames; Ctrl-C while the workers collect the data."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import OBJECT_ROOT, RAW_DRIVE as DRIVE, SEQUENCE, need, small_drive, unblock_fifo
from delis.cli import main



def cli(argv, capsys):
    """Run the CLI in this process; returns (exit code, stdout, stderr)."""
    code = 0
    try:
        main([str(a) for a in argv])
    except SystemExit as e:
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


def object_subset(tmp: Path, n: int) -> Path:
    """The real object frames, the first ``n`` of them: links under ``tmp``."""
    need(OBJECT_ROOT)
    root = tmp / "training"
    frames = sorted(p.stem for p in (OBJECT_ROOT / "velodyne").glob("*.bin"))[:n]
    for sub, ext in (("velodyne", ".bin"), ("calib", ".txt"), ("label_2", ".txt")):
        (root / sub).mkdir(parents=True)
        for f in frames:
            (root / sub / f"{f}{ext}").symlink_to(OBJECT_ROOT / sub / f"{f}{ext}")
    return root


@pytest.fixture(scope="module")
def predictions(tmp_path_factory):
    """{name: (ground truth, predictions) or the reason there are none}: `delis run` outputs (npz with
    classes, KITTI .txt) for the real object frames and 4 scans of the raw drive, `delis segment` npz
    for the SemanticKITTI frames."""
    import importlib.util

    tmp = tmp_path_factory.mktemp("jobs_eval")
    sets = {"object": (OBJECT_ROOT, "run"), "semantic": (SEQUENCE, "segment"), "raw": (DRIVE, "run")}
    out = {}
    for name, (gt, cmd) in sets.items():
        if not gt.exists():
            out[name] = f"real KITTI data not found at {gt} (the shared/ folder beside the repo)"
            continue
        if cmd == "run" and importlib.util.find_spec("torch") is None:
            out[name] = "torch is not installed (delis run classifies)"
            continue
        if name == "raw":
            if importlib.util.find_spec("pykitti") is None:
                out[name] = "pykitti is not installed (it reads raw drives)"
                continue
            gt = small_drive(tmp / "raw", 4)
        pred = tmp / f"pred_{name}"
        try:
            main([cmd, str(gt), "--out", str(pred), "--no-jsonl"])
        except SystemExit as e:
            assert not e.code, e.code
        out[name] = (gt, pred)
    return out


@pytest.mark.slow
@pytest.mark.realdata
@pytest.mark.parametrize("name", ["object", "semantic", "raw"])
def test_eval_with_jobs_prints_the_report_of_one_job(predictions, name, capsys):
    if isinstance(predictions[name], str):
        pytest.skip(predictions[name])
    gt, pred = predictions[name]
    runs = {}
    for jobs in ("1", "2"):
        for fmt in ([], ["--json"]):
            code, out, err = cli(["eval", "--gt", gt, "--pred", pred, "--jobs", jobs, *fmt], capsys)
            assert code == 0, err
            runs[jobs, bool(fmt)] = out
    assert runs["1", False] == runs["2", False]
    assert runs["1", True] == runs["2", True]
    rep = json.loads(runs["2", True])
    assert "segmentation" in rep
    assert ("classification" in rep) == ("ap" in rep) == (name != "semantic")   # `delis segment` there
    if name == "semantic":
        assert rep["segmentation"]["entropy"]["frames"] == 3
    assert "Segmentation:" in runs["2", False]
    code, _, err = cli(["eval", "--gt", gt, "--pred", pred, "--jobs", "-1"], capsys)
    assert code == 2 and "--jobs" in err


def _same_clusters(a, b) -> bool:
    return (len(a) == len(b) and all(np.array_equal(p, q) and p.dtype == q.dtype for p, q in zip(a.points, b.points))
            and np.array_equal(a.labels, b.labels) and list(a.groups) == list(b.groups)
            and list(a.kinds) == list(b.kinds))


@pytest.mark.slow
@pytest.mark.realdata
def test_training_data_with_jobs_is_the_data_of_one_job(tmp_path):
    from delis.train.dataset import load_data, scan_rng

    root = object_subset(tmp_path, 4)
    need(SEQUENCE)
    rng = np.random.default_rng(0)
    cut = tmp_path / "cut.npz"          # a cluster file between the two scan inputs: order kept
    np.savez(cut, points=rng.normal(size=(5, 32, 3)).astype(np.float32), label=np.arange(5) % 4)
    specs = [root, cut, SEQUENCE]
    # few background segments per scan, so that each scan draws which to keep
    one = load_data(specs, background=True, max_background=4, seed=3, progress=False)
    two = load_data(specs, background=True, max_background=4, seed=3, progress=False, jobs=2)
    assert _same_clusters(one, two)
    kinds = list(one.kinds)
    assert kinds.count("cluster") == 5 and kinds.count("background") > 20 and kinds.count("gt") > 20
    first_cut = kinds.index("cluster")
    assert all(g.startswith(str(root)) for g in one.groups[:first_cut])
    assert all(g.startswith(str(SEQUENCE)) for g in one.groups[first_cut + 5:])
    # each scan has its own generator: another seed draws other background segments, the same objects
    other = load_data(specs, background=True, max_background=4, seed=4, progress=False, jobs=2)
    assert not _same_clusters(one, other)
    gt = lambda s: s.subset(np.flatnonzero(s.kinds == "gt"))  # noqa: E731
    assert _same_clusters(gt(one), gt(other))
    a, b = scan_rng(3, (0, 0, 1)), scan_rng(3, (0, 0, 1))
    assert a.integers(1 << 30) == b.integers(1 << 30) != scan_rng(3, (0, 0, 2)).integers(1 << 30)


@pytest.mark.slow
@pytest.mark.realdata
def test_train_with_jobs_trains_on_the_same_data_to_the_same_weights(tmp_path, capsys):
    torch = pytest.importorskip("torch")
    from delis.classify.checkpoint import read_checkpoint

    need(OBJECT_ROOT)
    runs = {}
    for jobs in ("1", "2"):
        out = tmp_path / f"m{jobs}.pt"
        code, stdout, err = cli(["train", OBJECT_ROOT, "--background", "--out", out, "--epochs", "1",
                                 "--threads", "1", "--jobs", jobs], capsys)
        assert code == 0, err
        runs[jobs] = (err.splitlines()[0], json.loads(stdout), read_checkpoint(out))
    assert runs["1"][0] == runs["2"][0] and runs["1"][0].startswith("delis: training on ")   # same objects
    assert runs["1"][1] == runs["2"][1]
    w1, w2 = runs["1"][2]["state_dict"], runs["2"][2]["state_dict"]
    assert w1.keys() == w2.keys() and all(torch.equal(w1[k], w2[k]) for k in w1)


def _children(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return []


def _ignores_sigint(pid: str) -> bool:
    """True once process ``pid`` ignores SIGINT (a worker after its initializer ran)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigIgn:"):
                return bool(int(line.split()[1], 16) & (1 << (signal.SIGINT - 1)))
    except (OSError, ValueError):
        pass
    return False


@pytest.mark.slow
@pytest.mark.realdata
def test_ctrl_c_while_workers_collect_the_training_data(tmp_path):
    """Ctrl-C (to the whole process group, as a terminal sends it) while 2 workers segment the raw
    drive's scans: one message, no traceback from the workers, exit 130, no checkpoint.

    Issue 21, item 13: it waited 0.3 s, and now and then Ctrl-C came too early (a worker not yet
    ignoring it) or too late. Now it waits for signs of progress: both workers ignore SIGINT, and
    the drive's last scan is a named pipe, whose reader waits until the test opens it (after
    Ctrl-C), so the collection cannot end first."""
    drive = small_drive(tmp_path, 6)
    if not Path(f"/proc/{os.getpid()}/task/{os.getpid()}/children").exists():
        pytest.skip("needs /proc/PID/task/PID/children to see the workers start")
    fifo = sorted((drive / "velodyne_points" / "data").iterdir())[-1]
    fifo.unlink()
    os.mkfifo(fifo)
    out = tmp_path / "m.pt"
    p = subprocess.Popen([sys.executable, "-m", "delis", "train", str(drive), "--background", "--jobs", "2",
                          "--epochs", "1", "--out", str(out)], stderr=subprocess.PIPE, stdout=subprocess.PIPE,
                         text=True, start_new_session=True)
    try:
        deadline = time.time() + 60
        while time.time() < deadline and p.poll() is None and not (
                len(_children(p.pid)) >= 2 and all(_ignores_sigint(c) for c in _children(p.pid))):
            time.sleep(0.02)
        assert len(_children(p.pid)) >= 2, "the workers did not start"
        os.killpg(p.pid, signal.SIGINT)
        while p.poll() is None and time.time() < deadline:
            unblock_fifo(fifo)   # a reader waiting on the pipe goes on
            time.sleep(0.05)
        stdout, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:   # hung: leave no process behind
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    assert err.strip() == "delis: interrupted while collecting the training data; nothing saved", err
    assert stdout == "" and not out.exists()


class _StartingPool:
    """A process pool Ctrl-C caught as its first submit() started the manager thread: shutdown says
    "cannot join thread before it is started" until the thread is up (``starts`` calls later)."""

    def __init__(self, starts: int | None):
        self.starts, self.calls, self.terminated = starts, [], []
        self._processes = {1: self, 2: self}

    def shutdown(self, wait=True, cancel_futures=False):
        self.calls.append(cancel_futures)
        if self.starts is None or len(self.calls) <= self.starts:
            raise RuntimeError("cannot join thread before it is started")

    def terminate(self):
        self.terminated.append(True)


def test_ctrl_c_as_the_pool_starts_still_shuts_it_down():
    """The full suite's `delis train --jobs 2` Ctrl-C test once exited 1 with a traceback from
    ProcessPoolExecutor.shutdown (the SIGINT came inside the first submit()); closing now waits for
    the thread, and stops the workers itself were it never to start."""
    from delis.parallel import ProcessExecutor, shutdown_pool

    ex = ProcessExecutor.__new__(ProcessExecutor)
    ex.pool = pool = _StartingPool(starts=3)
    ex.close(cancel=True)
    assert pool.calls == [True] * 4 and pool.terminated == []
    pool = _StartingPool(starts=None)
    shutdown_pool(pool, cancel=True, patience=0.05)
    assert len(pool.calls) == 5 and pool.terminated == [True, True]

    class Other(_StartingPool):
        def shutdown(self, wait=True, cancel_futures=False):
            raise RuntimeError("something else")

    ex.pool = Other(0)
    with pytest.raises(RuntimeError, match="something else"):
        ex.close()
