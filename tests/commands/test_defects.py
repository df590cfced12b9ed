"""The defects of issue 11 that a new user hit, one test each (each failed before its fix)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import CALIB_TEXT, delis, synthetic_scan, write_object_root
from delis.cli import cli

from conftest import REPO

SAMPLE = REPO / "sample_data"


def _gt_as_predictions(root: Path, pred: Path) -> Path:
    """Every label of ``root`` given back as a detection with a distinct score."""
    from delis.io.kitti import format_label, read_label

    pred.mkdir(parents=True, exist_ok=True)
    n = 0
    for f in sorted((root / "label_2").glob("*.txt")):
        objs = []
        for o in read_label(f):
            if o.type != "DontCare":
                objs.append(replace(o, score=0.99 - 0.01 * n))
                n += 1
        (pred / f.name).write_text(format_label(objs))
    return pred


def _root_of_five(tmp_path: Path) -> Path:
    """5 synthetic frames with a calib and one Car label each."""
    car = "Car 0.00 0 0.00 500.0 150.0 700.0 250.0 1.50 1.80 4.00 3.0 1.70 8.0 0.0\n"
    scans = {f"{i:06d}": synthetic_scan(i) for i in range(5)}
    return write_object_root(tmp_path / "root", scans, CALIB_TEXT, {f: car for f in scans})


# --- 3: inference does not parse labels ---------------------------------------------------------

@pytest.mark.slow
def test_inference_does_not_need_the_labels_to_parse(tmp_path):
    root = _root_of_five(tmp_path)
    _gt_as_predictions(root, tmp_path / "pred")
    (root / "label_2" / "000001.txt").write_text("Car 0 0 oops\n")
    for cmd in ("segment", "run"):
        code, _, err = delis(cmd, root, "--out", tmp_path / cmd, "--no-jsonl")
        assert code == 0, err
        assert len(list((tmp_path / cmd).glob("*.npz"))) == 5
    # where the labels are used, the broken line is still an error naming the file and line
    code, _, err = delis("eval", "--gt", root, "--pred", tmp_path / "pred")
    assert code == 2 and "000001.txt" in err and "line 1" in err


# --- 4: --plots refuses to overwrite ------------------------------------------------------------

@pytest.mark.slow
def test_plots_do_not_overwrite_pictures_silently(tmp_path):
    pytest.importorskip("matplotlib")
    pred = _gt_as_predictions(SAMPLE, tmp_path / "pred")
    plots = tmp_path / "plots"
    code, _, err = delis("eval", "--gt", SAMPLE, "--pred", pred, "--plots", plots)
    assert code == 0, err
    pngs = {p.name: p.stat().st_mtime_ns for p in plots.glob("*.png")}
    assert "bev_000000.png" in pngs and "pr_Car_standard.png" in pngs
    code, _, err = delis("eval", "--gt", SAMPLE, "--pred", pred, "--plots", plots)
    assert code == 3 and "exists" in err and "--overwrite" in err and ".png" in err
    assert {p.name: p.stat().st_mtime_ns for p in plots.glob("*.png")} == pngs
    code, _, err = delis("eval", "--gt", SAMPLE, "--pred", pred, "--plots", plots, "--overwrite")
    assert code == 0, err


# --- 5: no ground truth is said as such -----------------------------------------------------------

@pytest.mark.slow
def test_eval_says_when_the_ground_truth_is_missing(tmp_path):
    scans = {f"{i:06d}": synthetic_scan(i) for i in range(2)}
    root = write_object_root(tmp_path / "root", scans, CALIB_TEXT)     # velodyne/ and calib/, no label_2/
    assert delis("segment", root, "--out", tmp_path / "segs", "--no-jsonl")[0] == 0
    code, _, err = delis("eval", "--gt", root, "--pred", tmp_path / "segs")
    assert code == 2 and "no ground truth" in err and "label_2" in err and str(root) in err
    assert "no predicted" not in err


# --- 6: best epoch, one count ----------------------------------------------------------------------

def _cluster_file(path: Path, n: int = 80) -> Path:
    rng = np.random.default_rng(0)
    labels = np.arange(n) % 4
    size = np.array([[4, 1.8, 1.5], [0.6, 0.6, 1.7], [1.8, 0.6, 1.7], [1, 1, 1]])[labels]
    pts = rng.uniform(-0.5, 0.5, (n, 64, 3)) * size[:, None, :]
    np.savez(path, points=pts.astype(np.float32), label=labels, class_names=np.array(["Car", "Pedestrian",
                                                                                      "Cyclist", "Misc"]))
    return path


@pytest.mark.slow
def test_train_reports_the_same_best_epoch_on_stdout_and_stderr(tmp_path):
    pytest.importorskip("torch")
    data = _cluster_file(tmp_path / "c.npz")
    code, out, err = delis("train", data, "--out", tmp_path / "m.pt", "--epochs", "3", "--patience", "3",
                           "--threads", "1")
    assert code == 0, err
    best = json.loads(out)["best_epoch"]
    m = re.search(r"best epoch (\d+) of (\d+)", err)
    assert m and int(m.group(1)) == best and 1 <= best <= int(m.group(2)) == json.loads(out)["epochs_run"]
    from delis.classify.checkpoint import read_checkpoint

    assert read_checkpoint(tmp_path / "m.pt")["meta"]["best_epoch"] == best


# --- 7: progress bars only on a terminal ----------------------------------------------------------

@pytest.mark.slow
def test_no_progress_bars_when_stderr_is_not_a_terminal(tmp_path):
    bar = re.compile(r"\d+it/s|\d+/\d+ \[|\r|it/s|scan/s\]")
    code, out, err = delis("simulate", "--out", tmp_path / "sim", "--scenes", "1", "--seed", "3", "--columns", "400")
    assert code == 0, err
    assert not bar.search(err), err
    assert len(out.splitlines()) == 1
    pytest.importorskip("torch")
    code, _, err = delis("train", tmp_path / "sim", "--out", tmp_path / "m.pt", "--epochs", "1", "--threads", "1")
    assert not bar.search(err), err
    root = _root_of_five(tmp_path)
    pred = _gt_as_predictions(root, tmp_path / "pred")
    code, _, err = delis("eval", "--gt", root, "--pred", pred, "--plots", tmp_path / "plots")
    assert code == 0, err
    assert len(list((tmp_path / "plots").glob("bev_*.png"))) == 5
    assert not bar.search(err), err


def test_progress_helper_shows_a_bar_on_a_terminal_only():
    import io

    from delis.progress import progress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty, pipe = Tty(), io.StringIO()
    for stream in (tty, pipe):
        for _ in progress(range(3), file=stream, mininterval=0):
            pass
    assert "3/3" in tty.getvalue() and pipe.getvalue() == ""


# --- 8: a bad --model file -------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("kind", ["text", "npz", "torch-dict", "zip"])
def test_a_bad_model_file_says_it_is_not_a_delis_model(tmp_path, kind):
    torch = pytest.importorskip("torch")
    bad = tmp_path / f"bad_{kind}.pt"
    if kind == "text":
        bad.write_bytes(b"not a model at all, just some text that torch.load cannot read\n" * 3)
    elif kind == "npz":
        np.savez(tmp_path / "x.npz", a=np.arange(3))
        os.replace(tmp_path / "x.npz", bad)
    elif kind == "torch-dict":
        torch.save({"weights": torch.zeros(3)}, bad)
    else:
        import zipfile

        with zipfile.ZipFile(bad, "w") as z:
            z.writestr("hello.txt", "hi")
    code, _, err = delis("run", SAMPLE / "velodyne" / "000000.bin", "--model", bad, "--out", tmp_path / "o")
    assert code == 2, err
    line = err.strip().splitlines()[-1]
    assert line.startswith(f"delis: error: {bad}: not a delis model"), line
    assert "Traceback" not in err and "KeyError" not in err
    assert not (tmp_path / "o").exists()


# --- 11: unknown label classes are warned about ----------------------------------------------------

@pytest.mark.filterwarnings("ignore::delis.io.kitti.UnknownClassWarning")   # the test's own re-reads
def test_a_label_with_an_unknown_class_is_a_warning_naming_the_file(tmp_path):
    from delis.io.kitti import read_label

    f = tmp_path / "000000.txt"
    f.write_text("Bicycle 0.00 0 0.00 500.0 150.0 700.0 250.0 1.50 1.80 4.00 3.0 1.70 8.0 0.0\n"
                 "Car 0.00 0 0.00 500.0 150.0 700.0 250.0 1.50 1.80 4.00 3.0 1.70 8.0 0.0\n")
    with pytest.warns(UserWarning, match=r"000000\.txt.*line 1.*'Bicycle'"):
        objs = read_label(f)
    assert [o.type for o in objs] == ["Bicycle", "Car"]
    root = _root_of_five(tmp_path)
    (root / "label_2" / "000002.txt").write_text(f.read_text())
    code, _, err = delis("eval", "--gt", root, "--pred", _gt_as_predictions(root, tmp_path / "pred"))
    assert code == 0, err
    assert "warning" in err and "000002.txt" in err and "Bicycle" in err


# --- 12: help texts and defaults -------------------------------------------------------------------

def test_help_texts_tell_the_defaults_that_hold():
    runner = CliRunner()
    seg = runner.invoke(cli, ["segment", "--help"]).output
    method = seg[seg.index("--method"):seg.index("--radius ")]
    assert "KD-tree" not in method                        # the default backend is the grid
    assert re.search(r"--radius-backend \[grid\|kdtree\].*?default: grid", seg.replace("\n", " "))
    sim = runner.invoke(cli, ["simulate", "--help"]).output
    assert re.search(r"--columns.*default: 2000", sim.replace("\n", " "))
    train = runner.invoke(cli, ["train", "--help"]).output.replace("\n", " ")
    m = re.search(r"--width FLOAT .*?default:\s*([\d.]+)\]", train)
    t = re.search(r"--tnet-width FLOAT .*?default:\s*([\d.]+)\]", train)
    assert m and t, train
    pytest.importorskip("torch")
    from delis.classify.checkpoint import BUNDLED_MODEL, read_checkpoint

    bundled = read_checkpoint(BUNDLED_MODEL)["model"]
    assert float(m.group(1)) == bundled["width"] and float(t.group(1)) == bundled["tnet_width"]


# --- 13: Ctrl-C in train keeps the best epoch so far -------------------------------------------------

@pytest.mark.slow
def test_ctrl_c_in_train_saves_the_best_checkpoint_so_far(tmp_path):
    pytest.importorskip("torch")
    data = _cluster_file(tmp_path / "c.npz", 400)
    out = tmp_path / "m.pt"
    p = subprocess.Popen([sys.executable, "-m", "delis", "train", str(data), "--out", str(out), "--epochs", "500",
                          "--patience", "500", "--threads", "1", "--log-epochs"],
                         stderr=subprocess.PIPE, text=True)
    seen = []
    deadline = time.time() + 120
    while time.time() < deadline:
        line = p.stderr.readline()
        seen.append(line)
        if line.startswith("delis: epoch 2"):
            break
    p.send_signal(signal.SIGINT)
    try:
        rest = p.stderr.read()
        p.wait(60)
    finally:
        if p.poll() is None:   # hung: leave no process behind
            p.kill()
    err = "".join(seen) + rest
    assert p.returncode == 130, err
    assert "interrupted" in err and "saved" in err
    from delis.classify.checkpoint import load_checkpoint

    _, ckpt = load_checkpoint(out)
    assert ckpt["meta"]["interrupted"] is True and ckpt["meta"]["best_epoch"] >= 1
    assert not [n for n in os.listdir(tmp_path) if n.startswith(".")]


@pytest.mark.parametrize("command", ["segment", "classify", "run", "simulate"])
def test_a_negative_seed_is_a_usage_error_not_a_traceback(command, tmp_path):
    target = ["--out", tmp_path / "out"] if command == "simulate" else [tmp_path / "x.bin"]
    code, _, err = delis(command, *target, "--seed", "-1", cwd=tmp_path)
    assert code == 2
    assert "Invalid value for '--seed'" in err and "Traceback" not in err
