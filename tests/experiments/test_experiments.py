"""delis.experiments: data root, SOURCES.md tables and place groups, records, reports, stamps."""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from delis.experiments import data as D
from delis.experiments.report import ReportError, recording, update_headline, write_results

from conftest import REPO, need

SAMPLE = REPO / "sample_data"


# --- where the data is ----------------------------------------------------------------------

def test_data_root_argument_then_environment_then_beside_the_repository(monkeypatch, tmp_path):
    monkeypatch.delenv("DELIS_DATA", raising=False)
    assert D.data_root() == REPO.parent / "shared" / "kitti"
    monkeypatch.setenv("DELIS_DATA", str(tmp_path / "env"))
    assert D.data_root() == (tmp_path / "env").resolve()
    assert D.data_root(tmp_path / "arg") == (tmp_path / "arg").resolve()
    assert D.clusters_dir(tmp_path / "arg") == (tmp_path / "delis_clusters").resolve()
    monkeypatch.chdir(tmp_path)  # the working directory plays no part
    monkeypatch.delenv("DELIS_DATA")
    assert D.data_root() == REPO.parent / "shared" / "kitti"


def test_one_cache_convention(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert D.cache_dir("eval_real") == tmp_path / "delis" / "eval_real"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert D.cache_dir("x") == Path.home() / ".cache" / "delis" / "x"


SOURCES_MD = """# frames
| frame | raw drive | frame in drive |
|---|---|---|
| 000000 | 2011_09_28_drive_0106_sync | 48 |
| 000076 | 2011_09_29_drive_0071_sync | 153 |

| frame | points | raw drive (frame) | velodyne source | label_2 and calib |
|---|---|---|---|---|
| 004807 | 117742 | 2011_09_26_drive_0017 (3) | some/repo: ToBev/0000000003.bin | x |
| 000012 | 2011_09_26_drive_0018 (198) | same repo | background |
| 004219 | 2011_09_28_drive_0185 (35) | jlqzzz: data/004219.bin | 1 pedestrian; campus |
| 000013 | 2011_09_26_drive_0027 (2) | same repo | 1 car |

- Drives 0017 (004807) and 0018 (000012, tracking 0006) are the same place. Keep them in one fold.
- 004219 (2011_09_28_drive_0185) and 000000 (2011_09_28_drive_0106) share a spot. Keep them in one fold.
"""


def test_drive_map_reads_every_table_layout(tmp_path):
    f = tmp_path / "SOURCES.md"
    f.write_text(SOURCES_MD)
    dm = D.drive_map(f)
    assert dm == {"000000": "2011_09_28_drive_0106", "000076": "2011_09_29_drive_0071",
                  "004807": "2011_09_26_drive_0017", "000012": "2011_09_26_drive_0018",
                  "004219": "2011_09_28_drive_0185", "000013": "2011_09_26_drive_0027"}
    with pytest.raises(D.DataError, match="missing"):
        D.drive_map(tmp_path / "nope.md")
    assert D.drive_map(tmp_path / "nope.md", missing_ok=True) == {}
    (tmp_path / "empty.md").write_text("# nothing\n| a | b |\n")
    with pytest.raises(D.DataError, match="empty.md: no table"):
        D.drive_map(tmp_path / "empty.md")


def test_place_groups_join_drives_that_see_one_place(tmp_path):
    f = tmp_path / "SOURCES.md"
    f.write_text(SOURCES_MD)
    other = tmp_path / "tracking.md"  # a second file names the same place by number only
    other.write_text("- Drive 0018 is the place of drive 0017 (object frame 004807). Put them in one fold.\n"
                     "- Drive 0027 stands alone; its frames are elsewhere.\n")
    groups = D.place_groups([f, other], D.drive_map(f))
    assert sorted(map(sorted, groups)) == [["2011_09_26_drive_0017", "2011_09_26_drive_0018"],
                                           ["2011_09_28_drive_0106", "2011_09_28_drive_0185"]]
    drives = set(D.drive_map(f).values())
    folds = D.fold_names(drives, groups)
    assert folds["2011_09_26_drive_0017"] == folds["2011_09_26_drive_0018"] == \
        "2011_09_26_drive_0017+2011_09_26_drive_0018"
    assert folds["2011_09_26_drive_0027"] == "2011_09_26_drive_0027"
    # a place whose other drive the data lacks is named after the drive it has
    assert D.fold_names({"2011_09_28_drive_0106"}, groups) == {"2011_09_28_drive_0106": "2011_09_28_drive_0106"}


@pytest.mark.realdata
def test_real_scans_fold_by_place_on_the_shared_data():
    root = D.data_root()
    need(root / "object" / "training")
    by_place = D.real_scans(root, raw_step=20)
    by_drive = D.real_scans(root, raw_step=20, by="drive")
    assert [s.frame for s in by_place] == [s.frame for s in by_drive] and by_place
    assert all(s.fold == s.drive for s in by_drive)
    lay = D.Layout(root)
    dm = {}
    for f in lay.sources_files():
        dm.update(D.drive_map(f, missing_ok=True))
    for group in D.place_groups(lay.sources_files(), dm):
        folds = {s.fold for s in by_place if s.drive in group}
        assert len(folds) <= 1, (group, folds)  # every drive of one place is held out together
    for s in by_place:
        assert s.drive in s.fold.split("+")
    with pytest.raises(ValueError, match="place"):
        D.real_scans(root, by="frame")


@pytest.mark.realdata
def test_the_locked_drive_is_left_out_with_its_place(monkeypatch):
    """Issue 23, item 6: no run sees the locked drive unless asked to report on it; a locked drive
    takes the drives of its place with it (0017 and 0018 see one place)."""
    root = D.data_root()
    need(root / "object" / "training")
    every = D.real_scans(root, raw_step=20, locked="in")
    kept = D.real_scans(root, raw_step=20)
    shut = {s.fold for s in every if s.drive in D.LOCKED_DRIVES}
    if not shut:
        pytest.skip(f"no scan of {D.LOCKED_DRIVES} in {root}")
    assert [(s.source, s.frame) for s in kept] == [(s.source, s.frame) for s in every if s.fold not in shut]
    assert not {s.drive for s in kept} & D.locked_drives(root)
    with pytest.raises(ValueError, match="locked"):
        D.real_scans(root, locked="maybe")
    drives = {s.drive for s in every}
    if {"2011_09_26_drive_0017", "2011_09_26_drive_0018"} <= drives:
        monkeypatch.setattr(D, "LOCKED_DRIVES", ("2011_09_26_drive_0017",))
        assert "2011_09_26_drive_0018" in D.locked_drives(root)
        assert not {s.drive for s in D.real_scans(root, raw_step=20)} & {"2011_09_26_drive_0017",
                                                                          "2011_09_26_drive_0018"}


# --- prepared scans, records, figures ---------------------------------------------------------

@pytest.fixture(scope="module")
def prepared():
    from delis.experiments import _lib as L
    from delis.experiments.prepare import Prepared, prepare_scan

    ds = L.open_input(str(SAMPLE))
    out = []
    for i in range(len(ds)):
        arrays = prepare_scan(ds[i], "object", None, L.PipelineConfig(), 20)
        out.append(Prepared(**arrays, source="object", frame=ds.frames[i], fold=f"drive_{i}", drive=f"drive_{i}",
                            dataset=ds, index=i))
    return out


def test_prepared_scans_save_and_load(prepared, tmp_path):
    from delis.experiments.prepare import Prepared

    d = prepared[0]
    assert len(d.boxes) == len(d.labels_kind) > 0 and len(d.obj_type) > 0
    d.save(tmp_path / "p.npz")
    back = Prepared.load(tmp_path / "p.npz", source="object", frame=d.frame)
    for k in Prepared.ARRAYS:
        assert np.array_equal(getattr(back, k), getattr(d, k)), k
    assert back.key == f"object/{d.frame}"


def _perfect(d):
    """Probabilities that call each object cluster its class and everything else Misc."""
    p = np.full((len(d.boxes), 4), 0.01)
    p[:, 3] = 0.97
    for m, c in enumerate(d.obj_cluster):
        if c >= 0 and d.obj_class[m] >= 0:
            p[c] = 0.01
            p[c, d.obj_class[m]] = 0.97
    return p


def test_figures_from_out_of_fold_predictions(prepared):
    from delis.experiments.metrics import evaluate, summary_row

    good = evaluate(prepared, {d.key: _perfect(d) for d in prepared}, ap=False)
    s = summary_row(good)
    assert s["objects"] > 0 and s["named"] == s["found"]
    misc = {d.key: np.tile([0.0, 0.0, 0.0, 1.0], (len(d.boxes), 1)) for d in prepared}
    none = summary_row(evaluate(prepared, misc, ap=False))
    assert none["named"] == 0 and none["found"] == s["found"] and none["fa_camera_per_scan"] == 0


def test_the_ap_boxes_are_delis_runs_with_priors_from_the_other_folds(prepared):
    from delis.experiments import _lib as L
    from delis.experiments.fold_boxes import fold_priors, named_boxes, prior_records
    from delis.experiments.metrics import evaluate

    priors = fold_priors(prepared)
    d = prepared[0]   # a fold's priors are those of the other folds' labelled objects alone
    assert set(priors) == {e.fold for e in prepared}
    assert priors[d.fold] == L.fit_priors([r for e in prepared if e.fold != d.fold for r in prior_records(e)])
    segs = L.segment_scan(d.scan(), L.PipelineConfig())
    names = ["Car"] * len(segs)
    segs.class_names, segs.class_ids = ("Car",), np.zeros(len(segs), np.int64)
    from delis.pipeline import box_clusters

    want = box_clusters(segs, L.BoxConfig(priors=priors[d.fold])).boxes
    assert np.allclose(named_boxes(d, names, priors[d.fold]), want, atol=1e-4)
    rep = evaluate(prepared, {e.key: _perfect(e) for e in prepared})
    car = rep["kitti_ap"]["Car"]
    assert car["n_gt_moderate"] > 0 and car["bev"]["R11"] > 0 and rep["car_bev_ap"]["R11"] == car["bev"]["R11"]
    assert set(rep["kitti_ap"]) == {"Car", "Pedestrian", "Cyclist"}


def test_out_of_fold_records_save_load_and_version(prepared, tmp_path):
    from delis.experiments.records import FORMAT_VERSION, OOFRecords, RecordError

    probs = {d.key: _perfect(d) for d in prepared}
    rec = OOFRecords.from_prepared(prepared, probs)
    K = sum(len(d.boxes) for d in prepared)
    assert len(rec) == K and rec.probs.shape == (K, 4) and rec.shape_probs is None
    found = sum(int(((d.obj_status == "found") & (d.obj_class >= 0)).sum()) for d in prepared)
    assert found > 0 and rec.obj_named.sum() == found
    rows = rec.obj_cluster[rec.obj_cluster >= 0]
    assert np.array_equal(rec.gt_class[rows], rec.obj_class[rec.obj_cluster >= 0])
    f = tmp_path / "oof.npz"
    rec.save(f)
    with np.load(f) as z:
        assert int(z["format_version"]) == FORMAT_VERSION
    back = OOFRecords.load(f)
    for k, v in rec.arrays().items():
        assert np.array_equal(getattr(back, k), v), k
    # a file of the old layout (no version) loads as version 1; a newer one is refused
    arrays = rec.arrays()
    np.savez(tmp_path / "old.npz", **arrays)
    assert OOFRecords.load(tmp_path / "old.npz").version == 1
    np.savez(tmp_path / "new.npz", **arrays, format_version=FORMAT_VERSION + 1)
    with pytest.raises(RecordError, match="new.npz: format version"):
        OOFRecords.load(tmp_path / "new.npz")
    np.savez(tmp_path / "bad.npz", frame=arrays["frame"])
    with pytest.raises(RecordError, match="not an out-of-fold record file: no "):
        OOFRecords.load(tmp_path / "bad.npz")


# --- reports ----------------------------------------------------------------------------------

def test_result_files_name_their_command_data_and_date(tmp_path):
    md = write_results("x", "A title", "| a |\n|---|\n| 1 |", "python scripts/eval/x.py --k 1", "the data",
                       {"named": 3}, folder=tmp_path)
    text = md.read_text()
    assert text.startswith("# A title\n")
    assert "- command: `python scripts/eval/x.py --k 1`" in text and "- data: the data" in text
    assert "- date: 20" in text and text.rstrip().endswith("| 1 |")
    js = json.loads((tmp_path / "x.json").read_text())
    assert js["summary"] == {"named": 3} and js["command"].endswith("--k 1")


def test_recording_keeps_stdout_and_writes_only_on_success(tmp_path, capsys):
    with recording("r", "T", "scripts/bench/r.py", "d", ["--a"], folder=tmp_path) as rec:
        print("| table |")
        rec.summary = {"hz": 2.0}
    assert "| table |" in capsys.readouterr().out
    assert "| table |" in (tmp_path / "r.md").read_text()
    assert json.loads((tmp_path / "r.json").read_text())["summary"] == {"hz": 2.0}
    with pytest.raises(RuntimeError):
        with recording("s", "T", "scripts/bench/s.py", "d", [], folder=tmp_path):
            print("half")
            raise RuntimeError
    assert not (tmp_path / "s.md").exists()


def test_headline_goes_between_the_markers_or_fails(tmp_path):
    from delis.experiments.report import headline_table

    write_results("eval_real", "t", "b", "python scripts/eval/eval_real.py", "d",
                  {"objects": 10, "named": 8, "found": 9, "fa_camera_per_scan": 0.25, "fa_360_per_scan": None,
                   "car_bev_ap_r40": 71.25, "car_bev_ap_r11": None, "folds": 4, "scans": {"camera": 7},
                   "kitti_ap": {"Car": {"bev": {"R40": 71.25, "R11": 55.0}, "3d": {"R40": 20.0, "R11": 30.04},
                                        "n_gt_moderate": 12},
                                "Pedestrian": {"bev": {"R40": None, "R11": None}, "3d": {"R40": None, "R11": None},
                                               "n_gt_moderate": 0}},
                   "by_class": {"Car": [6, 6], "Pedestrian": [2, 3], "Cyclist": [0, 1]},
                   "by_band": {"0-20m": [5, 5], "20-40m": [3, 5]}}, folder=tmp_path)
    write_results("bench_run", "t", "b", "python scripts/bench/bench_run.py", "d",
                  {"median_ms": 150.0, "hz": 6.67}, folder=tmp_path)
    table = headline_table(tmp_path)
    assert "80% (8/10)" in table and "0.25" in table and "150 ms (6.7 Hz)" in table
    ap_row = [r for r in table.splitlines() if "KITTI AP" in r]
    assert len(ap_row) == 1 and "| 55.0 / 30.0, - |" in ap_row[0] and "12 moderate cars, 0 pedestrians" in ap_row[0]
    assert "100% / 67% / 0%" in table and "100% at 0-20m, 60% at 20-40m" in table and "7 scans, 4 folds" in table
    assert "locked" not in table  # a run without --report-locked
    locked = {"folds": ["drive_x"], "scans": 1,
              "bundled": {"objects": 9, "named": 7, "found": 9, "fa_camera_per_scan": 1.0},
              "fold": {"objects": 9, "named": 6, "found": 9, "fa_camera_per_scan": 0.0}}
    write_results("eval_real", "t", "b", "python scripts/eval/eval_real.py --report-locked", "d",
                  {**json.loads((tmp_path / "eval_real.json").read_text())["summary"], "locked": locked},
                  folder=tmp_path)
    row = [r for r in headline_table(tmp_path).splitlines() if "the locked drive" in r]
    assert len(row) == 1 and "78% (7/9), 1.00 false alarms" in row[0] and "67% (6/9), 0.00" in row[0]
    assert "drive_x, 1 scan(s)" in row[0]
    assert "training seed" not in headline_table(tmp_path)   # no ensemble.json
    seeds = {"1": {"objects": 10, "named": 8, "fa_camera_per_scan": 0.25},
             "2": {"objects": 10, "named": 7, "fa_camera_per_scan": 0.375}}
    write_results("ensemble", "t", "b", "python scripts/eval/ensemble.py", "d",
                  {"default_seed": 1, "seeds": seeds}, folder=tmp_path)
    row = [r for r in headline_table(tmp_path).splitlines() if "training seed" in r]
    assert len(row) == 1 and "7-8 of 10 / 0.25-0.38" in row[0] and "seeds 1, 2" in row[0]
    write_results("ensemble", "t", "b", "python scripts/eval/ensemble.py", "d",   # another recipe's seeds
                  {"default_seed": 2, "seeds": seeds}, folder=tmp_path)
    assert "training seed" not in headline_table(tmp_path)
    readme = tmp_path / "README.md"
    readme.write_text("# delis\n\n<!-- headline:start -->\nstale\n<!-- headline:end -->\n\nmore\n")
    assert update_headline(readme, table)
    text = readme.read_text()
    assert "stale" not in text and "80% (8/10)" in text and text.endswith("<!-- headline:end -->\n\nmore\n")
    assert not update_headline(readme, table)  # the same figures: nothing to write
    for bad in ("# no markers\n", "<!-- headline:end -->\n<!-- headline:start -->\n",
                "<!-- headline:start -->\n<!-- headline:start -->\n<!-- headline:end -->\n"):
        readme.write_text(bad)
        with pytest.raises(ReportError, match="README.md: "):
            update_headline(readme, table)
        assert readme.read_text() == bad


# --- bundled files --------------------------------------------------------------------------

def test_the_recipes_agree_with_the_bundled_files_and_stamp_them(tmp_path):
    from delis.experiments import _lib as L
    from delis.experiments.bundle import provenance, read_provenance, recipe_mismatches, stamp_npz
    from delis.experiments.recipe import BundledRecipe, ShapeRecipe, TrainRecipe

    weights = REPO / "delis" / "classify" / "weights"
    shape_meta = L.ShapeModel.load(weights / "shape_gb.npz").meta
    assert recipe_mismatches(ShapeRecipe(), shape_meta) == []
    assert recipe_mismatches(ShapeRecipe(pointnet_weight=(0.9, 0.5)), shape_meta) == \
        ["near: the file says 0.5, the recipe 0.9"]
    assert recipe_mismatches(ShapeRecipe(misc_bias=0.0), shape_meta) == \
        ["misc_logit_bias: the file says 1.0, the recipe 0.0"]
    npz = weights / "delis_pointnet.npz"
    with np.load(npz) as z:
        pn_meta = json.loads(str(z["meta"]))["meta"]  # the checkpoint's meta, as the export keeps it
    assert recipe_mismatches(BundledRecipe(), pn_meta) == []
    assert recipe_mismatches(BundledRecipe(train=TrainRecipe(epochs=40, patience=8, max_background=7)), pn_meta)
    f = tmp_path / "shape_gb.npz"
    shutil.copy(weights / "shape_gb.npz", f)
    (tmp_path / "input.bin").write_bytes(b"abc")
    prov = provenance(ShapeRecipe(), {"scan": tmp_path / "input.bin", "gone": tmp_path / "no"}, "cmd", tmp_path)
    stamp_npz(f, prov)
    got = read_provenance(f)
    assert got["recipe"]["pointnet_weight"] == [0.5, 0.5] and got["recipe_type"] == "ShapeRecipe"
    assert got["inputs"]["scan"] == {"path": "input.bin", "sha256":
                                     "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"}
    assert got["inputs"]["gone"]["sha256"] is None
    with np.load(weights / "shape_gb.npz") as a, np.load(f) as b:
        assert set(a.files) == set(b.files)
        assert all(np.array_equal(a[k], b[k]) for k in a.files if k != "meta")
    assert L.ShapeModel.load(f).meta["pointnet_weight"] == shape_meta["pointnet_weight"]
    # --combination: the recipe's weight and prior into the meta, every tree as it was
    from delis.experiments.bundle import set_combination

    g = tmp_path / "combo"
    g.mkdir()
    shutil.copy(weights / "shape_gb.npz", g / "shape_gb.npz")
    meta = set_combination(g, "cmd")
    assert recipe_mismatches(ShapeRecipe(), L.ShapeModel.load(g / "shape_gb.npz").meta) == []
    assert meta["provenance"]["combination_before"]["misc_logit_bias"] == shape_meta["misc_logit_bias"]
    with np.load(weights / "shape_gb.npz") as a, np.load(g / "shape_gb.npz") as b:
        assert all(np.array_equal(a[k], b[k]) for k in a.files if k != "meta")


# --- the scripts: thin, and standing alone -------------------------------------------------------

SCRIPTS = sorted((REPO / "scripts").rglob("*.py"))


def test_no_script_imports_another_script_or_a_test_or_edits_sys_path():
    names = {p.stem for p in SCRIPTS} | {p.stem for p in (REPO / "tests").rglob("*.py")} | {"_sources", "_box_data"}
    assert SCRIPTS and {p.parent.name for p in SCRIPTS} == {"build", "eval", "bench"}
    for p in SCRIPTS:
        src = p.read_text()
        assert "sys.path" not in src, p
        assert '"shared"' not in src and "'shared'" not in src, f"{p}: use delis.experiments.data.data_root"
        for node in ast.walk(ast.parse(src)):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            for m in mods:
                assert m.split(".")[0] not in names, f"{p} imports {m}"


def test_eval_real_entry_point_runs_from_anywhere(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "eval" / "eval_real.py"), "--help"],
                       capture_output=True, text=True, cwd=tmp_path, env=env, timeout=60)
    assert r.returncode == 0 and "--fold-by" in r.stdout and "DELIS_DATA" in r.stdout


