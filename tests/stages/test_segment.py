import numpy as np
import pytest

from delis.clusters import build_segments
from delis.geometry import fit_box, points_in_boxes
from delis.ground import GroundConfig, ground_mask
from delis.io.readers import open_input
from delis.native.reference import absorb_fragments as absorb_reference
from delis.pipeline import PipelineConfig, segment_scan
from delis.sample import SampleConfig
from delis.segment import SegmentConfig, segment
from delis.segment.radius_graph import radius_labels

from conftest import scattered_splinters, synthetic_scan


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


def test_a_clusters_draw_does_not_depend_on_the_other_clusters():
    """Resampling draws each cluster from its own stream (seed, size, point order): taking one
    cluster out of a scan leaves the others' resampled points as they were."""
    rng = np.random.default_rng(4)
    sizes = [300, 90, 500, 40, 1000]
    pts = np.concatenate([rng.normal(i * 5, 0.3, (n, 3)) for i, n in enumerate(sizes)])
    labels = np.repeat(np.arange(len(sizes)), sizes).astype(np.int32)
    cfg = SampleConfig(n_points=128, min_points=10)
    full = build_segments(pts, labels, cfg, seed=7)
    drop = labels.copy()
    drop[labels == 1] = -1
    less = build_segments(pts, np.where(drop > 1, drop - 1, drop), cfg, seed=7)
    assert len(less) == 4
    assert np.array_equal(less.raw_points[0], full.raw_points[0])
    assert np.array_equal(less.raw_points[1:], full.raw_points[2:])
    other = build_segments(pts, labels, cfg, seed=8)
    assert not np.array_equal(other.raw_points[0], full.raw_points[0])   # another seed, another draw
    # two clusters of one size draw the same places in their own points, not the same points
    assert len(np.unique(full.raw_points[4], axis=0)) == 128


def test_fit_box_recovers_an_oriented_box():
    rng = np.random.default_rng(1)
    b = np.array([3.0, -2.0, -0.9, 4.2, 1.7, 1.5, 0.6])
    p = rng.uniform(-0.5, 0.5, (3000, 3)) * b[3:6]
    c, s = np.cos(b[6]), np.sin(b[6])
    q = np.c_[c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]] + b[:3]
    f = fit_box(q)
    assert np.allclose(f[:6], b[:6], atol=0.05) and abs(f[6] - b[6]) < 0.02
    assert points_in_boxes(q, f[None], margin=1e-6)[0].all()


@pytest.mark.slow
@pytest.mark.realdata
@pytest.mark.parametrize("method,least", [("radius", 0.85), ("adaptive", 0.8)])
def test_pipeline_on_real_frames_finds_the_labelled_objects(object_root, method, least):
    """Car, Pedestrian, Cyclist in the 8 object frames: 24 of 26 with the radius graph, 22 of 26
    with the adaptive default (it merges two pedestrians at 20-25 m with their surroundings)."""
    from delis.evaluate.segmentation import SegEvalConfig, match_objects, object_point_sets

    ds = open_input(str(object_root))
    found = total = 0
    for scan in ds:
        segs = segment_scan(scan, PipelineConfig(segment=SegmentConfig(method=method)))
        assert segs.labels.shape == (len(scan.points),) and segs.labels.dtype == np.int32
        assert 10 < len(segs) < 400
        for r in match_objects(segs.labels, object_point_sets(scan), SegEvalConfig()):
            if r["type"] in ("Car", "Pedestrian", "Cyclist") and r["status"] != "sparse" and r["range"] < 40:
                total += 1
                found += r["status"] == "found"
    assert total >= 15 and found / total >= least


# --- the adaptive radius graph (--method adaptive, the default) --------------------------------

from delis.segment.adaptive import absorb_fragments, adaptive_labels  # noqa: E402


