"""The defects of issue 21 ("every input a user meets"), one test or more each; each failed before
its fix. Items 4 and 15 are other helpers'; item 2's fuzzing is in test_fuzz.py, item 13 in
test_batch.py and test_jobs_eval_train.py."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import CALIB_TEXT, synthetic_scan, write_object_root

from conftest import REPO

SAMPLE = REPO / "sample_data"


#: the delis of this checkout, whatever the folder a command runs in
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO)] + [p for p in os.environ.get("PYTHONPATH", "").split(
    os.pathsep) if p])}


def delis(*args, cwd=None, stdin=None, stdout=subprocess.PIPE):
    p = subprocess.run([sys.executable, "-m", "delis", *map(str, args)], stdout=stdout, stderr=subprocess.PIPE,
                       text=True, cwd=cwd, input=stdin, env=ENV)
    return p.returncode, p.stdout, p.stderr


def one_line(err: str) -> bool:
    return len(err.strip().splitlines()) == 1 and "Traceback" not in err


# --- 1: a scan with no clusters ------------------------------------------------------------------

def _empty_scans() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    sparse = np.zeros((25, 4), np.float32)
    sparse[:, 0] = 5 + 2 * np.arange(25)                      # 25 points 2 m apart
    near = synthetic_scan()
    near[:, :2] *= 2.0 / np.abs(near[:, :2]).max()            # every point within 2.5 m
    far = synthetic_scan()
    far[:, 0] += 100                                          # every point beyond 60 m
    mm = synthetic_scan() * np.float32([1000, 1000, 1000, 1])  # a scan in millimetres
    return {"000000": sparse, "000001": near, "000002": far, "000003": mm,
            "000004": rng.uniform(-1, 1, (50, 4)).astype(np.float32)}


@pytest.mark.slow
@pytest.mark.parametrize("method", ["adaptive", "radius", "hdbscan"])
def test_a_scan_with_no_clusters_gives_an_empty_npz_and_an_empty_txt(tmp_path, method):
    pytest.importorskip("hdbscan") if method == "hdbscan" else None
    root = write_object_root(tmp_path / "root", _empty_scans(), CALIB_TEXT)
    code, out, err = delis("run", root, "--out", tmp_path / "o", "--method", method)
    assert code == 0, err
    assert out == ""                                           # no cluster, no JSON line
    assert "5 scans done" in err and "0 failed" in err and "Traceback" not in err
    for f in _empty_scans():
        z = np.load(tmp_path / "o" / f"{f}.npz")
        assert z["labels"].shape[0] > 0 and (z["labels"] == -1).all()
        assert z["centroids"].shape == (0, 3) and z["points"].shape[1:] == (128, 3) and len(z["class_ids"]) == 0
        assert (tmp_path / "o" / f"{f}.txt").read_text() == ""
    # the crop options that leave nothing, and the API
    for opts in (["--min-range", "0", "--max-range", "1"], ["--ground", "none", "--min-z", "5", "--max-z", "6"]):
        code, _, err = delis("segment", SAMPLE, "--out", tmp_path / opts[1], "--no-jsonl", *opts)
        assert code == 0 and "3 scans done" in err, err
    # classify and eval take the empty npz too
    code, _, err = delis("classify", tmp_path / "o" / "000000.npz", "--out", tmp_path / "c", "--no-jsonl")
    assert code == 0, err


def test_the_api_segments_a_scan_with_no_clusters():
    from delis import Detector

    for pts in _empty_scans().values():
        segs = Detector().detect(pts)
        assert len(segs) == 0 and segs.records() == [] and segs.centroids.dtype == np.float32


def test_keep_going_reports_an_unexpected_error_on_one_line_and_goes_on(tmp_path, monkeypatch):
    """A bug on one scan (here a segmenter that raises) is one line naming the scan; --keep-going
    goes on and ends with the summary."""
    from click.testing import CliRunner

    import delis.segment as seg
    from delis.cli import cli

    real = seg.segment_unfiltered

    def broken(xyz, cfg):
        if len(xyz) < 3000:
            raise ZeroDivisionError("a bug")
        return real(xyz, cfg)

    monkeypatch.setattr(seg, "segment_unfiltered", broken)
    scans = {"000000": synthetic_scan(0), "000001": synthetic_scan(1)[::9], "000002": synthetic_scan(2)}
    root = write_object_root(tmp_path / "root", scans, CALIB_TEXT)
    r = CliRunner().invoke(cli, ["segment", str(root), "--out", str(tmp_path / "o"), "--no-jsonl", "--keep-going"])
    assert r.exit_code == 1, r.output
    assert "000001.bin" in r.output and "internal error ZeroDivisionError" in r.output and "a bug" in r.output
    assert "2 scans done, 0 skipped (output exists), 1 failed" in r.output
    assert sorted(os.listdir(tmp_path / "o")) == ["000000.npz", "000002.npz"]


# --- 3: an output place that cannot be written ---------------------------------------------------

@pytest.mark.slow
def test_an_unwritable_out_is_one_line_and_an_exit_code(tmp_path):
    (tmp_path / "afile").write_text("x")
    scan = SAMPLE / "velodyne" / "000000.bin"
    for cmd in ("segment", "run"):
        for place in ("/proc/nope", tmp_path / "afile" / "sub"):
            for extra in ([], ["--keep-going"]):
                code, _, err = delis(cmd, SAMPLE, "--out", place, "--no-jsonl", *extra)
                assert code == 2 and str(place) in err and "cannot write" in err, err
                assert "Traceback" not in err and "error" in err.splitlines()[0]
    if os.geteuid() != 0:   # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir(0o555)
        code, _, err = delis("segment", scan, "--out", ro / "o", "--no-jsonl")
        assert code == 2 and "Permission denied" in err and one_line(err), err


def test_standard_output_to_a_full_device_is_one_line(tmp_path):
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full here")
    with open("/dev/full", "w") as full:
        p = subprocess.run([sys.executable, "-m", "delis", "segment", SAMPLE / "velodyne" / "000000.bin"],
                           stdout=full, stderr=subprocess.PIPE, text=True, env=ENV)
    assert p.returncode == 1 and one_line(p.stderr), p.stderr
    assert "standard output" in p.stderr and "No space left" in p.stderr


# --- 16: the smaller ones --------------------------------------------------------------------------

def test_standard_input_given_twice_is_refused(tmp_path):
    data = (SAMPLE / "velodyne" / "000000.bin").read_bytes()
    p = subprocess.run([sys.executable, "-m", "delis", "segment", "-", "-"], input=data, capture_output=True, env=ENV)
    assert p.returncode == 2 and b"given twice" in p.stderr, p.stderr


def test_a_reader_that_goes_away_is_no_error():
    """`delis segment scan | head -1`: exit 0, nothing on stderr."""
    p = subprocess.Popen(f"{sys.executable} -m delis segment {SAMPLE} | head -1 > /dev/null; "
                         "echo ${PIPESTATUS[0]}", shell=True, executable="/bin/bash", stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=ENV)
    out, err = p.communicate(timeout=120)
    assert out.strip() == "0" and err == "", (out, err)


def test_a_batch_stopped_by_a_bad_scan_says_what_was_done_and_how_to_go_on(tmp_path):
    scans = {f"{i:06d}": synthetic_scan(i) for i in range(3)}
    root = write_object_root(tmp_path / "root", scans, CALIB_TEXT)
    (root / "velodyne" / "000001.bin").write_bytes(b"x" * 100)
    code, _, err = delis("segment", root, "--out", tmp_path / "o", "--no-jsonl")
    assert code == 2 and "000001.bin" in err.splitlines()[0]
    assert "1 of 3 scans finished" in err and "--skip-existing" in err and "--keep-going" in err, err


# --- 5: something that is not an npz ---------------------------------------------------------------

@pytest.mark.slow
def test_a_file_that_is_not_an_npz_is_named_so(tmp_path):
    scan = SAMPLE / "velodyne" / "000000.bin"
    np.save(tmp_path / "scan.npy", np.zeros((5, 4), np.float32))
    (tmp_path / "notes.npz").write_text("hello")
    for f in (scan, tmp_path / "scan.npy"):
        for args in (["classify", f, "--out", tmp_path / "c"], ["view", f, "--out", tmp_path / "v.png"]):
            code, _, err = delis(*args)
            assert code == 2 and one_line(err) and "not a delis npz" in err and "delis run" in err, err
            assert "allow_pickle" not in err
    code, _, err = delis("classify", tmp_path / "notes.npz", "--out", tmp_path / "c")
    assert code == 2 and "not a delis npz" in err and "delis run" not in err, err
    pred = tmp_path / "pred"
    pred.mkdir()
    (pred / "000000.npz").write_bytes(b"garbage")
    code, _, err = delis("eval", "--gt", SAMPLE, "--pred", pred)
    assert code == 2 and "not a delis npz" in err and "allow_pickle" not in err, err


# --- 9: the npz says where its scan is, wherever it is read from -------------------------------------

@pytest.mark.slow
def test_the_npz_stores_the_scan_path_absolute_and_view_finds_it_from_elsewhere(tmp_path):
    pytest.importorskip("matplotlib")
    work = tmp_path / "work"
    (work / "scans").mkdir(parents=True)
    (work / "scans" / "a.bin").write_bytes((SAMPLE / "velodyne" / "000000.bin").read_bytes())
    code, _, err = delis("segment", "scans/a.bin", "--out", "segs", "--no-jsonl", cwd=work)
    assert code == 0, err
    z = np.load(work / "segs" / "a.npz")
    assert str(z["source"]) == str(work / "scans" / "a.bin")
    code, _, err = delis("view", work / "segs" / "a.npz", "--out", tmp_path / "a.png", cwd=tmp_path)
    assert code == 0 and "cannot be read" not in err, err


# --- 11: --out - -------------------------------------------------------------------------------------

@pytest.mark.slow
def test_out_dash_is_refused_with_the_way_to_chain_through_a_folder(tmp_path):
    scan = SAMPLE / "velodyne" / "000000.bin"
    for args in (["segment", scan, "--out", "-"], ["run", scan, "--out", "-"], ["classify", "-"],
                 ["view", "-", "--out", "x.png"]):
        code, out, err = delis(*args, cwd=tmp_path)
        assert code == 2 and one_line(err) and "--out segs/" in err and "delis classify segs/*.npz" in err, err
        assert not (tmp_path / "-").exists() and out == ""


# --- 12: a Ray address where nothing listens ---------------------------------------------------------

def test_a_ray_address_with_no_cluster_fails_fast_in_one_line(tmp_path):
    pytest.importorskip("ray")
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()   # a port where nothing listens
    p = subprocess.run([sys.executable, "-m", "delis", "segment", SAMPLE, "--executor", "ray", "--ray-address",
                        f"127.0.0.1:{port}", "--no-jsonl", "--out", tmp_path / "o"],
                       capture_output=True, text=True, timeout=60, env=ENV)
    assert p.returncode == 2 and one_line(p.stderr) and f"no Ray cluster at 127.0.0.1:{port}" in p.stderr, p.stderr
    assert "ray start --head" in p.stderr and not (tmp_path / "o").exists()


# --- 14: a checkout without its compiled kernels -------------------------------------------------------

def test_a_checkout_without_its_compiled_kernels_says_what_to_do(tmp_path):
    """As after a plain `pip install .` and a run inside the checkout: Python imports the
    checkout's delis/, which has no compiled kernels."""
    import shutil

    shutil.copytree(REPO / "delis", tmp_path / "delis",
                    ignore=shutil.ignore_patterns("*.so", "*.pyd", "__pycache__"))
    boot = ("import sys; sys.meta_path[:] = [f for f in sys.meta_path if 'editable' not in repr(f).lower()]; "
            "sys.path.insert(0, '.'); from delis.cli import main; main()")
    p = subprocess.run([sys.executable, "-c", boot, "segment", str(SAMPLE / "velodyne" / "000000.bin")],
                       capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 1 and one_line(p.stderr), p.stderr
    assert "delis._native" in p.stderr and "pip install -e ." in p.stderr and str(tmp_path / "delis") in p.stderr
    # and in Python (as pytest would meet it): the same advice in the error
    boot = ("import sys; sys.meta_path[:] = [f for f in sys.meta_path if 'editable' not in repr(f).lower()]; "
            "sys.path.insert(0, '.'); import delis, numpy as np; delis.Detector().segment(np.ones((20, 4)))")
    p = subprocess.run([sys.executable, "-c", boot], capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 1 and "pip install -e ." in p.stderr, p.stderr


def test_a_folder_of_drives_or_sequences_lists_them(tmp_path):
    for name in ("2011_09_26_drive_0001_sync", "2011_09_26_drive_0002_sync"):
        (tmp_path / "2011_09_26" / name / "velodyne_points" / "data").mkdir(parents=True)
    (tmp_path / "seqs" / "00" / "velodyne").mkdir(parents=True)
    synthetic_scan()[:100].tofile(tmp_path / "seqs" / "00" / "velodyne" / "000000.bin")
    (tmp_path / "seqs" / "00" / "calib.txt").write_text("P2: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    code, _, err = delis("segment", tmp_path / "2011_09_26", "--no-jsonl", "--out", tmp_path / "o")
    assert code == 2 and one_line(err) and "2 drive" in err and "2011_09_26_drive_0001_sync" in err, err
    assert "_0002_sync" in err and "holds no scans (" not in err


def test_simulate_ends_with_a_summary_line(tmp_path):
    code, out, err = delis("simulate", "--out", tmp_path / "sim", "--scenes", "1", "--columns", "300")
    assert code == 0 and len(out.splitlines()) == 1
    assert "delis: 1 scans simulated" in err and "labelled objects" in err, err


@pytest.mark.slow
def test_eval_says_split_and_merged_in_its_json_as_in_its_text(tmp_path):
    import json

    code, _, err = delis("segment", SAMPLE, "--out", tmp_path / "segs", "--no-jsonl")
    assert code == 0, err
    code, out, err = delis("eval", "--gt", SAMPLE, "--pred", tmp_path / "segs", "--json")
    assert code == 0, err
    allb = json.loads(out)["segmentation"]["table"]["Car"]["all"]
    assert "split" in allb and "merged" in allb and "over" not in allb and "under" not in allb
    code, out, _ = delis("eval", "--gt", SAMPLE, "--pred", tmp_path / "segs")
    assert "split" in out and "merged" in out


def test_segment_help_names_the_default_method_and_its_jobs_no_model():
    code, out, _ = delis("segment", "--help")
    text = " ".join(out.split())
    assert "adaptive radius graph (the default --method)" in text
    jobs = text[text.index("--jobs"):text.index("--jobs") + 200]
    assert "model" not in jobs


def _texts(monkeypatch):
    """Record every Axes.text call as (x, y, text, fontsize, ha)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.axes import Axes

    calls, real = [], Axes.text

    def text(self, x, y, s, *a, **kw):
        calls.append((x, y, s, kw.get("fontsize"), kw.get("ha")))
        return real(self, x, y, s, *a, **kw)

    monkeypatch.setattr(Axes, "text", text)
    return calls


def test_view_labels_do_not_overlap(monkeypatch):
    pytest.importorskip("matplotlib")
    from delis.view import FrameView, render_bev

    # five cars side by side, a metre apart: their labels used to sit on top of each other
    boxes = np.array([[20.0, y, -1.0, 4.0, 1.8, 1.5, 0.0] for y in (0.0, 0.9, 1.8, 2.7, 3.6)], np.float32)
    view = FrameView(frame="f", points=np.zeros((1, 3), np.float32), point_cluster=np.full(1, -1), boxes=boxes,
                     classes=["Car"] * 5, scores=np.full(5, 0.9, np.float32), scan_points=True)
    calls = _texts(monkeypatch)
    render_bev(view, max_range=60.0)
    labels = [c for c in calls if c[2].startswith("Car ")]
    assert labels
    ys = sorted(c[1] for c in labels)
    # at the same range, distinct labels are a text line apart (about 1 m at this scale)
    assert all(b - a > 0.25 for a, b in zip(ys, ys[1:])), ys


@pytest.mark.slow
def test_eval_plots_draw_ten_frames_by_default_and_say_what_they_wrote(tmp_path):
    pytest.importorskip("matplotlib")
    scans = {f"{i:06d}": synthetic_scan(i)[::4] for i in range(12)}
    root = write_object_root(tmp_path / "root", scans, CALIB_TEXT,
                             {f: "Car 0.00 0 0.00 500 150 700 250 1.5 1.8 4.0 3.0 1.7 8.0 0.0\n" for f in scans})
    code, _, err = delis("run", root, "--out", tmp_path / "pred", "--no-jsonl")
    assert code == 0, err
    code, _, err = delis("eval", "--gt", root, "--pred", tmp_path / "pred", "--plots", tmp_path / "plots")
    assert code == 0, err
    assert len(list((tmp_path / "plots").glob("bev_*.png"))) == 10
    assert "wrote" in err and "10 bird's-eye pictures" in err and "first 10 of 12" in err and "--plot-frames 0" in err


def test_eval_plots_and_view_label_the_lateral_axis_alike(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    from matplotlib.axes import Axes

    from delis.evaluate.plots import plot_bev_frame
    from delis.view import FrameView, render_bev

    labels = []
    real = Axes.set_xlabel
    monkeypatch.setattr(Axes, "set_xlabel", lambda self, s, *a, **k: (labels.append(s), real(self, s, *a, **k))[1])
    plot_bev_frame(tmp_path / "a.png", np.zeros((5, 4), np.float32), np.zeros((0, 7)), [], np.zeros((0, 7)), [], None,
                   title="t")
    view = FrameView(frame="f", points=np.zeros((1, 3), np.float32), point_cluster=np.full(1, -1),
                     boxes=np.zeros((0, 7), np.float32), classes=None, scores=None, scan_points=True)
    render_bev(view)
    assert len(labels) == 2 and labels[0] == labels[1], labels


# --- 10: raw-drive scans given by glob or file ---------------------------------------------------------

@pytest.mark.slow
@pytest.mark.realdata
def test_raw_drive_scans_given_by_glob_or_file_find_their_drive(tmp_path):
    from conftest import small_drive

    drive = small_drive(tmp_path / "d", 3)
    data = drive / "velodyne_points" / "data"
    code, _, err = delis("run", drive, "--out", tmp_path / "by_drive", "--no-jsonl")
    assert code == 0, err
    code, _, err = delis("run", str(data / "*.bin"), "--out", tmp_path / "by_glob", "--no-jsonl")
    assert code == 0, err
    code, _, err = delis("run", sorted(data.iterdir())[1], "--out", tmp_path / "by_file", "--no-jsonl")
    assert code == 0, err
    names = sorted(os.listdir(tmp_path / "by_drive"))
    assert names[0] == f"{drive.name}_0000000000.npz" and f"{drive.name}_0000000000.txt" in names
    assert sorted(os.listdir(tmp_path / "by_glob")) == names           # frame ids, and the .txt (calib)
    assert sorted(os.listdir(tmp_path / "by_file")) == names[2:4]
    for n in names:
        assert (tmp_path / "by_glob" / n).read_bytes() == (tmp_path / "by_drive" / n).read_bytes()
    # the tracklets: eval against the drive matches the frames given by glob
    code, out, err = delis("eval", "--gt", drive, "--pred", tmp_path / "by_glob", "--json")
    assert code == 0, err
    import json

    assert json.loads(out)["frames"] == 3


# --- 7 and 8: eval counts predictions where there are labels, headline first, objects per AP --------

@pytest.fixture(scope="module")
def sample_pred(tmp_path_factory):
    """`delis run` on sample_data, once for the eval tests below: the prediction folder."""
    pred = tmp_path_factory.mktemp("sample") / "pred"
    code, _, err = delis("run", SAMPLE, "--out", pred, "--no-jsonl")
    assert code == 0, err
    return pred


@pytest.mark.slow
def test_eval_counts_predictions_in_the_labelled_region_and_prints_the_headline_first(sample_pred):
    import json

    code, text, err = delis("eval", "--gt", SAMPLE, "--pred", sample_pred)
    assert code == 0, err
    first = text.splitlines()[0]
    assert first.startswith("Found and named: ") and "false alarms" in first and "per scan" in first
    assert "labelled region" in text.splitlines()[1] and "camera's view" in text.splitlines()[1]
    code, out, err = delis("eval", "--gt", SAMPLE, "--pred", sample_pred, "--json")
    c = json.loads(out)["classification"]
    K = sum(len(np.load(f)["class_ids"]) for f in sample_pred.glob("*.npz"))
    t = c["table"]["all"]
    unmatched = sum(t["unmatched_pred"].values())
    # every cluster is matched, unmatched in the camera's view, or outside it (behind the sensor: no labels)
    assert c["outside_region"] > 0 and t["n_matched"] + unmatched + c["outside_region"] == K
    h = c["headline"]
    assert h["objects"] > 0 and 0 <= h["found_and_named"] <= h["objects"] and h["false_alarms_per_scan"] >= 0


@pytest.mark.slow
def test_the_ap_table_gives_the_objects_each_ap_counts_and_warns_when_few(sample_pred):
    code, text, err = delis("eval", "--gt", SAMPLE, "--pred", sample_pred)
    assert code == 0, err
    rows = [l.split() for l in text.splitlines() if l.strip().startswith("Car") and " objects " in f" {l} "]
    assert rows and all(len(r) == 5 and all(x.isdigit() for x in r[2:]) for r in rows), rows
    assert "warning: AP on fewer than 40 objects is coarse" in text and "Car easy (" in text


# --- 6: --model and the bundled shape model ------------------------------------------------------------

@pytest.mark.slow
def test_a_model_of_ones_own_is_not_mixed_with_the_bundled_trees_silently(tmp_path):
    torch = pytest.importorskip("torch")
    from delis.classify.checkpoint import BUNDLED_MODEL

    mine = tmp_path / "m.pt"
    mine.write_bytes(BUNDLED_MODEL.read_bytes())
    scan = SAMPLE / "velodyne" / "000000.bin"
    code, out, err = delis("run", scan, "--model", mine, "--out", tmp_path / "a", "--no-jsonl")
    assert code == 0, err
    assert "combined with the bundled shape model" in err and f"classes by the PointNet of {mine}" in err, err
    code, out, _ = delis("run", "--help")
    assert "meta['shape_model']" in " ".join(out.split())
    # a checkpoint that says it has no trees is classified alone, and says so
    ck = torch.load(mine, map_location="cpu", weights_only=False)
    ck.setdefault("meta", {})["shape_model"] = "none"
    torch.save(ck, tmp_path / "alone.pt")
    code, _, err = delis("run", scan, "--model", tmp_path / "alone.pt", "--out", tmp_path / "b", "--no-jsonl")
    assert code == 0 and "alone (no shape model)" in err and "bundled shape model" not in err, err
    code, _, err = delis("run", scan, "--model", tmp_path / "alone.pt", "--no-shape-model", "--out", tmp_path / "c",
                         "--no-jsonl")
    assert code == 0, err
    assert (tmp_path / "b" / "000000.npz").read_bytes() == (tmp_path / "c" / "000000.npz").read_bytes()