def test_stage_key_follows_the_stage_sources(monkeypatch):
    from delis.experiments import _lib as L
    from delis.experiments.prepare import stage_key

    key = stage_key(L.PipelineConfig())
    assert len(key) == 12 and key == stage_key(L.PipelineConfig())
    monkeypatch.setattr(L, "STAGE_SOURCES", L.STAGE_SOURCES + ("moved/away.py",))
    with pytest.raises(L.DelisError, match="moved/away.py"):
        stage_key(L.PipelineConfig())


def test_tracking_sources_name_each_sequence_s_drive(tmp_path):
    md = tmp_path / "SOURCES.md"
    md.write_text("- Tracking sequence 0000 is KITTI raw drive **2011_09_26_drive_0005_sync**; frame i is raw frame i.\n"
                  "- Tracking 0006 is raw drive **2011_09_26_drive_0018_sync**. Object frames ...\n")
    assert D.tracking_drives(md) == {"0000": "2011_09_26_drive_0005", "0006": "2011_09_26_drive_0018"}
    with pytest.raises(D.DataError, match="tracking sequence"):
        D.tracking_drives(tmp_path / "missing.md")


@pytest.mark.realdata
def test_tracking_sequences_and_every_semantic_sequence_are_folds_of_their_own_place():
    root = need(D.data_root() / "tracking" / "training").parent.parent
    scans = D.real_scans(root, raw_step=5)
    tracking = [s for s in scans if s.source == "tracking"]
    seq_drive = D.tracking_drives(root / "tracking" / "SOURCES.md")
    assert tracking and {s.drive for s in tracking} <= set(seq_drive.values())
    for s in tracking:   # a place fold holds every drive of its place, here and in the object frames
        assert s.drive in s.fold.split("+")
        others = {o.fold for o in scans if o.drive == s.drive}
        assert others == {s.fold}
    semantic = {s.drive for s in scans if s.source == "semantic"}
    assert semantic == {f"semantic_{p.name}" for p in D.Layout(root).semantic_sequences}
    keys = [(s.source, s.frame) for s in scans]
    assert len(keys) == len(set(keys))
    scan = tracking[0].dataset[tracking[0].index]
    assert len(scan.extra["gt_track_ids"]) == sum(o.type != "DontCare" for o in scan.objects)


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity on this system")
def test_the_benchmarks_pin_themselves_to_one_core():
    from delis.experiments.bench import pin_cpu

    allowed = os.sched_getaffinity(0)
    try:
        assert pin_cpu(-1) == "" and os.sched_getaffinity(0) == allowed
        assert pin_cpu(None) == f"pinned to core {max(allowed)}" and os.sched_getaffinity(0) == {max(allowed)}
        with pytest.raises(SystemExit, match="may run on cores"):
            pin_cpu(10_000)
    finally:
        os.sched_setaffinity(0, allowed)