def _car(cx, cy, rng, n_body=600, roof_gap=0.0, yaw=0.0):
    """A car-like shell: a 4.2 x 1.8 m body 0.2-1.0 m above the road (z = -1.73) and a flat roof
    ring 1.5 m up, ``roof_gap`` metres of empty window between them."""
    u = rng.uniform(-0.5, 0.5, (n_body, 2)) * [4.2, 1.8]
    side = rng.integers(0, 4, n_body)
    u[side == 0, 1], u[side == 1, 1], u[side == 2, 0], u[side == 3, 0] = 0.9, -0.9, 2.1, -2.1
    body = np.c_[u, rng.uniform(-1.53, -0.73, n_body)]
    top = -0.73 + roof_gap
    roof = np.c_[rng.uniform(-0.5, 0.5, (150, 2)) * [2.0, 1.4], np.full(150, top) + rng.normal(0, 0.005, 150)]
    pts = np.concatenate([body, roof])
    c, s = np.cos(yaw), np.sin(yaw)
    pts[:, :2] = pts[:, :2] @ np.array([[c, s], [-s, c]])
    pts[:, 0] += cx
    pts[:, 1] += cy
    return pts, len(body)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_adaptive_grid_backend_gives_the_exact_graph_components(seed):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-40, 40, (40, 3)) * [1, 1, 0.05]
    pts = np.concatenate([c + rng.normal(0, rng.uniform(0.05, 0.6), (200, 3)) for c in centres]
                         + [rng.uniform(-45, 45, (3000, 3)) * [1, 1, 0.05]])
    for args in [(0.35, 0.7, 15.0, 2.5), (0.3, 0.3, 10.0, 1.0), (0.3, 0.9, 5.0, 3.0)]:
        assert same_partition(adaptive_labels(pts, *args), adaptive_labels(pts, *args, backend="kdtree"))


def test_adaptive_with_no_growth_and_a_round_reach_is_the_radius_graph():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-20, 20, (6000, 3)) * [1, 1, 0.1]
    assert same_partition(adaptive_labels(pts, 0.5, 0.5, 10.0, 1.0), radius_labels(pts, 0.5))
    # at 30 m the reach has doubled (reach_range 15): pairs 0.8 m apart join there and not at 5 m
    pair = np.array([[5, 0, 0], [5.8, 0, 0], [30, 0, 0], [30.8, 0, 0]], dtype=float)
    lab = adaptive_labels(pair, 0.5, 0.5, 15.0, 3.0)
    assert lab[0] != lab[1] and lab[2] == lab[3]


def test_a_roof_ring_half_a_metre_above_the_body_joins_it_at_range():
    """The beams pass through the windows: at 25 m the roof ring comes 0.5 m above the body.
    The radius graph (r = 0.35 m) cuts it off; the adaptive default keeps the car whole."""
    rng = np.random.default_rng(0)
    car, nb = _car(25.0, 3.0, rng, roof_gap=0.5)
    lab = segment(car, SegmentConfig())
    assert lab[0] >= 0 and (lab == lab[0]).all()
    old = segment(car, SegmentConfig(method="radius"))
    assert len(set(old[old >= 0].tolist())) == 2 and old[0] != old[nb]


def test_two_cars_0_6_m_apart_stay_two():
    """Parked side by side near the sensor (a row of cars 0.6 m apart, 8 and 15 m away)."""
    rng = np.random.default_rng(1)
    for cx in (8.0, 15.0):
        a, _ = _car(cx, 2.0, rng)
        b, _ = _car(cx, 2.0 + 1.8 + 0.6, rng)
        lab = segment(np.concatenate([a, b]), SegmentConfig())
        assert len(set(lab.tolist()) - {-1}) == 2
        assert (lab[:len(a)] == lab[0]).all() and (lab[len(a):] == lab[len(a)]).all() and lab[0] != lab[len(a)]


