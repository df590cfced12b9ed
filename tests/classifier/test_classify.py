"""delis classify / delis run: cluster files (JSON Lines, --report), segment files, the bundled model."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from click.testing import CliRunner

torch = pytest.importorskip("torch")

from conftest import CALIB_TEXT, SHARED, need, synthetic_scan, tiny_checkpoint, write_object_root  # noqa: E402
from delis.cli import cli  # noqa: E402
from delis.classify.checkpoint import BUNDLED_MODEL  # noqa: E402
from delis.classes import CLASSES
from delis.io.clusterfile import THESIS_CLASSES  # noqa: E402

VAL = SHARED / "delis_clusters" / "val.npz"


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    """An untrained tiny model with settled batch-norm statistics: the outputs are arbitrary
    but deterministic, which is all the plumbing tests need."""
    return tiny_checkpoint(tmp_path_factory.mktemp("model") / "tiny.pt")


def _clusters(path, labels: bool):
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(12, 64, 3)).astype(np.float32) * rng.uniform(0.2, 2, (12, 1, 3))
    arrays = {"points": pts + np.array([10, 0, 0], np.float32)}
    if labels:
        arrays["label"] = np.arange(12) % 4  # thesis order: Cyclist, Car, Pedestrian, Misc
        arrays["class_names"] = np.array(THESIS_CLASSES)
    np.savez(path, **arrays)
    return path


def _jsonl(text):
    return [json.loads(line) for line in text.splitlines() if line.startswith("{")]


def test_classify_a_cluster_file_without_labels(tmp_path, tiny_model):
    f = _clusters(tmp_path / "c.npz", labels=False)
    r = CliRunner().invoke(cli, ["classify", str(f), "--model", tiny_model])
    assert r.exit_code == 0, r.output
    recs = _jsonl(r.stdout)
    assert [x["cluster"] for x in recs] == list(range(12))
    for x in recs:
        assert x["class"] in CLASSES and "label" not in x
        assert set(x["scores"]) == set(CLASSES)
        assert x["score"] == max(x["scores"].values())
        assert abs(sum(x["scores"].values()) - 1) < 1e-3
    # same seed, same answer
    r2 = CliRunner().invoke(cli, ["classify", str(f), "--model", tiny_model])
    assert r2.stdout == r.stdout
    r3 = CliRunner().invoke(cli, ["classify", str(f), "--model", tiny_model, "--report"])
    assert r3.exit_code == 0 and "no labels" in r3.output


def test_classify_report_matches_the_json_lines(tmp_path, tiny_model):
    f = _clusters(tmp_path / "c.npz", labels=True)
    recs = _jsonl(CliRunner().invoke(cli, ["classify", str(f), "--model", tiny_model]).stdout)
    assert [x["label"] for x in recs] == [THESIS_CLASSES[i % 4] for i in range(12)]  # mapped by name
    r = CliRunner().invoke(cli, ["classify", str(f), "--model", tiny_model, "--report"])
    assert r.exit_code == 0, r.output
    assert not _jsonl(r.stdout)  # the report replaces the JSON Lines
    n_right = sum(x["class"] == x["label"] for x in recs)
    assert f"Accuracy: {100 * n_right / 12:.1f}% ({n_right}/12 clusters)" in r.stdout
    for c in CLASSES:  # each confusion row: counts of predictions for that true class
        row = re.search(rf"^{c}\s+(\d+)\s+(\d+)\s+(\d+)\s+(\d+)\s+(\d+)", r.stdout, re.M)
        assert row, r.stdout
        want = [sum(1 for x in recs if x["label"] == c and x["class"] == p) for p in CLASSES]
        assert [int(v) for v in row.groups()[:4]] == want and int(row.group(5)) == 3


def test_classify_segments_and_run_write_npz_and_kitti_labels(tmp_path, tiny_model):
    root = write_object_root(tmp_path / "obj", {"000007": synthetic_scan(0)}, CALIB_TEXT)
    runner = CliRunner()
    r = runner.invoke(cli, ["segment", str(root), "--out", str(tmp_path / "segs"), "--no-jsonl"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(cli, ["classify", str(tmp_path / "segs" / "000007.npz"), "--out", str(tmp_path / "pred"),
                            "--model", tiny_model])
    assert r.exit_code == 0, r.output
    recs = _jsonl(r.stdout)
    z = np.load(tmp_path / "pred" / "000007.npz")
    K = len(z["n_points"])
    assert K >= 3 and len(recs) == K
    assert z["class_scores"].shape == (K, 4) and list(z["class_names"]) == list(CLASSES)
    assert np.array_equal(z["class_ids"], z["class_scores"].argmax(1))
    assert np.allclose(z["scores"], z["class_scores"].max(1))
    assert [x["class"] for x in recs] == [CLASSES[i] for i in z["class_ids"]]
    lines = (tmp_path / "pred" / "000007.txt").read_text().splitlines()
    # two of the three boxes are in front of the camera (x > 0); the one behind is dropped
    assert 1 <= len(lines) < K
    for line in lines:
        f = line.split()
        assert len(f) == 16 and f[0] in CLASSES
        x1, y1, x2, y2 = map(float, f[4:8])
        assert x2 > x1 and y2 > y1
    # refuses to overwrite, then does with --overwrite
    args = ["classify", str(tmp_path / "segs" / "000007.npz"), "--out", str(tmp_path / "pred"), "--model", tiny_model]
    r = runner.invoke(cli, args)
    assert r.exit_code != 0
    assert runner.invoke(cli, args + ["--overwrite"]).exit_code == 0
    # delis run: the same clusters and classes in one pass
    r = runner.invoke(cli, ["run", str(root), "--out", str(tmp_path / "run"), "--model", tiny_model])
    assert r.exit_code == 0, r.output
    z2 = np.load(tmp_path / "run" / "000007.npz")
    assert np.array_equal(z2["class_ids"], z["class_ids"]) and np.allclose(z2["scores"], z["scores"], atol=1e-5)
    assert (tmp_path / "run" / "000007.txt").read_text() == (tmp_path / "pred" / "000007.txt").read_text()


def test_a_bad_model_file_is_a_clear_error(tmp_path):
    f = _clusters(tmp_path / "c.npz", labels=False)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a model")
    r = CliRunner().invoke(cli, ["classify", str(f), "--model", str(bad)])
    assert r.exit_code != 0 and str(bad) in str(r.exception)


@pytest.mark.realdata
def test_the_bundled_model_is_small_and_classifies_the_thesis_val_set():
    from delis.classify.classifier import Classifier
    from delis.evaluate.report import classification_figures
    from delis.io.clusterfile import load_cluster_file

    assert BUNDLED_MODEL.exists(), "the bundled model is missing"
    assert BUNDLED_MODEL.stat().st_size < 5 * 2 ** 20
    clf = Classifier(threads=1)
    assert clf.classes == CLASSES and clf.n_points == 128
    need(VAL)
    cs = load_cluster_file(VAL)
    probs = clf.predict_clusters(cs.points, seed=0)
    fig = classification_figures(cs.labels, probs.argmax(1))
    # the thesis reported 94.7%; the shape-feature gradient boosting baseline gets 97.1%; the bundled
    # width-0.125 model, trained on segments + crops + thesis + sim and chosen without this set, gets
    # 98.0% with its Misc prior (97.3% without), Misc the weakest class (93.8%: vans and trucks called Car)
    assert fig["accuracy"] >= 0.97, fig
    assert min(fig["per_class"].values()) >= 0.9, fig
    assert min(v for c, v in fig["per_class"].items() if c != "Misc") >= 0.95, fig


def test_the_bundled_model_takes_the_scan_context_and_says_what_it_was_trained_on():
    from delis.classify.classifier import Classifier
    from delis.context import CONTEXT_NAMES, N_CONTEXT

    clf = Classifier(threads=1)
    assert clf.n_context == N_CONTEXT
    assert clf.meta["context_features"] == list(CONTEXT_NAMES)
    kinds = clf.meta["data"]["counts_by_kind"]
    assert set(kinds) == {"cluster", "gt", "segment"}  # thesis clusters, GT crops, labelled segments
    assert sum(kinds["segment"].values()) > sum(kinds["gt"].values())  # segments are the main diet
    assert "thesis val not used" in clf.meta["selection"]


def test_the_cli_starts_without_torch():
    import subprocess
    import sys

    code = "import sys, delis.cli; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_boxes_are_completed_by_class():
    from delis.boxes import load_priors
    from delis.classify.classifier import Classifier
    from delis.pipeline import classify_segments
    from delis.io.segments import Segments

    priors = load_priors()["classes"]

    rng = np.random.default_rng(0)
    K = 6
    raw = rng.normal(size=(K, 128, 3)) * [0.3, 0.2, 0.4] + np.array([[8 + 2 * k, 1.0, -1.0] for k in range(K)])[:, None]
    raw = raw.astype(np.float32)
    fitted = np.array([[8 + 2 * k, 1.0, -1.0, 0.5, 0.4, 1.0, 0.0] for k in range(K)], np.float32)
    segs = Segments(labels=np.zeros(0, np.int32), centroids=raw.mean(1), n_points=np.full(K, 128, np.int32),
                    boxes=fitted.copy(), raw_points=raw, points=raw, frame="x")
    clf = Classifier(threads=1)  # the bundled model: these 0.6 x 0.4 x 1.6 m blobs look like pedestrians
    classify_segments(segs, clf, complete=False)
    assert np.array_equal(segs.boxes, fitted)
    classify_segments(segs, clf)
    names = [str(segs.class_names[i]) for i in segs.class_ids]
    for k, n in enumerate(names):
        if n in priors:  # a side under the prior's partial share is grown to the prior, never shrunk
            assert np.all(segs.boxes[k, 3:6] >= priors[n]["partial"] * np.array(priors[n]["size"]) - 1e-5)
            assert np.linalg.norm(segs.boxes[k, :2]) >= np.linalg.norm(raw[k, :, :2].mean(0)) - 0.05  # not nearer
        else:
            assert np.array_equal(segs.boxes[k], fitted[k])
    if hasattr(segs, "fitted_boxes"):
        assert np.array_equal(segs.fitted_boxes, fitted)
        classify_segments(segs, clf)  # completing twice starts from the fitted boxes again
        assert np.array_equal(segs.fitted_boxes, fitted)
    assert any(n in priors for n in names), names  # something was completed


def test_min_score_filters_the_kitti_txt_not_the_npz(tmp_path, tiny_model):
    root = write_object_root(tmp_path / "obj", {"000007": synthetic_scan(0)}, CALIB_TEXT)
    runner = CliRunner()
    base = ["run", str(root), "--model", tiny_model, "--no-jsonl"]
    assert runner.invoke(cli, base + ["--out", str(tmp_path / "all")]).exit_code == 0
    r = runner.invoke(cli, base + ["--out", str(tmp_path / "hi"), "--min-score", "1.0"])
    assert r.exit_code == 0, r.output
    z_all, z_hi = np.load(tmp_path / "all" / "000007.npz"), np.load(tmp_path / "hi" / "000007.npz")
    assert np.array_equal(z_all["class_ids"], z_hi["class_ids"])  # the npz keeps every cluster
    assert (tmp_path / "all" / "000007.txt").read_text().strip()
    assert (tmp_path / "hi" / "000007.txt").read_text().strip() == ""  # no softmax score reaches 1.0
    assert runner.invoke(cli, base + ["--out", str(tmp_path / "x"), "--min-score", "2"]).exit_code != 0


def test_misc_bias_is_a_prior_on_the_misc_logit(tiny_model):
    from delis.classify.classifier import Classifier

    rng = np.random.default_rng(1)
    raw = (rng.normal(size=(10, 128, 3)) * [1.0, 0.5, 0.5] + [12, 0, -1]).astype(np.float32)
    p0 = Classifier(tiny_model, threads=1).predict_raw(raw)
    p2 = Classifier(tiny_model, threads=1, misc_bias=2.0).predict_raw(raw)
    mi = CLASSES.index("Misc")
    assert np.all(p2[:, mi] > p0[:, mi])
    # exactly a softmax with exp(2) on the Misc odds
    odds0, odds2 = p0[:, mi] / (1 - p0[:, mi]), p2[:, mi] / (1 - p2[:, mi])
    assert np.allclose(odds2 / odds0, np.exp(2.0), rtol=1e-3)
    assert Classifier(threads=1, shape_model=False).misc_bias == 1.0  # the bundled model's, from its checkpoint
    # the bundled shape model's, for the combined probabilities (eval_real's rule on every fold)
    assert Classifier(threads=1).misc_bias == 1.0


def test_classify_takes_the_folder_delis_segment_wrote(tmp_path, capsys):
    """`delis segment scans --out segs && delis classify segs --out preds`: the folder stands for its
    npz files (it said "Is a directory" before); a folder without one is named in the error."""
    root = write_object_root(tmp_path / "obj", {"000007": synthetic_scan(0), "000008": synthetic_scan(1)}, CALIB_TEXT)
    runner = CliRunner()
    assert runner.invoke(cli, ["segment", str(root), "--out", str(tmp_path / "segs"), "--no-jsonl"]).exit_code == 0
    by_folder = runner.invoke(cli, ["classify", str(tmp_path / "segs"), "--out", str(tmp_path / "a")])
    assert by_folder.exit_code == 0, by_folder.output
    files = sorted(str(p) for p in (tmp_path / "segs").glob("*.npz"))
    by_files = runner.invoke(cli, ["classify", *files, "--out", str(tmp_path / "b")])
    assert by_files.exit_code == 0 and by_folder.stdout == by_files.stdout and by_folder.stdout.count("\n") >= 6
    for name in ("000007.npz", "000007.txt", "000008.npz", "000008.txt"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    (tmp_path / "empty").mkdir()
    from delis.cli import main

    with pytest.raises(SystemExit) as e:
        main(["classify", str(tmp_path / "empty"), "--out", str(tmp_path / "c")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.startswith(f"delis: error: {tmp_path / 'empty'}: ") and "no .npz" in err
    assert not (tmp_path / "c").exists()
