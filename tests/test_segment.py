import numpy as np
import pytest

from delis.clusters import build_segments
from delis.geometry import fit_box, points_in_boxes
from delis.ground import GroundConfig, ground_mask
from delis.io.readers import open_input
from delis.pipeline import PipelineConfig, segment_scan
from delis.sample import SampleConfig
from delis.segment import SegmentConfig, segment
from delis.segment.radius_graph import radius_labels

from conftest import synthetic_scan


def same_partition(a, b):
    """Two labelings describe the same clusters (up to renumbering)."""
    pairs = set(zip(a.tolist(), b.tolist()))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grid_backend_gives_the_exact_radius_graph_components(seed):
    rng = np.random.default_rng(seed)
    # clumps of varied density plus uniform noise: many borderline pairs near r
    centres = rng.uniform(-10, 10, (30, 3))
    pts = np.concatenate([c + rng.normal(0, rng.uniform(0.05, 0.6), (200, 3)) for c in centres]
                         + [rng.uniform(-12, 12, (2000, 3))])
    for r in (0.3, 0.5, 0.9):
        a = radius_labels(pts, r, "grid")
        b = radius_labels(pts, r, "kdtree")
        assert same_partition(a, b)


def test_radius_graph_joins_closer_than_r_and_splits_at_r():
    pts = np.array([[0, 0, 0], [0.49, 0, 0], [0.98, 0, 0], [1.5, 0, 0]], dtype=float)
    lab = radius_labels(pts, 0.5)
    assert lab[0] == lab[1] == lab[2] and lab[3] != lab[2]
    # exactly r apart is not "closer than r", in both backends
    two = np.array([[0, 0, 0], [0.5, 0, 0]], dtype=float)
    assert radius_labels(two, 0.5)[0] != radius_labels(two, 0.5)[1]
    assert radius_labels(two, 0.5, "kdtree")[0] != radius_labels(two, 0.5, "kdtree")[1]


def test_segment_filters_by_size_and_extent():
    rng = np.random.default_rng(0)
    small = rng.normal(0, 0.05, (5, 3))                       # 5 points: under min_points
    obj = rng.uniform(0, 1, (300, 3)) + [10, 0, 0]            # a 1 m cube
    wall = np.c_[np.linspace(0, 20, 2000), np.full(2000, 8.0), rng.uniform(0, 2, 2000)]  # 20 m long
    lab = segment(np.concatenate([small, obj, wall]), SegmentConfig(min_points=10, max_extent=12))
    assert (lab[:5] == -1).all()
    assert (lab[5:305] == 0).all()
    assert (lab[305:] == -1).all()


def test_hdbscan_finds_separated_objects():
    pytest.importorskip("hdbscan")
    pts = synthetic_scan()
    obj = pts[20000:, :3]
    lab = segment(obj, SegmentConfig(method="hdbscan", min_cluster_size=50))
    assert len(set(lab[lab >= 0].tolist())) == 3
    for k in range(3):
        block = lab[k * 1500:(k + 1) * 1500]
        assert (block == np.bincount(block[block >= 0]).argmax()).mean() > 0.9


def test_sector_ground_follows_a_slope_that_the_z_cut_does_not():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-40, 40, (60000, 2))
    z = -1.73 + 0.08 * xy[:, 0]                                # an 8% ramp, up ahead
    ground = np.c_[xy, z + rng.normal(0, 0.02, len(z))]
    box = rng.uniform(-0.5, 0.5, (2000, 3)) * [4, 1.8, 1.4] + [20, 0, -1.73 + 1.6 + 0.9]  # 0.2 m above the ramp
    pts = np.concatenate([ground, box])
    g = ground_mask(pts, GroundConfig())
    assert g[:60000].mean() > 0.97          # the ramp is ground
    assert g[60000:].mean() < 0.02          # the car on it is not
    zc = ground_mask(pts, GroundConfig(method="z"))
    assert zc[:60000].mean() < 0.7          # the z cut keeps the uphill ramp as obstacles


def test_build_segments_resamples_and_keeps_labels_consistent():
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.normal(0, 0.2, (500, 3)), rng.normal(5, 0.2, (40, 3)), rng.normal(-5, 0.1, (4, 3))])
    labels = np.r_[np.zeros(500), np.ones(40), np.full(4, 2)].astype(np.int32)
    s = build_segments(pts, labels, SampleConfig(n_points=128, min_points=10), seed=3)
    assert len(s) == 2 and s.points.shape == (2, 128, 3) and s.raw_points.shape == (2, 128, 3)
    assert (s.labels[540:] == -1).all()                       # the 4-point cluster is dropped
    assert s.n_points.tolist() == [500, 40]
    assert np.allclose(s.centroids[0], pts[:500].mean(0), atol=1e-5)
    assert len(np.unique(s.raw_points[0], axis=0)) == 128     # drawn without replacement
    assert len(np.unique(s.raw_points[1], axis=0)) == 40      # all 40, then duplicates
    assert np.abs(np.linalg.norm(s.points, axis=-1).max(-1) - 1).max() < 1e-5
    s2 = build_segments(pts, labels, SampleConfig(n_points=128, min_points=10), seed=3)
    assert np.array_equal(s.raw_points, s2.raw_points)        # same seed, same draw


def test_fit_box_recovers_an_oriented_box():
    rng = np.random.default_rng(1)
    b = np.array([3.0, -2.0, -0.9, 4.2, 1.7, 1.5, 0.6])
    p = rng.uniform(-0.5, 0.5, (3000, 3)) * b[3:6]
    c, s = np.cos(b[6]), np.sin(b[6])
    q = np.c_[c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]] + b[:3]
    f = fit_box(q)
    assert np.allclose(f[:6], b[:6], atol=0.05) and abs(f[6] - b[6]) < 0.02
    assert points_in_boxes(q, f[None], margin=1e-6)[0].all()


def test_pipeline_on_real_frames_finds_the_labelled_objects(object_root):
    from delis.evaluate.segmentation import SegEvalConfig, match_objects, object_point_sets

    ds = open_input(str(object_root))
    found = total = 0
    for scan in ds:
        segs = segment_scan(scan, PipelineConfig())
        assert segs.labels.shape == (len(scan.points),) and segs.labels.dtype == np.int32
        assert 10 < len(segs) < 400
        for r in match_objects(segs.labels, object_point_sets(scan), SegEvalConfig()):
            if r["type"] in ("Car", "Pedestrian", "Cyclist") and r["status"] != "sparse" and r["range"] < 40:
                total += 1
                found += r["status"] == "found"
    assert total >= 15 and found / total >= 0.85  # 16 of 18 with the defaults