def test_absorb_joins_splinters_but_never_two_large_clusters():
    rng = np.random.default_rng(2)
    big_a = rng.normal(0, 0.1, (200, 3)) + [30, 0, 0]
    big_b = rng.normal(0, 0.1, (200, 3)) + [30, 3.0, 0]
    splinter = rng.normal(0, 0.02, (4, 3)) + [30, 1.5, 0]          # between the two, nearer a by a hair
    splinter[:, 1] -= 0.05
    far = rng.normal(0, 0.02, (4, 3)) + [30, -9, 0]                   # out of reach of everything
    pts = np.concatenate([big_a, big_b, splinter, far])
    lab = adaptive_labels(pts, 0.35, 0.35, 15.0, 2.5)
    assert len(set(lab.tolist())) == 4
    out = absorb_fragments(pts, lab, 0.35, 0.35, 15.0, 2.5, small=10, reach=2.5)
    assert len(set(out.tolist())) == 3
    assert (out[400:404] == out[0]).all() and out[0] != out[200]    # splinter -> a, a and b stay apart
    assert out[404] not in (out[0], out[200])
    assert np.array_equal(absorb_fragments(pts, lab, 0.35, 0.35, 15.0, 2.5, small=0, reach=2.5), lab)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_absorb_matches_brute_force_on_scattered_splinters(seed):
    pts = scattered_splinters(seed)
    geo = (0.3, 0.35, 10.0, 3.0)
    lab = adaptive_labels(pts, *geo)
    out = absorb_fragments(pts, lab, *geo, small=10, reach=2.5)
    ref = absorb_reference(pts, lab, *geo, small=10, reach=2.5)
    assert np.array_equal(out, ref)
    assert out.max() < lab.max()  # something was joined


@pytest.mark.slow
@pytest.mark.realdata
def test_absorb_matches_brute_force_on_a_real_scan(object_root):
    cfg = PipelineConfig()
    scan = open_input(str(object_root))[0]
    p = scan.points
    from delis.crop import crop_mask

    keep = ~ground_mask(p, cfg.ground) & crop_mask(p, cfg.crop, scan.calib, scan.path)
    xyz = np.ascontiguousarray(p[keep, :3], dtype=np.float64)
    sc = cfg.segment
    geo = (sc.adaptive_radius, sc.adaptive_z_radius, sc.adaptive_reach_range, sc.adaptive_max_scale)
    lab = adaptive_labels(xyz, *geo)
    args = (sc.adaptive_absorb_points, sc.adaptive_absorb_reach)
    out = absorb_fragments(xyz, lab, *geo, *args)
    assert np.array_equal(out, absorb_reference(xyz, lab, *geo, *args))
    assert out.max() < lab.max() - 20


def test_absorb_refuses_labels_out_of_range():
    pts = np.zeros((3, 3))
    from delis import _native

    with pytest.raises(ValueError, match="outside"):
        _native.absorb_fragments(pts, np.array([0, 1, 5]), 2, 0.3, 0.35, 10.0, 3.0, 10, 2.5, np.empty(3, np.int64))


# --- over- and under-segmentation entropy (TRAVEL) ----------------------------------------------

def test_segmentation_entropy_on_hand_worked_labels():
    import math

    from delis.evaluate.segmentation import segmentation_entropy

    gt = np.array([1, 1, 1, 1, 2, 2, 0, 0])       # clusters A (4 points), B (2); 0 = no object
    pred = np.array([0, 0, 1, 1, 1, -1, 2, -1])   # A split 2/2; B half in A's second piece, half unclustered
    ose, use = segmentation_entropy(gt, pred)
    assert ose == pytest.approx(2 * math.log(2))  # A: ln 2; B: ln 2 ("none" is a label)
    # cluster 0 is pure A (0); cluster 1 holds A, A, B; cluster 2 holds no object point: left out
    assert use == pytest.approx(-(2 / 3 * math.log(2 / 3) + 1 / 3 * math.log(1 / 3)))
    assert segmentation_entropy(gt, np.where(gt > 0, gt, -1)) == (0.0, 0.0)


