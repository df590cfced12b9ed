"""Shared fixtures and paths: the real KITTI data beside the repo, and small synthetic scans.

The tests sit in folders by purpose (stages/, classifier/, inputs/, commands/, api/, evaluation/,
experiments/, tracking/); each imports what it shares from here (``from conftest import ...``;
pyproject puts tests/ on the path). Two markers, declared in pyproject.toml:

- ``realdata``: the test reads ``../shared`` (the real KITTI data). It calls :func:`need`, which
  skips, saying why, where the data is absent, and fails a test that reads the data unmarked, so
  ``pytest -m "not realdata"`` is exactly what a fresh clone without the data runs.
- ``slow``: the test takes over about a second here (a subprocess per command, a tiny training
  run, a whole drive). ``pytest -m "not slow"`` is the quick loop, under a minute on two cores.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_data"
SHARED = REPO.parent / "shared"
KITTI = SHARED / "kitti"
OBJECT_ROOT = KITTI / "object" / "training"
SEQUENCE = KITTI / "semantic" / "sequences" / "00"
RAW_DRIVE = KITTI / "raw" / "2011_09_26" / "2011_09_26_drive_0001_sync"

_current: list[pytest.Item] = []


@pytest.fixture(autouse=True)
def _current_test(request):
    """Remember the running test, so that :func:`need` can check its markers."""
    _current.append(request.node)
    yield
    _current.pop()


def delis(*args, cwd=None) -> tuple[int, str, str]:
    """Run ``python -m delis ARGS`` (arguments str()-ed) in a new process: (exit code, stdout, stderr)."""
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "delis", *map(str, args)], capture_output=True, text=True, cwd=cwd)
    return p.returncode, p.stdout, p.stderr


def read_mcap(path: Path) -> list[tuple[int, dict]]:
    """(log time, SceneUpdate) of every message of a detections MCAP, in file order; its one schema
    is foxglove.SceneUpdate."""
    import json

    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        assert [s.name for s in reader.get_summary().schemas.values()] == ["foxglove.SceneUpdate"]
        return [(m.log_time, json.loads(m.data)) for _, _, m in reader.iter_messages()]


def need(path: Path) -> Path:
    """Skip the test, saying why, when the shared real data is not beside the repo.

    A test that reads ``../shared`` must carry the ``realdata`` marker: one that does not fails
    here, so the marker cannot drift from what the tests read."""
    if _current and _current[-1].get_closest_marker("realdata") is None:
        pytest.fail(f"{_current[-1].nodeid} reads the shared data ({path}) but is not marked "
                    "@pytest.mark.realdata", pytrace=False)
    if not path.exists():
        pytest.skip(f"real KITTI data not found at {path} (the shared/ folder beside the repo)")
    return path


def small_drive(tmp: Path, n: int) -> Path:
    """The real raw drive with its first ``n`` scans, as links under ``tmp`` (nothing is copied):
    ``tmp/<date>/<drive>`` with its oxts, timestamps, tracklets and the date's calib files."""
    need(RAW_DRIVE)
    pytest.importorskip("pykitti")
    drive = tmp / RAW_DRIVE.parent.name / RAW_DRIVE.name
    for sub in ("velodyne_points/data", "oxts/data"):
        (drive / sub).mkdir(parents=True)
        for f in sorted((RAW_DRIVE / sub).iterdir())[:n]:
            (drive / sub / f.name).symlink_to(f)
    for f in ("oxts/timestamps.txt", "oxts/dataformat.txt", "velodyne_points/timestamps.txt", "tracklet_labels.xml"):
        (drive / f).symlink_to(RAW_DRIVE / f)
    for f in RAW_DRIVE.parent.glob("calib_*.txt"):
        (drive.parent / f.name).symlink_to(f)
    return drive


@pytest.fixture
def object_root() -> Path:
    return need(OBJECT_ROOT)


@pytest.fixture
def sequence() -> Path:
    return need(SEQUENCE)


