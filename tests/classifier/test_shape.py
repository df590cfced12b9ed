"""The shape classifier: exported trees against scikit-learn, features, the ensemble."""

import numpy as np
import pytest

from delis.classify.shape import SHAPE_FEATURES, ShapeModel, combine, shape_features


def _fitted(seed=0, n=600):
    from sklearn.ensemble import HistGradientBoostingClassifier

    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, len(SHAPE_FEATURES)))
    y = (X[:, 0] > 0).astype(int) + 2 * (X[:, 3] + 0.5 * X[:, 7] > 0.3).astype(int)
    X[rng.random(X.shape) < 0.05] = np.nan  # missing values go the way the trees learnt
    clf = HistGradientBoostingClassifier(max_iter=40, max_leaf_nodes=7, early_stopping=False, random_state=0)
    return clf.fit(X, y), X, rng


def test_exported_trees_give_scikit_learns_probabilities(tmp_path):
    clf, X, rng = _fitted()
    m = ShapeModel.from_sklearn(clf, {"classes": ["Car", "Pedestrian", "Cyclist", "Misc"]})
    Xt = rng.normal(size=(300, len(SHAPE_FEATURES)))
    Xt[rng.random(Xt.shape) < 0.1] = np.nan
    ref = clf.predict_proba(Xt)
    assert np.allclose(m.predict_proba(Xt), ref, rtol=0, atol=1e-12)
    m.save(tmp_path / "s.npz")
    back = ShapeModel.load(tmp_path / "s.npz")
    assert back.classes == ("Car", "Pedestrian", "Cyclist", "Misc")
    assert np.array_equal(back.predict_proba(Xt), m.predict_proba(Xt))
    assert m.predict_proba(Xt[:0]).shape == (0, 4)


def test_a_file_that_is_no_shape_model_is_refused(tmp_path):
    from delis.errors import ModelError

    bad = tmp_path / "x.npz"
    np.savez(bad, a=np.zeros(3))
    with pytest.raises(ModelError, match="not a delis shape model"):
        ShapeModel.load(bad)
    (tmp_path / "t.npz").write_bytes(b"not a zip")
    with pytest.raises(ModelError, match="not a delis shape model"):
        ShapeModel.load(tmp_path / "t.npz")


def test_tree_walk_refuses_children_out_of_range():
    from delis import _native

    X = np.zeros((1, 1))
    bad = dict(feature=np.array([0, 0]), threshold=np.zeros(2), left=np.array([5, 0]), right=np.array([1, 0]),
               missing_left=np.zeros(2, np.uint8), is_leaf=np.array([0, 1], np.uint8), value=np.zeros(2))
    with pytest.raises(ValueError, match="out of range"):
        _native.tree_raw(X, *bad.values(), np.array([0]), np.array([0]), np.zeros((1, 2)))


def test_shape_features_of_a_box_of_points():
    rng = np.random.default_rng(0)
    pts = rng.uniform([-2, -0.8, -1.5], [2, 0.8, 0.0], (1, 128, 3)) + [20, 0, 0]
    box = np.array([[20, 0, -0.75, 4, 1.6, 1.5, 0]])
    ctx = np.array([[1, 0.25, 0.1, 12, 8, 20, 5]])
    f = shape_features(box, np.array([300]), ctx, pts.mean(1), pts)
    assert f.shape == (1, len(SHAPE_FEATURES))
    v = dict(zip(SHAPE_FEATURES, f[0]))
    assert (v["width"], v["length"], v["height"]) == (1.6, 4, 1.5)
    assert v["bottom_z"] == -1.5 and v["occluded"] == 0.25 and v["range"] == 20
    assert v["sd_major"] == pytest.approx(4 / np.sqrt(12), rel=0.15)
    assert np.isclose(v["z_q50"], np.percentile(pts[0, :, 2] - pts[0, :, 2].min(), 50))
    assert np.isclose(v["z_q90"], np.percentile(pts[0, :, 2] - pts[0, :, 2].min(), 90))
    # no context: NaN where it would be, the rest the same
    g = shape_features(box, np.array([300]), None, pts.mean(1), pts)[0]
    ctx_cols = [SHAPE_FEATURES.index(n) for n in ("occluded", "bottom_above_ground", "rings", "azimuth_span", "range")]
    assert np.isnan(g[ctx_cols]).all()
    rest = np.setdiff1d(np.arange(len(g)), ctx_cols)
    assert np.array_equal(g[rest], f[0, rest])