def test_self_training_takes_only_sure_unlabelled_segments_of_the_training_folds(prepared):
    from delis.experiments import _lib as L
    from delis.experiments.selftrain import pseudo_labels, unlabelled_rows

    rows, cls = pseudo_labels(np.array([[0.96, 0.02, 0.01, 0.01], [0.5, 0.3, 0.1, 0.1], [0.0, 0.0, 0.05, 0.95]]),
                              0.95)
    assert rows.tolist() == [0, 2] and cls.tolist() == [0, 3]
    rows, cls = pseudo_labels(np.array([[0.96, 0.02, 0.01, 0.01], [0.0, 0.0, 0.05, 0.95]]), 0.9, misc=False)
    assert rows.tolist() == [0] and cls.tolist() == [0]
    held = {prepared[0].fold}
    U = unlabelled_rows(prepared, held)
    n = sum(int((d.labels_kind == L.UNLABELLED).sum()) for d in prepared if d.fold not in held)
    assert U.shape == (n, len(L.SHAPE_FEATURES)) and n > 0
    assert len(unlabelled_rows(prepared, {d.fold for d in prepared})) == 0


def test_self_training_threshold_is_chosen_on_the_other_folds(prepared):
    from delis.experiments.selection import nested_choice

    perfect = {d.key: _perfect(d) for d in prepared}
    misc = {d.key: np.tile([0.0, 0.0, 0.0, 1.0], (len(d.boxes), 1)) for d in prepared}
    out, chosen, overall = nested_choice(prepared, {None: misc, (0.9, True): perfect})
    assert set(chosen) == {d.fold for d in prepared} and set(chosen.values()) == {(0.9, True)} and overall == (0.9, True)
    assert all(np.array_equal(out[d.key], perfect[d.key]) for d in prepared)
    # a fold's own scans do not vote: with the perfect names on one fold only, that fold keeps none
    only = {d.key: (perfect if d is prepared[0] else misc)[d.key] for d in prepared}
    _, chosen, _ = nested_choice(prepared, {None: misc, (0.9, True): only})
    assert chosen[prepared[0].fold] is None and chosen[prepared[1].fold] == (0.9, True)