def scattered_splinters(seed: int) -> np.ndarray:
    """(N, 3) float64: 120 clumps of 1-30 points from 2 to 45 m out (the adaptive reach grows past
    its reach_range), many of them splinters within reach of one or more larger clumps."""
    rng = np.random.default_rng(seed)
    parts = []
    for _ in range(120):
        r, a = rng.uniform(2, 45), rng.uniform(-np.pi, np.pi)
        c = np.array([r * np.cos(a), r * np.sin(a), rng.uniform(-1.5, 1.0)])
        parts.append(c + rng.normal(0, rng.uniform(0.02, 0.3), (int(rng.integers(1, 30)), 3)))
    return np.concatenate(parts)


def synthetic_scan(seed: int = 0) -> np.ndarray:
    """(N, 4) float32: a flat road at z = -1.73 and three separated boxes of points on it."""
    rng = np.random.default_rng(seed)
    road = np.c_[rng.uniform(-30, 30, (20000, 2)), np.full(20000, -1.73) + rng.normal(0, 0.01, 20000)]
    objs = []
    for cx, cy, l, w, h in [(8, 3, 4.0, 1.8, 1.5), (12, -4, 0.6, 0.6, 1.7), (-10, 6, 4.5, 1.9, 1.6)]:
        n = 1500
        p = rng.uniform(-0.5, 0.5, (n, 3)) * [l, w, h] + [cx, cy, -1.73 + h / 2 + 0.05]
        objs.append(p)
    pts = np.concatenate([road] + objs)
    refl = rng.uniform(0, 1, len(pts))
    return np.c_[pts, refl].astype(np.float32)


def tiny_checkpoint(path: Path) -> str:
    """Save an untrained tiny PointNet with settled batch-norm statistics to ``path`` (a .pt; torch
    is imported here, so only tests that have it call this): its outputs are arbitrary but
    deterministic, which is all the plumbing tests need."""
    import torch

    from delis.classes import CLASSES
    from delis.classify.checkpoint import save_checkpoint
    from delis.classify.pointnet import PointNet, PointNetConfig

    torch.manual_seed(0)
    m = PointNet(PointNetConfig(width=0.125))
    m.train()
    with torch.no_grad():
        for _ in range(3):
            m(torch.randn(16, 128, 3) * 0.5, torch.rand(16, 4) * 4)
    save_checkpoint(path, m.eval(), CLASSES, 128)
    return str(path)


def write_object_root(root: Path, scans: dict[str, np.ndarray], calib_text: str | None = None,
                      labels: dict[str, str] | None = None) -> Path:
    (root / "velodyne").mkdir(parents=True, exist_ok=True)
    for frame, pts in scans.items():
        pts.astype(np.float32).tofile(root / "velodyne" / f"{frame}.bin")
        if calib_text is not None:
            (root / "calib").mkdir(exist_ok=True)
            (root / "calib" / f"{frame}.txt").write_text(calib_text)
        if labels and frame in labels:
            (root / "label_2").mkdir(exist_ok=True)
            (root / "label_2" / f"{frame}.txt").write_text(labels[frame])
    return root


CALIB_TEXT = """P2: 7.070493e+02 0.0 6.040814e+02 4.575831e+01 0.0 7.070493e+02 1.805066e+02 -3.454157e-01 0.0 0.0 1.0 4.981016e-03
R0_rect: 9.999128e-01 1.009263e-02 -8.511932e-03 -1.012729e-02 9.999406e-01 -4.037671e-03 8.470675e-03 4.123522e-03 9.999556e-01
Tr_velo_to_cam: 6.927964e-03 -9.999722e-01 -2.757829e-03 -2.457729e-02 -1.162982e-03 2.749836e-03 -9.999955e-01 -6.127237e-02 9.999753e-01 6.931141e-03 -1.143899e-03 -3.321029e-01
"""


def unblock_fifo(fifo) -> None:
    """Let a reader blocked opening ``fifo`` go on (it then fails to read it: no scan comes of it)."""
    try:
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
    except OSError:   # no reader there (yet, or any more)
        pass