def test_cluster_file_features_keep_shape_and_leave_the_scan_out():
    from delis.train.shape import SCAN_FEATURES, cluster_file_features

    rng = np.random.default_rng(1)
    car = rng.uniform([-2, -0.8, -0.75], [2, 0.8, 0.75], (128, 3))  # re-centred, as the thesis's cars are
    person = rng.uniform([-0.3, -0.3, -0.85], [0.3, 0.3, 0.85], (128, 3)) + [12, 4, -0.9]
    X = cluster_file_features([car.astype(np.float32), person])
    assert X.shape == (2, len(SHAPE_FEATURES))
    scan = [SHAPE_FEATURES.index(c) for c in SCAN_FEATURES]
    assert np.isnan(X[:, scan]).all()
    own = np.setdiff1d(np.arange(len(SHAPE_FEATURES)), scan)
    assert np.isfinite(X[:, own]).all()
    v = [dict(zip(SHAPE_FEATURES, row)) for row in X]
    assert v[0]["length"] == pytest.approx(4, abs=0.1) and v[0]["height"] == pytest.approx(1.5, abs=0.05)
    assert v[1]["length"] < 0.9 and v[1]["height"] == pytest.approx(1.7, abs=0.05)
    # where it sits does not matter, only its shape
    moved = cluster_file_features([car + [15, -3, 0.4], person])
    assert np.allclose(moved[:, own], X[:, own])
    assert cluster_file_features([]).shape == (0, len(SHAPE_FEATURES))


@pytest.mark.slow
def test_sample_weights_move_the_trees():
    from delis.train.shape import train_shape_model

    rng = np.random.default_rng(2)
    X = rng.normal(size=(400, len(SHAPE_FEATURES)))
    y = rng.integers(0, 4, 400)
    X[:100] = 5.0  # one region holding the four classes
    y[:100] = np.repeat([0, 1, 2, 3], 25)
    w = np.ones(400)
    w[:100] = np.where(y[:100] == 1, 1.0, 0.05)  # there, the Pedestrian rows weigh most
    plain = train_shape_model(X, y, ["Car", "Pedestrian", "Cyclist", "Misc"])
    weighted = train_shape_model(X, y, ["Car", "Pedestrian", "Cyclist", "Misc"], sample_weight=w)
    p0, p1 = plain.predict_proba(X[:1]), weighted.predict_proba(X[:1])
    assert p1[0, 1] > 0.6 > p0[0, 1]
    with pytest.raises(ValueError, match="sample_weight"):
        train_shape_model(X, y, ["Car", "Pedestrian", "Cyclist", "Misc"], sample_weight=w[:10])


def test_combine_is_the_normalised_geometric_mean():
    a = np.array([[0.7, 0.1, 0.1, 0.1], [0.25, 0.25, 0.25, 0.25]])
    b = np.array([[0.1, 0.1, 0.1, 0.7], [0.4, 0.2, 0.2, 0.2]])
    c = combine(a, b)
    assert np.allclose(c.sum(1), 1)
    assert c[0, 0] == pytest.approx(c[0, 3]) and c[1].argmax() == 0
    assert np.allclose(combine(a, a), a)
    # weighted: all PointNet, all trees, one weight per row
    assert np.allclose(combine(a, b, 1.0), a) and np.allclose(combine(a, b, 0.0), b)
    rows = combine(a, b, np.array([1.0, 0.0]))
    assert np.allclose(rows[0], a[0]) and np.allclose(rows[1], b[1])
    assert np.allclose(combine(a, b, 0.5), c)


def test_pointnet_weights_by_range():
    from delis.classify.shape import EQUAL_WEIGHTS, pointnet_weights

    cen = np.array([[5.0, 3.0, -1.0], [19.0, -5.0, -1.0], [25.0, 0.0, -1.0]])  # BEV range 5.8, 19.6, 25 m
    w = pointnet_weights(cen, {"near": 0.7, "far": 0.4, "near_range": 20.0})
    assert np.array_equal(w, [0.7, 0.7, 0.4])
    assert np.array_equal(pointnet_weights(cen, None), [EQUAL_WEIGHTS["near"]] * 3)
    assert pointnet_weights(np.zeros((0, 3)), None).shape == (0,)


# --- in the pipeline: the bundled shape model with the PointNet --------------------------------