def test_entropy_ground_truth_clusters_follow_labels_and_distance():
    from delis.evaluate.segmentation import entropy_gt_clusters

    line = np.c_[np.arange(12) * 0.9, np.zeros(12), np.zeros(12)]        # 12 points 0.9 m apart: one piece
    gap = line + [30, 0, 0]
    gap[6:, 0] += 1.0                                                     # 1.9 m gap: two pieces of 6
    pts = np.concatenate([line, gap, line + [0, 10, 0]])
    sem = np.r_[np.full(12, 50), np.full(12, 50), np.full(12, 40)]       # building, building, road
    inst = np.zeros(36, dtype=np.int64)
    g = entropy_gt_clusters(pts, sem, inst, max_distance=1.0, min_size=5)
    assert (g[:12] == g[0]).all() and g[0] > 0
    assert g[12] > 0 and g[18] > 0 and g[12] != g[18] and g[12] != g[0]
    assert (g[24:] == 0).all()                                            # ground classes are no cluster
    assert (entropy_gt_clusters(pts, sem, inst, min_size=10)[12:24] == 0).all()  # pieces under 10 points


@pytest.mark.slow
@pytest.mark.realdata
def test_adaptive_default_keeps_far_cars_whole_on_the_raw_drive():
    """The raw drive's tracklets, every 9th scan: the radius graph finds under 90% of the objects
    (>= 20 points, within 40 m; far cars fall apart), the adaptive default over 90%."""
    from conftest import KITTI, need

    from delis.evaluate.segmentation import SegEvalConfig, match_objects, object_point_sets

    drive = need(KITTI / "raw" / "2011_09_26" / "2011_09_26_drive_0001_sync")
    ds = open_input(str(drive))
    counts = {}
    for method in ("radius", "adaptive"):
        found = total = 0
        for i in range(0, len(ds), 9):
            scan = ds[i]
            segs = segment_scan(scan, PipelineConfig(segment=SegmentConfig(method=method)))
            for r in match_objects(segs.labels, object_point_sets(scan), SegEvalConfig()):
                if r["status"] != "sparse" and r["range"] < 40:
                    total += 1
                    found += r["status"] == "found"
        counts[method] = (found, total)
    assert counts["radius"][1] >= 30 and counts["adaptive"][1] == counts["radius"][1]
    assert counts["radius"][0] / counts["radius"][1] < 0.9                # 34 of 39
    assert counts["adaptive"][0] >= counts["radius"][0] + 3                 # 39 of 39
    assert counts["adaptive"][0] / counts["adaptive"][1] > 0.9


@pytest.mark.slow
@pytest.mark.realdata
def test_delis_eval_reports_ose_use_on_the_semantickitti_frames(sequence, tmp_path):
    """`delis eval` on per-point labels prints TRAVEL's OSE/USE and puts them in --json; the
    adaptive default over-segments less than the radius graph (OSE 23.9 against 43.5)."""
    import json

    from click.testing import CliRunner

    from delis.cli import cli

    ose = {}
    for method in ("radius", "adaptive"):
        out = tmp_path / method
        r = CliRunner().invoke(cli, ["segment", str(sequence), "--method", method, "--out", str(out)])
        assert r.exit_code == 0, r.output
        r = CliRunner().invoke(cli, ["eval", "--gt", str(sequence), "--pred", str(out), "--json"])
        assert r.exit_code == 0, r.output
        e = json.loads(r.output)["segmentation"]["entropy"]
        assert e["frames"] == 3 and len(e["per_frame"]) == 3
        ose[method] = e["ose_mean"]
        text = CliRunner().invoke(cli, ["eval", "--gt", str(sequence), "--pred", str(out)]).output
        assert "OSE" in text and "USE" in text
    assert ose["adaptive"] < ose["radius"] - 5