def test_pseudo_clusters_are_the_sure_unlabelled_segments_with_their_points(prepared):
    from delis.experiments import _lib as L
    from delis.experiments.prepare import split_points
    from delis.experiments.selftrain import pseudo_clusters

    class Sure:  # names every segment Car at 0.95, the one of most points Misc at 0.99
        def predict_proba(self, X):
            p = np.tile([0.95, 0.02, 0.02, 0.01], (len(X), 1))
            p[np.argmax(X[:, L.SHAPE_FEATURES.index("log_points")])] = [0.0, 0.0, 0.01, 0.99]
            return p

    held = {prepared[0].fold}
    ps = pseudo_clusters(prepared, held, Sure(), 0.9, misc=False)
    want = [d for d in prepared if d.fold not in held and (d.labels_kind == L.UNLABELLED).sum()]
    assert want, "the sample scans have segments outside the camera's view"
    n = sum(int((d.labels_kind == L.UNLABELLED).sum()) - 1 for d in want)
    assert len(ps) == n and set(ps.labels.tolist()) == {0} and set(ps.kinds) == {"pseudo"}
    d = want[0]
    first = np.flatnonzero(d.labels_kind == L.UNLABELLED)
    pts = split_points(d.cl_points, d.cl_offsets)
    assert any(np.array_equal(ps.points[0], pts[i]) for i in first[:2])
    assert ps.context.shape == (n, d.context.shape[1])
    assert len(pseudo_clusters(prepared, held, Sure(), 0.9, misc=True)) == n + len(want)