def test_the_bundled_shape_model_loads_and_says_what_it_was_trained_on():
    from delis.classify.shape import BUNDLED_SHAPE_MODEL, load_shape_model

    m = load_shape_model()
    assert m is not None and m.classes == ("Car", "Pedestrian", "Cyclist", "Misc")
    assert BUNDLED_SHAPE_MODEL.stat().st_size < 2_000_000
    assert m.meta["command"].startswith("python scripts/build/train_shape.py")
    assert min(m.meta["trained_on"].values()) >= 15 and m.meta["misc_logit_bias"] == 1.0
    # the thesis's Car, Pedestrian and Cyclist clusters train it too, at a quarter weight
    th = m.meta["thesis_clusters"]
    assert th["classes"] == ["Car", "Pedestrian", "Cyclist"] and th["weight"] == 0.25 and th["count"] == 1536


@pytest.mark.realdata
def test_detect_combines_the_pointnet_and_the_shape_model(object_root, tmp_path):
    pytest.importorskip("torch")
    import delis
    from delis.classes import CLASSES

    scan = delis.read_scan(object_root / "velodyne" / "000076.bin")
    det = delis.Detector()
    segs = det.segment(scan)
    got = det.classify(segs)
    alone = delis.Detector(shape_model=False).classify(segs)
    clf = det.classifier
    assert clf.shape is not None and alone.class_scores.shape == got.class_scores.shape
    # by hand: the network with no Misc prior, the trees (reading heights in the frame the stages
    # saw: the scan's road brought to 1.73 m, z_offset), their geometric mean weighted by range as
    # the bundled trees' meta says, then the prior (theirs: 1.0)
    pn = clf.predict_raw(segs.raw_points, context=segs.context, misc_bias=0.0).astype(np.float64)
    dz = np.array([0, 0, float(segs.z_offset)])
    assert 0 < abs(dz[2]) < 0.3
    X = shape_features(segs.boxes + np.r_[dz, np.zeros(4)], segs.n_points, segs.context, segs.centroids + dz,
                       segs.raw_points)
    from delis.classify.shape import pointnet_weights

    w = pointnet_weights(segs.centroids, clf.shape.meta["pointnet_weight"])
    assert set(np.unique(w)) <= {clf.shape.meta["pointnet_weight"]["near"], clf.shape.meta["pointnet_weight"]["far"]}
    from delis.classify.classifier import with_misc_prior

    assert clf.misc_bias == clf.shape.meta["misc_logit_bias"] == 1.0
    ref = with_misc_prior(combine(pn, clf.shape.predict_proba(X), w), CLASSES, clf.misc_bias)
    assert np.allclose(got.class_scores, ref, atol=1e-6)
    assert np.array_equal(got.class_ids, ref.argmax(1))
    # the PointNet alone keeps its own prior (1.0): more Misc than with no prior
    assert np.allclose(alone.class_scores, clf.predict_raw(segs.raw_points, context=segs.context, misc_bias=1.0),
                       atol=1e-6)
    misc = CLASSES.index("Misc")
    assert (alone.class_ids == misc).sum() >= (pn.argmax(1) == misc).sum()
    # the command line gives the same, and --no-shape-model the PointNet alone
    from click.testing import CliRunner

    from delis.cli import cli

    for flag, want in (([], got), (["--no-shape-model"], alone)):
        out = tmp_path / ("a" if flag else "b")
        r = CliRunner().invoke(cli, ["run", str(object_root / "velodyne" / "000076.bin"), "--out", str(out),
                                     "--no-jsonl", *flag])
        assert r.exit_code == 0, r.output
        with np.load(out / "000076.npz") as z:
            assert np.array_equal(z["class_ids"], want.class_ids)
            assert np.allclose(z["class_scores"], want.class_scores, atol=1e-6)


def test_a_shape_model_with_other_classes_is_left_out_with_a_warning(tmp_path):
    pytest.importorskip("torch")
    from delis.classify.classifier import Classifier

    clf, _, _ = _fitted()
    m = ShapeModel.from_sklearn(clf, {"classes": ["Car", "Van", "Truck", "Misc"]})
    m.save(tmp_path / "other.npz")
    with pytest.warns(UserWarning, match="not the shape model's"):
        c = Classifier(threads=1, shape_model=tmp_path / "other.npz")
    assert c.shape is None and c.misc_bias == 1.0
