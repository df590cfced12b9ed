"""--jobs on `delis eval`: the same report as --jobs 1, on real KITTI frames."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import KITTI, OBJECT_ROOT, SEQUENCE, need
from delis.cli import main

DRIVE = KITTI / "raw" / "2011_09_26" / "2011_09_26_drive_0001_sync"


def cli(argv, capsys):
    """Run the CLI in this process; returns (exit code, stdout, stderr)."""
    code = 0
    try:
        main([str(a) for a in argv])
    except SystemExit as e:
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


def small_drive(tmp: Path, n: int) -> Path:
    """The real raw drive with its first ``n`` scans: links under ``tmp`` (nothing is copied)."""
    need(DRIVE)
    pytest.importorskip("pykitti")
    drive = tmp / DRIVE.parent.name / DRIVE.name
    for sub in ("velodyne_points/data", "oxts/data"):
        (drive / sub).mkdir(parents=True)
        for f in sorted((DRIVE / sub).iterdir())[:n]:
            (drive / sub / f.name).symlink_to(f)
    for f in ("oxts/timestamps.txt", "oxts/dataformat.txt", "velodyne_points/timestamps.txt", "tracklet_labels.xml"):
        (drive / f).symlink_to(DRIVE / f)
    for f in DRIVE.parent.glob("calib_*.txt"):
        (drive.parent / f.name).symlink_to(f)
    return drive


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
    """{name: (ground truth, predictions)}: `delis run` outputs (npz with classes, KITTI .txt) for the
    real object frames and 4 scans of the raw drive, `delis segment` npz for the SemanticKITTI frames."""
    pytest.importorskip("torch")
    tmp = tmp_path_factory.mktemp("jobs_eval")
    sets = {"object": (need(OBJECT_ROOT), "run"), "semantic": (need(SEQUENCE), "segment")}
    if DRIVE.is_dir():
        sets["raw"] = (small_drive(tmp / "raw", 4), "run")
    out = {}
    for name, (gt, cmd) in sets.items():
        pred = tmp / f"pred_{name}"
        try:
            main([cmd, str(gt), "--out", str(pred), "--no-jsonl"])
        except SystemExit as e:
            assert not e.code, e.code
        out[name] = (gt, pred)
    return out


@pytest.mark.parametrize("name", ["object", "semantic", "raw"])
def test_eval_with_jobs_prints_the_report_of_one_job(predictions, name, capsys):
    if name not in predictions:
        pytest.skip(f"the raw drive is not at {DRIVE}")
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