@pytest.mark.realdata
def test_held_out_tracking_finds_every_sequence_and_scores_a_track_run(tmp_path):
    from delis.classify.checkpoint import BUNDLED_MODEL
    from delis.experiments.heldout_tracking import (FoldModels, evaluate, motion_label, naming_table, sequence_inputs,
                                                    sequence_label, track)

    root = need(D.data_root() / "tracking" / "training").parent.parent
    scans = D.real_scans(root, raw_step=5)
    inputs = sequence_inputs(scans, root)
    seqs = [s for v in inputs.values() for s in v]
    assert len(seqs) == len(set(seqs))
    for s in scans:   # every sequence scan's fold lists its sequence, and no other fold has a sequence
        if s.source == "tracking":
            assert f"{D.Layout(root).tracking}#{s.dataset.sequence_of(s.index)}" in inputs[s.fold]
        elif s.source == "raw":
            assert str(D.Layout(root).raw) in inputs[s.fold]
    assert set(inputs) == {s.fold for s in scans if s.source in ("raw", "tracking")}
    # the shortest sequence, tracked by the command with a checkpoint and scored as delis eval does
    short = min((s for s in seqs if "#" in s), key=lambda s: sum(1 for _ in (root / "tracking" / "training" / "velodyne"
                                                                           / s.rsplit("#", 1)[1]).glob("*.bin")))
    m = FoldModels("any", BUNDLED_MODEL, (0.5, 0.5), 1.0, 0.0, 0.0)
    track(m, short, tmp_path / "out")
    (rep,) = evaluate(short, tmp_path / "out")["sequences"].values()
    fn = rep["found_named"]
    assert fn["scans"] == len(list((tmp_path / "out").glob("*.npz"))) and fn["objects"] > 0
    assert 0 <= fn["single"] <= fn["found"] <= fn["objects"] and rep["mot"]["centre_2m"]
    name = f"{sequence_label(short)} ({motion_label(short)})"
    assert name == f"tracking {short.rsplit('#', 1)[1]} (clusters)"
    head, _, row = naming_table([(name, m, fn)])
    assert head.count("|") == row.count("|") and row.startswith(f"| {name} | 0.5 / 0.5, 1 | {fn['scans']} | {fn['objects']} |")
    with pytest.raises(Exception, match="delis track failed"):
        track(m, str(tmp_path / "no_such_input"), tmp_path / "bad")


def test_simulated_sensor_scenes_are_made_anew_when_the_simulator_changes(monkeypatch, tmp_path):
    import delis.simulate.writer as W
    from delis.experiments import prepare
    from delis.experiments.sensors import simulated

    made = []

    def fake(out, scenes, seed, sensor=None, overwrite=False):
        made.append(Path(out).name)
        (Path(out) / "velodyne").mkdir(parents=True, exist_ok=True)
        for i in range(scenes):
            (Path(out) / "velodyne" / f"{i:06d}.bin").write_bytes(b"")

    monkeypatch.setattr(W, "simulate", fake)
    a = simulated(tmp_path, "vlp16", 2, 0)
    assert simulated(tmp_path, "vlp16", 2, 0) == a and len(made) == 1   # reused
    monkeypatch.setattr(prepare, "simulator_key", lambda: "another")
    b = simulated(tmp_path, "vlp16", 2, 0)
    assert b != a and b.name.endswith("_simanother") and len(made) == 2


def test_the_sensor_tables_spread_is_computed_from_the_results():
    from delis.experiments.sensors import spread

    def m(found, n, fa, scans=4):
        return {"Car": {"n": n, "found": found, "named": found // 2}, "Pedestrian": {"n": 0}, "false_alarms": fa,
                "scans": scans}

    res = {"a": {"own": m(9, 10, 1)}, "b": {"own": m(7, 10, 2), "trained": m(10, 10, 40)}}
    assert spread(res, "own", "Car") == "70-90" and spread(res, "own", "Car", "named") == "30-40"
    assert spread(res, "own") == "0.25-0.50" and spread(res, "trained") == "10.00"
    assert spread(res, "own", "Pedestrian") == "-" and spread(res, "nothing") == "-"


def test_objects_gap_to_their_nearest_neighbour_by_band():
    from delis.experiments.sensors import gap_band, object_gaps

    box = lambda x, y, l=0.6, w=0.6: np.array([x, y, 0.9, l, w, 1.8, 0.0])
    objects = [("Pedestrian", np.arange(30), box(10, 0)), ("Pedestrian", np.arange(30), box(10, 0.65)),
               ("Car", np.arange(30), box(10, 3.0, 4.0, 1.8)), ("DontCare", np.arange(0), box(10, 1.4)),
               ("Cyclist", np.arange(30), box(30, 0))]
    gaps = object_gaps(objects)
    np.testing.assert_allclose(gaps[:3], [0.05, 0.05, 3.0 - 0.9 - 0.65 - 0.3], atol=1e-9)
    assert np.isinf(gaps[3]) and gaps[4] > 17   # a DontCare region is nobody's neighbour
    assert [gap_band(g) for g in (0.05, 0.2, 0.3, np.inf)] == ["< 0.1 m", "0.1-0.3 m", ">= 0.3 m", ">= 0.3 m"]


def test_recall_reweighted_to_the_real_gaps():
    from delis.experiments.sensors import band_counts, gap_table, reweighted

    near, mid, far = "< 0.1 m", "0.1-0.3 m", ">= 0.3 m"
    ped = {"n": 20, "found": 14, f"n {near}": 10, f"found {near}": 5, f"n {far}": 10, f"found {far}": 9}
    res = {"p": {"own": {"Pedestrian": ped, "Cyclist": {"n": 0}}}}
    real = {"a": {"Pedestrian": {"n": 4, f"n {near}": 1, f"n {far}": 3}}, "b": {"Pedestrian": {"n": 1, f"n {mid}": 1}}}
    assert band_counts([{"Pedestrian": ped}], "Pedestrian", near) == (5, 10) and band_counts(real.values(), "Pedestrian", near, "n")[0] == 1
    # the mid band has no simulated pedestrian: it is left out, 1 near and 3 far views weigh the rest
    assert reweighted(res, real, "Pedestrian") == f"{100 * (0.5 * 1 + 0.9 * 3) / 4:.0f}"
    assert reweighted(res, real, "Cyclist") == "-"
    t = gap_table(res, real)
    assert "| p | Pedestrian | 50% (5/10) | -- | 90% (9/10) |" in t
    assert "| all | Pedestrian | 20% (1/5) | 20% (1/5) | 60% (3/5) |" in t


@pytest.mark.realdata
def test_real_objects_gaps_are_counted_on_the_shared_data():
    from delis.experiments.sensors import real_gap_counts, real_sources

    root = need(REPO.parent / "shared" / "kitti")
    src = real_sources(root)
    assert "object" in src
    got = real_gap_counts({"object": src["object"]})["object"]
    for d in got.values():   # every counted view falls in one band
        assert d.get("n", 0) == sum(v for k, v in d.items() if k.startswith("n ") and k != "n")
    assert got["Car"]["n"] > 0


def test_the_joint_weight_rule_trusts_the_model_that_names_right(prepared):
    from delis.experiments.selection import WEIGHT_GRID, joint_weights, nested_weights

    right = {d.key: _perfect(d) for d in prepared}
    car = {d.key: np.tile([0.91, 0.03, 0.03, 0.03], (len(d.boxes), 1)) for d in prepared}  # trees: all Car
    out, chosen, every = joint_weights(prepared, right, car)
    assert set(chosen) == {d.fold for d in prepared} and set(every) == set(WEIGHT_GRID)
    # too little weight on the PointNet names fewer (the trees' false Cars need a higher prior)
    most = max(n for n, ok, _ in every.values() if ok)
    assert min(n for n, _, _ in every.values()) < most
    for w in chosen.values():   # each fold takes the first of the most named (here, on every fold)
        assert every[w][0] == most and w == next(v for v in WEIGHT_GRID if every[v][0] == most)
    same, _, _, _ = nested_weights(prepared, right, car)
    assert set(out) == set(same) and all(out[k].shape == same[k].shape for k in out)


def _track_frames():
    """Two scans of one car's track (first far and Misc, then near and Car) and a background track
    that is once surely a Car: frame records as evaluate.tracking's read_sequences gives them."""
    names = ["Car", "Pedestrian", "Cyclist", "Misc"]
    obj = {"type": "Car", "status": "found", "range": 20.0, "cluster": 0}
    return [
        {"class_names": names, "track_ids": np.array([0, 1]), "n_points": np.array([30, 40]),
         "class_scores": np.array([[0.2, 0, 0, 0.8], [0.95, 0, 0, 0.05]]), "single": np.array([3, 0]),
         "objects": [obj], "background": np.array([False, True])},
        {"class_names": names, "track_ids": np.array([0, 1]), "n_points": np.array([400, 40]),
         "class_scores": np.array([[0.9, 0, 0, 0.1], [0.1, 0, 0, 0.9]]), "single": np.array([0, 3]),
         "objects": [obj], "background": np.array([False, True])},
        {"class_names": names, "track_ids": np.array([0, 1]), "n_points": np.array([60, 40]),
         "class_scores": np.array([[0.3, 0, 0, 0.7], [0.1, 0, 0, 0.9]]), "single": np.array([3, 3]),
         "objects": [obj], "background": np.array([False, True])},
    ]


def test_online_rules_name_tracks_by_their_views_so_far():
    from delis.evaluate.tracking import found_and_named, track_namings
    from delis.experiments import online_rules as R

    rules = R.family()
    shipped = R.apply(_track_frames(), rules[R.SHIPPED])
    frames = _track_frames()
    track_namings(frames)
    assert shipped == found_and_named(frames)   # the shipped rule is delis track's own
    alone = R.apply(_track_frames(), rules["the view alone"])
    assert (alone["online"], alone["false_alarms"]["online"]) == (1, 1)   # the near view only; the sure background once
    keep = R.apply(_track_frames(), rules["sticky: 1 view >= 0.9"])
    # the car keeps its name from the near view on (2 of 3) and the background track keeps Car (3 alarms)
    assert (keep["online"], keep["false_alarms"]["online"]) == (2, 3)
    assert R.apply(_track_frames(), rules["sticky: 2 views >= 0.9"])["online"] == 1
    keep_else = R.apply(_track_frames(), rules["sticky: 1 view >= 0.9, else half and half"])
    assert (keep_else["online"], keep_else["false_alarms"]["online"]) == (2, 3)
    # the shipped rule is the family's sticky rule at delis track's settings, and the rule it
    # replaced keeps no name: the background track's sure Car is its first view only
    assert shipped == R.apply(_track_frames(), rules["sticky: 1 view >= 0.7, else half and half, "
                                                     "while the view gives it >= 0.01"])
    half = R.apply(_track_frames(), rules[R.HALF])
    assert (half["online"], half["false_alarms"]["online"]) == (1, 1)
    # a kept name gives way where the view rules it out, and comes back after
    plaus = R.sticky_while_plausible(0.9, 1, 0.05)
    st = {}
    assert [plaus(st, np.array(p), 100, 3) for p in ([0.95, 0, 0, 0.05], [0.01, 0, 0, 0.99],
                                                     [0.1, 0, 0, 0.9])] == [0, 3, 0]
    # before a name is kept it names as the old shipped rule did (half and half), not as the view alone
    rule, state = R.sticky_else_half(0.9, 1), {}
    assert rule(state, np.array([0.1, 0, 0, 0.9]), 400, 3) == 3
    assert rule(state, np.array([0.6, 0, 0, 0.4]), 20, 3) == 3 and R.single({}, np.array([0.6, 0, 0, 0.4]), 20, 3) == 0
    assert rule(state, np.array([0.95, 0, 0, 0.05]), 20, 3) == 0 and rule(state, np.array([0, 0, 0, 1.0]), 400, 3) == 0
    ev = R.evidence(_track_frames())
    assert ev == {"object_tracks": 1, "object_tracks_dense_misc": 0, "object_tracks_background": 0,
                  "background_tracks": 1, "background_tracks_sure": 1}


def test_online_rule_is_chosen_on_the_other_sequences_within_their_false_alarms():
    from delis.experiments.online_rules import SHIPPED, nested_choice

    def fn(named, fa, single_fa):
        return {"online": named, "false_alarms": {"online": fa, "single": single_fa}}

    table = {("a", SHIPPED): fn(5, 1, 2), ("a", "keep"): fn(9, 3, 2), ("a", "vote"): fn(6, 2, 2),
             ("b", SHIPPED): fn(5, 1, 1), ("b", "keep"): fn(9, 1, 1), ("b", "vote"): fn(4, 0, 1)}
    # for a: on b, keep names most within b's budget; for b: on a, keep is over a's budget, vote names more than shipped
    assert nested_choice(table, ["a", "b"], [SHIPPED, "keep", "vote"]) == {"a": "keep", "b": "vote"}


def _side_of_a_car(range_m: float) -> np.ndarray:
    """A car's flank 4 m long and 1.4 m tall at ``range_m`` ahead, sampled on the HDL-64E's grid."""
    y = []
    for a in np.arange(-np.degrees(2.0 / range_m), np.degrees(2.0 / range_m), 0.18):
        for e in np.arange(-8.0, 0.0, 0.4):
            yy = range_m * np.tan(np.radians(a))
            z = range_m * np.tan(np.radians(e))
            if -1.73 <= z <= -0.33:
                y.append((range_m, yy, z))
    return np.asarray(y, np.float32)


def test_range_copies_keep_the_shape_and_lose_points_as_a_farther_sensor_would():
    from delis.experiments.range_copies import MIN_COPY_POINTS, CountCurve, far_copy

    near = _side_of_a_car(10.0)
    ctx = np.array([1.0, 0.25, 0.1, 0.0, 0.0, 10.0, np.log1p(len(near))])
    q, c = far_copy(near, ctx, 2.0, np.random.default_rng(0))
    # moved out along its ray, the same size, about a quarter of the points (half the rings, half the columns)
    assert np.hypot(*q[:, :2].mean(0)) == pytest.approx(20.0, abs=0.1) and c[5] == pytest.approx(20.0, abs=0.1)
    assert np.ptp(q[:, 1]) == pytest.approx(np.ptp(near[:, 1]), abs=0.1)
    assert np.ptp(q[:, 2]) == pytest.approx(np.ptp(near[:, 2]), abs=0.15)
    assert 0.18 < len(q) / len(near) < 0.32
    near_rings = len(np.unique(np.round(np.degrees(np.arctan2(near[:, 2], near[:, 0])) / 0.4)))
    assert abs(c[3] - near_rings / 2) <= 1.5 and c[4] == pytest.approx(np.degrees(4.0 / 20.0), abs=0.4)
    assert c[1] == ctx[1] and c[2] == ctx[2] and c[6] == pytest.approx(np.log1p(len(q)))
    # thinned to what real objects keep there; too few left: no copy
    q2, c2 = far_copy(near, ctx, 2.0, np.random.default_rng(0), keep=0.1)
    assert len(q2) == round(0.1 * len(near)) and c2[6] == pytest.approx(np.log1p(len(q2)))
    assert far_copy(near[:40], ctx, 2.0, np.random.default_rng(0), keep=MIN_COPY_POINTS / 80) is None
    # the count curve recovers the law it is fitted on, and its ratio does not depend on the class
    r = np.linspace(5, 40, 50)
    cls = np.arange(50) % 3
    n = np.exp(np.array([9.0, 7.0, 8.0])[cls] - 0.5 * np.log(r) - 0.3 * np.log(r) ** 2)
    curve = CountCurve.fit(cls, r, n, 4)
    assert curve.b1 == pytest.approx(-0.5, abs=1e-6) and curve.b2 == pytest.approx(-0.3, abs=1e-6)
    assert curve.a[3] == 0 and curve.ratio(np.array(10.0), np.array(20.0)) == pytest.approx(
        np.exp(-0.5 * np.log(2) - 0.3 * (np.log(20) ** 2 - np.log(10) ** 2)))


def test_range_copies_come_only_from_the_training_folds_objects(prepared):
    from delis.experiments import _lib as L
    from delis.experiments.range_copies import copy_rows

    X, y, st = copy_rows(prepared, set(), True, 1)
    assert len(y) > 0 and X.shape == (len(y), len(L.SHAPE_FEATURES)) and set(y) <= {0, 1, 2}
    assert (st[:, 1] <= 40.5).all() and (st[:, 2] >= 10).all()
    # a held-out fold lends nothing: the copies are those of the other folds alone
    held = {prepared[0].fold}
    X1, y1, _ = copy_rows(prepared, held, True, 1)
    X2, y2, _ = copy_rows([d for d in prepared if d.fold not in held], set(), True, 1)
    assert np.array_equal(y1, y2) and np.array_equal(X1, X2, equal_nan=True) and len(y1) < len(y)
    X, y, st = copy_rows(prepared, {d.fold for d in prepared}, False, 1)
    assert len(y) == 0 and X.shape == (0, len(L.SHAPE_FEATURES))
