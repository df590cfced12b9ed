"""Every compiled kernel of ``delis._native`` against its reference (delis/native/reference.py),
and the glue's checks of dtype, contiguity and writability."""

import numpy as np
import pytest

from delis import _native
from delis.native import reference as ref

from conftest import SAMPLE, scattered_splinters, synthetic_scan


def same_partition(a, b):
    """Two labelings describe the same clusters (up to renumbering)."""
    pairs = set(zip(a.tolist(), b.tolist()))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


def _clumps(seed, n_clumps=30, spread=10.0, flat=1.0, noise=2000):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-spread, spread, (n_clumps, 3)) * [1, 1, flat]
    return np.concatenate([c + rng.normal(0, rng.uniform(0.05, 0.6), (200, 3)) for c in centres]
                          + [rng.uniform(-spread - 2, spread + 2, (noise, 3)) * [1, 1, flat]])


def _real_scan_points(object_root):
    from delis.io.readers import open_input

    return open_input(str(object_root))[0].points


# --- one equivalence test per kernel ------------------------------------------------------------

@pytest.mark.parametrize("seed", [0, 1])
def test_union_find_is_the_radius_graph(seed):
    from delis.segment.radius_graph import radius_labels

    pts = _clumps(seed)
    for r in (0.3, 0.5, 0.9):
        assert same_partition(radius_labels(pts, r, "grid"), ref.radius_components(pts, r))


@pytest.mark.parametrize("seed", [0, 1])
def test_union_find_scaled_is_the_adaptive_graph(seed):
    from delis.segment.adaptive import adaptive_labels

    pts = _clumps(seed, 40, 40.0, 0.05, 3000)
    for args in [(0.35, 0.7, 15.0, 2.5), (0.3, 0.9, 5.0, 3.0)]:
        assert same_partition(adaptive_labels(pts, *args), ref.adaptive_components(pts, *args))


def test_union_find_scaled_is_the_adaptive_graph_over_kilometres():
    """Clumps far apart in x and y: the kernel's bitmap of occupied xy-columns would be too big,
    so it goes without; and clumps beside empty columns near and far from the sensor."""
    from delis.segment.adaptive import adaptive_labels

    rng = np.random.default_rng(5)
    far = np.concatenate([c + rng.normal(0, 0.3, (150, 3)) for c in ([0, 0, 0], [9000, 9000, 1], [-9000, 4000, 0])])
    near = _clumps(7, 25, 30.0, 0.05, 500)
    for pts in (far, near):
        for args in [(0.35, 0.7, 15.0, 2.5), (0.3, 0.35, 10.0, 3.0)]:
            assert same_partition(adaptive_labels(pts, *args), ref.adaptive_components(pts, *args))


def test_union_find_scaled_joins_the_groups_it_is_given_first():
    """groups: the adaptive graph's components with every group joined too (against scipy's
    components of the graph's pairs and the groups' chains); negative groups are refused."""
    import math

    from delis.segment.adaptive import _Grid

    rng = np.random.default_rng(9)
    pts = _clumps(4, 30, 30.0, 0.05, 2000)
    r, zr, reach, ms = 0.3, 0.35, 10.0, 3.0
    n, side = len(pts), 1 / math.sqrt(3) * (1 - 1e-9)
    groups = rng.integers(0, 150, n) * 1000 + 7  # sparse ids, some groups spanning clumps
    g = _Grid(np.ascontiguousarray(pts), 1.0 / np.array([r, r, zr]), r, reach, ms, np.zeros(0), np.array([side]))
    roots = np.empty(n, np.int64)
    g.union_find(0, roots, np.ascontiguousarray(groups[g.order]))
    got = np.empty(n, np.int64)
    got[g.order] = g.order[roots]
    q = pts / np.array([r, r, zr])
    s = np.clip(np.hypot(pts[:, 0], pts[:, 1]) / reach, 1, ms)
    from scipy.spatial import cKDTree

    pairs = cKDTree(q).query_pairs(ms, output_type="ndarray")
    d2 = ((q[pairs[:, 0]] - q[pairs[:, 1]]) ** 2).sum(1)
    pairs = pairs[d2 < np.maximum(s[pairs[:, 0]], s[pairs[:, 1]]) ** 2]
    o = np.argsort(groups, kind="stable")
    chain = np.c_[o[:-1], o[1:]][groups[o[:-1]] == groups[o[1:]]]
    want = ref._components(n, np.concatenate([pairs, chain]))
    assert same_partition(got, want)
    assert len(set(got.tolist())) < len(set(ref.adaptive_components(pts, r, zr, reach, ms).tolist()))
    with pytest.raises(ValueError, match="union_find_scaled: a group is negative"):
        g.union_find(0, roots, np.full(n, -1, np.int64))


def test_union_find_scaled_refuses_unsorted_cells():
    one = np.zeros((2, 3))
    with pytest.raises(ValueError, match="union_find_scaled: cell keys"):
        _native.union_find_scaled(one, np.ones(2), np.ones(2), np.ones(2), np.array([5, 3]), np.array([0, 1]),
                                  np.array([1, 2]), np.zeros((0, 3), np.int64), np.zeros(0), np.zeros((0, 1)),
                                  1 << 19, np.empty(2, np.int64))


@pytest.mark.realdata
def test_union_find_scaled_is_the_adaptive_graph_on_a_real_scan(object_root):
    """The kernel's pruning (cell pairs and points beyond reach of the other cell's points) keeps
    the exact graph on a real scan (every 6th non-ground point, so that the reference's pairs fit)."""
    from delis.crop import crop_mask
    from delis.ground import ground_mask
    from delis.pipeline import PipelineConfig
    from delis.segment.adaptive import adaptive_labels

    from delis.io.readers import open_input

    cfg = PipelineConfig()
    scan = open_input(str(object_root))[0]
    p = scan.points
    keep = ~ground_mask(p, cfg.ground) & crop_mask(p, cfg.crop, scan.calib, scan.path)
    xyz = np.ascontiguousarray(p[keep, :3][::6], dtype=np.float64)
    sc = cfg.segment
    geo = (sc.adaptive_radius, sc.adaptive_z_radius, sc.adaptive_reach_range, sc.adaptive_max_scale)
    got = adaptive_labels(xyz, *geo)
    assert same_partition(got, ref.adaptive_components(xyz, *geo))
    assert got.max() > 50


def test_cell_sort_is_numpys_stable_argsort():
    """Keys across several radix passes (a grid 30 km wide), ties kept in point order, one point."""
    rng = np.random.default_rng(5)
    side = 1 / np.sqrt(3) * (1 - 1e-9)
    for q in (_clumps(0) / 0.3, rng.uniform(-1e5, 1e5, (3000, 3)), np.round(rng.normal(0, 3, (4000, 3))),
              np.zeros((1, 3))):
        q = np.ascontiguousarray(q, dtype=np.float64)
        keys, order, lohi = np.empty(len(q), np.int64), np.empty(len(q), np.int64), np.empty(6, np.int64)
        _native.cell_sort(q, 1 / side, float(1 << 18), 1 << 19, keys, order, lohi)
        want = ref.cell_sort(q, 1 / side, float(1 << 18), 1 << 19)
        assert np.array_equal(keys, want[0]) and np.array_equal(order, want[1]) and np.array_equal(lohi, want[2])


def _adaptive_cells(xyz, geo, banded=False):
    from delis.segment.adaptive import _OFFSET, _bands

    r, zr, reach, ms = geo
    n, side = len(xyz), 1 / np.sqrt(3) * (1 - 1e-9)
    edges = np.array(_bands(r, reach, ms)[0] if banded else ())
    inv_sides = 1.0 / (side * np.r_[1.0, edges])
    out = {"q": np.empty((n, 3)), "s": np.empty(n), "t": np.empty(n), "keys": np.empty(n, np.int64),
           "order": np.empty(n, np.int64), "lohi": np.empty(6, np.int64), "starts": np.empty(n, np.int64),
           "ends": np.empty(n, np.int64), "ukeys": np.empty(n, np.int64), "cscale": np.empty(n), "bound": np.empty(n),
           "band_cells": np.empty(len(edges) + 2, np.int64)}
    m = _native.adaptive_cells(xyz, 1.0 / np.array([r, r, zr]), 1.0 / reach, ms, ms * r, reach, edges, inv_sides,
                               float(_OFFSET), 2 * _OFFSET, *out.values())
    want = ref.adaptive_cells(xyz, r, zr, reach, ms, 1 / side, float(_OFFSET), 2 * _OFFSET, edges, inv_sides)
    return m, out, want


def _segmenter_inputs(object_root, every=6):
    """Every ``every``-th scan of the object root, ground removed, as the segmenter sees it."""
    from delis.ground import ground_mask
    from delis.io.readers import open_input
    from delis.pipeline import PipelineConfig

    cfg = PipelineConfig()
    ds = open_input(str(object_root))
    for i in range(0, len(ds), max(1, len(ds) // every)):
        p = ds[i].points
        yield np.ascontiguousarray(p[~ground_mask(p, cfg.ground), :3], dtype=np.float64)


@pytest.mark.realdata
def test_adaptive_cells_are_numpys_to_the_bit(object_root):
    """The scaled points, reaches and cells the union-finds get: numpy's, in one grid and in the
    grids of the reach bands, on real scans (ground removed, as the segmenter sees them) and on
    clumps, a point alone, points on cell borders."""
    from delis.pipeline import PipelineConfig

    cfg = PipelineConfig()
    geo = (cfg.segment.adaptive_radius, cfg.segment.adaptive_z_radius, cfg.segment.adaptive_reach_range,
           cfg.segment.adaptive_max_scale)
    clouds = [_clumps(0), np.zeros((1, 3)), np.round(np.random.default_rng(2).normal(0, 20, (3000, 3)), 1)]
    clouds += list(_segmenter_inputs(object_root))
    for xyz in clouds:
        for g, banded in ((geo, False), (geo, True), ((0.5, 0.5, 15.0, 1.0), False), ((0.3, 0.35, 1.0, 3.0), True)):
            m, out, want = _adaptive_cells(np.ascontiguousarray(xyz, dtype=np.float64), g, banded)
            assert m == len(want["starts"])
            for k, v in want.items():
                got = out[k][:m] if k in ("starts", "ends", "ukeys", "cscale", "bound") else out[k]
                assert np.array_equal(got, v), k


def test_component_labels_number_the_components_by_their_first_cell():
    """The forest and the pairs joined, the components numbered by the smallest fine cell key:
    against scipy's components on random forests and pairs, and a point alone."""
    rng = np.random.default_rng(3)
    for n, k in ((1, 0), (50, 10), (3000, 800)):
        q = rng.uniform(-30, 30, (n, 3))
        # a forest whose roots point at themselves: each point's parent is an earlier point or itself
        parent = np.array([i if rng.random() < 0.3 or i == 0 else int(rng.integers(0, i)) for i in range(n)])
        pa, pb = rng.integers(0, n, k), rng.integers(0, n, k)
        order = rng.permutation(n)
        want = ref.component_labels(parent, pa, pb, q, order, 1.7, float(1 << 18), 1 << 19)
        out = np.empty(n, np.int64)
        got = _native.component_labels(parent.copy(), pa, pb, q, order, 1.7, float(1 << 18), 1 << 19, out)
        assert got == want.max() + 1 and np.array_equal(out, want)
    with pytest.raises(ValueError, match="component_labels: .* out of range"):
        _native.component_labels(np.array([0, 5]), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((2, 3)),
                                 np.arange(2), 1.0, 8.0, 16, np.empty(2, np.int64))


@pytest.mark.realdata
def test_the_reach_bands_keep_the_labels_to_the_bit(object_root, monkeypatch):
    """The union-finds per reach band and the strips across their edges give the labels, numbering
    included, of one union-find over the finest grid: on real scans, with the defaults and with
    other reaches (a short reach_range, whose bands are few and whose strips are wide; the VLP-16
    profile's, which reach 14 times)."""
    import delis.segment.adaptive as adaptive
    from delis.pipeline import PipelineConfig

    sc = PipelineConfig().segment
    from delis.sensors import PROFILES, segment_defaults

    vlp = segment_defaults(PROFILES["vlp16"])
    geos = [(sc.adaptive_radius, sc.adaptive_z_radius, sc.adaptive_reach_range, sc.adaptive_max_scale),
            (0.3, 0.35, 1.0, 3.0), (0.35, 0.7, 15.0, 2.5), (0.2, 0.3, 4.0, 4.0),
            (vlp["adaptive_radius"], vlp["adaptive_z_radius"], vlp["adaptive_reach_range"], vlp["adaptive_max_scale"])]
    assert adaptive._bands(*geos[0][::2], geos[0][3])[0]  # the defaults have bands
    assert len(adaptive._bands(*geos[-1][::2], geos[-1][3])[0]) == 4  # the VLP-16's: 1.5, 2, 4, 8
    bands = adaptive._bands
    for xyz in _segmenter_inputs(object_root, every=4):
        for g in geos:
            got = adaptive.adaptive_labels(xyz, *g)
            monkeypatch.setattr(adaptive, "_bands", lambda *a: ((), ()))
            want = adaptive.adaptive_labels(xyz, *g)
            monkeypatch.setattr(adaptive, "_bands", bands)
            assert np.array_equal(got, want), g


def test_the_adaptive_graph_refuses_a_nan_or_far_point_as_before():
    from delis.segment.adaptive import adaptive_labels

    for bad in (np.nan, 3e7):
        pts = _clumps(1)
        pts[5, 1] = bad
        with pytest.raises(ValueError, match="too far from the origin"):
            adaptive_labels(pts, 0.3, 0.35, 10.0, 3.0)


def test_absorb_fragments_is_the_brute_force_join():
    from delis.segment.adaptive import absorb_fragments, adaptive_labels

    pts = scattered_splinters(4)
    geo = (0.3, 0.35, 10.0, 3.0)
    lab = adaptive_labels(pts, *geo)
    out = absorb_fragments(pts, lab, *geo, small=10, reach=2.5)
    assert np.array_equal(out, ref.absorb_fragments(pts, lab, *geo, small=10, reach=2.5))
    assert out.max() < lab.max()  # something was joined


def _ground_inputs(p, cfg):
    from delis.ground import _bins

    p = np.asarray(p[:, :3], dtype=np.float32)
    x, y, z = (np.ascontiguousarray(p[:, d]) for d in range(3))
    return x, y, z, _bins(x, y, cfg), cfg.n_rings * cfg.n_sectors


@pytest.mark.parametrize("n_lowest", [1, 10, 40])
def test_ground_seed_sums_are_numpys_to_the_bit(n_lowest):
    from delis.ground import GroundConfig

    cfg = GroundConfig(n_lowest=n_lowest)
    x, y, z, b, nb = _ground_inputs(synthetic_scan(n_lowest), cfg)
    sums = np.empty((nb, 9))
    _native.ground_seed_sums(x, y, z, b, nb, n_lowest, float(cfg.seed_band), sums)
    assert np.array_equal(sums, ref.ground_seed_sums(x, y, z, b, nb, n_lowest, cfg.seed_band))


def test_ground_seed_sums_with_a_nan_height_keep_the_other_bins():
    """A height that is not finite sends the kernel to its insertion per point instead of the
    min-max one: every other bin's sums stay the same."""
    from delis.ground import GroundConfig

    cfg = GroundConfig()
    x, y, z, b, nb = _ground_inputs(synthetic_scan(4), cfg)
    empty = int(np.flatnonzero(np.bincount(b, minlength=nb) == 0)[0])
    want, got = np.empty((nb, 9)), np.empty((nb, 9))
    _native.ground_seed_sums(x, y, z, b, nb, 10, 0.2, want)
    x2, y2 = np.r_[x, np.float32(1)], np.r_[y, np.float32(1)]
    z2, b2 = np.r_[z, np.float32(np.nan)], np.r_[b, empty]
    _native.ground_seed_sums(x2, y2, z2, b2, nb, 10, 0.2, got)
    others = np.arange(nb) != empty
    assert np.array_equal(got[others], want[others]) and want[others, 0].sum() > 1000


def test_ground_heights_are_numpys_to_the_bit():
    from delis.ground import GroundConfig

    cfg = GroundConfig()
    x, y, z, b, nb = _ground_inputs(synthetic_scan(2), cfg)
    rng = np.random.default_rng(0)
    coef = rng.normal(0, 0.05, (nb, 3)) + [0, 0, -1.7]
    use, flat = rng.random(nb) < 0.7, rng.normal(-1.7, 0.1, nb)
    out = np.empty(len(z), dtype=bool)
    _native.ground_heights(x, y, z, b, coef, use, flat, 0.2, out.view(np.uint8))
    assert np.array_equal(out, ref.ground_heights(x, y, z, b, coef, use, flat, 0.2))


def test_ground_walk_is_numpys_to_the_bit():
    rng = np.random.default_rng(5)
    for nr, ns in ((24, 64), (3, 7), (1, 1)):
        h = rng.normal(-1.7, 0.3, nr * ns)
        h[rng.random(len(h)) < 0.05] = np.nan
        good = rng.random(len(h)) < 0.8
        thr = rng.uniform(0.1, 0.6, nr)
        use, flat = np.empty(len(h), bool), np.empty(len(h))
        _native.ground_walk(h, good.view(np.uint8), thr, -1.73, use.view(np.uint8), flat)
        want = ref.ground_walk(h, good, thr, -1.73, ns)
        assert np.array_equal(use, want[0]) and np.array_equal(flat, want[1])
        assert 0 < use.sum() < len(h) or nr == 1


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy on the NaN and huge points
@pytest.mark.parametrize("rings, sectors, reach", [(24, 64, 80.0), (7, 33, 50.3), (1, 2048, 120.0)])
def test_polar_bins_are_numpys_at_the_edges(rings, sectors, reach):
    """The ground's bins in one compiled pass against _bins with numpy's own azimuth: points on the
    sector edges, on the ring edges, at huge ranges, NaN and inf."""
    from delis.angles import azimuth_bins_numpy
    from delis.ground import GroundConfig, _bins, _polar_bins

    cfg = GroundConfig(n_rings=rings, n_sectors=sectors, max_range=reach)
    rng = np.random.default_rng(rings)
    ring_r = reach * (np.arange(rings + 1) / rings) ** 2 * (1 + np.array([0, 1e-7, -1e-7])[:, None])
    a = rng.uniform(-np.pi, np.pi, ring_r.size)
    on_rings = np.c_[ring_r.ravel() * np.cos(a), ring_r.ravel() * np.sin(a)]
    huge = rng.normal(0, 1, (100, 2)) * 10.0 ** rng.uniform(3, 38, (100, 1))
    p = np.concatenate([_edge_points(sectors, rng), on_rings, huge, [[3e38, 3e38], [-3e38, 1]]]).astype(np.float32)
    x, y = p[:, 0].copy(), p[:, 1].copy()
    assert np.array_equal(_polar_bins(x, y, cfg), _bins(x, y, cfg, azimuth=azimuth_bins_numpy))


def _odd_scans():
    """float32 (N, 4) scans with NaN, inf and far points, and one (N, 3)."""
    rng = np.random.default_rng(9)
    base = synthetic_scan(3)
    p = np.c_[base[:, :3], rng.random(len(base))].astype(np.float32)
    q = p.copy()
    q[::97, 0], q[5::101, 1], q[7::89, 2], q[11::83, 0] = np.nan, np.inf, 2000.0, -1000.0
    return [p, q, np.ascontiguousarray(q[:, :3]), rng.normal(0, 30, (9, 4)).astype(np.float32), p[:0]]


def test_mount_sample_is_numpys_to_the_bit():
    from delis.ground import _mount_sample, _mount_sample_numpy

    for p in _odd_scans():
        for reach in (60.0, 37.3):
            got, want = _mount_sample(p, reach), _mount_sample_numpy(p, reach)
            assert got[:3] == want[:3] and got[3].dtype == np.float32 and np.array_equal(got[3], want[3])


def test_finite_shift_is_numpys_to_the_bit():
    from delis.pipeline import _finite_shifted, _finite_shifted_numpy

    for p in _odd_scans():
        for dz in (0.0, 0.05, -1.234567):
            got, want = _finite_shifted(p, dz), _finite_shifted_numpy(p, dz)
            assert np.array_equal(got[0], want[0]) and got[1] == want[1]
            assert got[2].dtype == want[2].dtype and np.array_equal(got[2], want[2], equal_nan=True)
            assert (got[2] is p) == (dz == 0.0)


def test_crop_rows_are_numpys_to_the_bit():
    from delis.crop import CropConfig, crop_points, crop_points_numpy

    rng = np.random.default_rng(4)
    for p in _odd_scans():
        drop = rng.random(len(p)) < 0.3
        for cfg in (CropConfig(), CropConfig(min_range=1.1, max_range=33.3, min_z=-2.1, max_z=0.7)):
            (k, xyz), (k0, xyz0) = crop_points(p, drop, cfg), crop_points_numpy(p, drop, cfg)
            assert np.array_equal(k, k0) and xyz.dtype == np.float64 and xyz.flags.c_contiguous
            assert np.array_equal(xyz, xyz0) and (len(k) > 0 or len(p) < 10)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy on the huge points
def test_context_points_are_numpys_to_the_bit():
    from delis.context import _ground_points, _ground_points_numpy, _range_points, _range_points_numpy

    rng = np.random.default_rng(6)
    for p in _odd_scans():
        p = p.copy()
        p[1::53, :3] = rng.normal(0, 0.2, (len(p[1::53]), 3))  # within 0.5 m of the sensor
        p[2::61, :3] = 3e38  # finite, but x + y + z is not
        g = rng.random(len(p)) < 0.4
        labels = rng.integers(-1, 50, len(p))
        for got, want in ((_range_points(p, g, labels), _range_points_numpy(p, g, labels)),
                          (_ground_points(p, g), _ground_points_numpy(p, g))):
            assert len(got) == len(want)
            for a, b in zip(got, want):
                assert a.dtype == b.dtype and np.array_equal(a, b)


def test_cluster_rows_are_numpys_to_the_bit():
    from delis.clusters import _clustered, _clustered_numpy

    rng = np.random.default_rng(8)
    for p in _odd_scans():
        labels = rng.integers(-3, 40, len(p)).astype(np.int32)
        (q, lv), (q0, lv0) = _clustered(p, labels), _clustered_numpy(p, labels)
        assert q.dtype == q0.dtype and lv.dtype == lv0.dtype and q.flags.c_contiguous
        assert np.array_equal(q, q0, equal_nan=True) and np.array_equal(lv, lv0)


@pytest.mark.realdata
def test_the_camera_crop_keeps_the_points_in_view_only(object_root):
    """The camera crop takes crop_points' numpy path: a real scan's clusters with it are the
    points in the image, and fewer than without it."""
    import dataclasses

    from delis.calib import in_camera_view
    from delis.io.readers import open_input
    from delis.pipeline import PipelineConfig, segment_scan

    scan = open_input(str(object_root))[0]
    cfg = PipelineConfig()
    fov = dataclasses.replace(cfg, crop=dataclasses.replace(cfg.crop, camera_fov=True))
    segs = segment_scan(scan, fov)
    all_round, in_view = segment_scan(scan, cfg).labels >= 0, segs.labels >= 0
    assert 0 < in_view.sum() < all_round.sum()
    # the crop sees the scan as the stages do: shifted in z by the mounting's offset
    dz = 0.0 if segs.z_offset is None else float(segs.z_offset)
    assert in_camera_view(scan.points[in_view, :3] + np.float32([0, 0, dz]), scan.calib).all()


@pytest.mark.realdata
def test_sector_ground_is_the_numpy_reference_on_a_real_scan(object_root):
    from delis.ground import GroundConfig, ground_mask

    p = _real_scan_points(object_root)
    assert np.array_equal(ground_mask(p), ref.sector_ground(p, GroundConfig()))


@pytest.mark.parametrize("float32", [False, True])
def test_fit_boxes_is_the_reference_to_the_bit(float32):
    """Float64 clusters take the merge sort; float32 ones of 128 points or more the radix sort on x."""
    rng = np.random.default_rng(0)
    pts, labels = [], []
    for k in range(25):
        n = int(rng.integers(1, 300 if not float32 else 3000))
        p = rng.normal(0, 1, (n, 3)) * [rng.uniform(0.1, 3), rng.uniform(0.1, 1), 0.5] + rng.uniform(-30, 30, 3)
        if k % 5 == 0:
            p = np.round(p, 1)  # repeated x and y: the sort's ties and collinear hulls
        if k % 7 == 1:
            p[:, 0] -= np.median(p[:, 0])  # x on both sides of 0
            p[::9, 0] = 0.0
            p[1::9, 0] = -0.0  # equal to 0: one key
        if k % 7 == 3:  # columns of one x, y falling with the index: the sort must order them by y
            p[:, 0] = np.round(p[:, 0])
            p[:, 1] = -np.arange(n) * 0.01
        if float32:
            p = p.astype(np.float32).astype(np.float64)
        pts.append(p)
        labels.append(np.full(n, k))
    pts, labels = np.concatenate(pts), np.concatenate(labels)
    labels[::97] = -1  # ignored
    perm = rng.permutation(len(pts))
    pts, labels = np.ascontiguousarray(pts[perm]), np.ascontiguousarray(labels[perm])
    out = np.empty((27, 7))
    _native.fit_boxes(pts, labels, 27, out)  # two empty clusters: zeros
    assert np.array_equal(out, ref.fit_boxes(pts, labels, 27))
    assert not out[25:].any()


def test_lshape_scores_are_the_numpy_criterion():
    from delis.boxes import CRITERIA, _criterion_scores

    rng = np.random.default_rng(7)
    # the two visible sides of a 4 x 1.7 m box turned by 0.2 i, with noise: L-shapes
    side = rng.random((6, 64)) < 0.7
    t = rng.random((6, 64))
    u = np.where(side, 4.0 * t, 0.0) + rng.normal(0, 0.03, (6, 64))
    v = np.where(side, 0.0, 1.7 * t) + rng.normal(0, 0.03, (6, 64))
    a = 0.2 * np.arange(6)[:, None]
    pts = np.stack([np.cos(a) * u - np.sin(a) * v, np.sin(a) * u + np.cos(a) * v], -1)
    pts -= pts.mean(1, keepdims=True)
    angles = rng.uniform(0, np.pi / 2, (6, 17))
    for crit in CRITERIA:
        c, r = _criterion_scores(pts, angles, crit, 0.01), ref.lshape_scores(pts, angles, crit, 0.01)
        assert c.shape == (6, 17) and np.allclose(c, r, rtol=1e-9, atol=1e-9), crit


def test_tree_raw_is_the_numpy_walk_to_the_bit():
    from delis.classify.shape import SHAPE_FEATURES, ShapeModel

    m = ShapeModel.load()
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, len(SHAPE_FEATURES))) * 3
    X[rng.random(X.shape) < 0.1] = np.nan  # missing values go the way the trees learnt
    assert np.array_equal(m.raw(X), ref.tree_raw(X, m.arrays))
    # the kernel walks eight rows at a time: row counts around a block, and none
    for n in (0, 1, 7, 8, 9, 17):
        assert np.array_equal(m.raw(X[:n]), ref.tree_raw(X[:n], m.arrays)), n


def test_tree_raw_with_a_stump_and_a_lopsided_tree():
    """A tree that is a single leaf, and one whose rows stop at different depths in one block."""
    a = {"baseline": np.array([0.5, -0.25]),
         # tree 0: a leaf; tree 1: x0 <= 0 -> leaf, else x1 <= 1 (NaN right) -> two leaves deeper
         "feature": np.array([0, 0, 0, 1, 0, 0], np.int64), "threshold": np.array([0, 0.0, 0, 1.0, 0, 0]),
         "left": np.array([0, 2, 0, 4, 0, 0], np.int64), "right": np.array([0, 3, 0, 5, 0, 0], np.int64),
         "missing_left": np.array([0, 1, 0, 0, 0, 0], np.uint8), "is_leaf": np.array([1, 0, 1, 0, 1, 1], np.uint8),
         "value": np.array([0.125, 0, -1.0, 0, 2.0, 3.0]), "roots": np.array([0, 1], np.int64),
         "tree_class": np.array([1, 0], np.int64)}
    X = np.array([[-1.0, 0], [1, 0], [1, 2], [np.nan, 5], [1, np.nan], [0, 0], [2, 1], [3, 1.5], [-2, 9], [5, 0]])
    out = np.repeat(a["baseline"][None], len(X), 0)
    _native.tree_raw(X, *(a[k] for k in ("feature", "threshold", "left", "right", "missing_left", "is_leaf", "value",
                                         "roots", "tree_class")), out)
    assert np.array_equal(out, ref.tree_raw(X, a))
    assert out[:, 1].tolist() == [-0.125] * len(X)
    assert out[:, 0].tolist() == [-0.5, 2.5, 3.5, -0.5, 3.5, -0.5, 2.5, 3.5, -0.5, 2.5]
    # trees that are leaves only, over rows without features
    leaves = {k: v[[0, 2]] if k in ("threshold", "missing_left", "is_leaf", "value") else v for k, v in a.items()}
    leaves.update(feature=np.zeros(2, np.int64), left=np.zeros(2, np.int64), right=np.zeros(2, np.int64),
                  roots=np.array([0, 1], np.int64))
    out = np.zeros((3, 2))
    _native.tree_raw(np.zeros((3, 0)), *(leaves[k] for k in ("feature", "threshold", "left", "right", "missing_left",
                                                             "is_leaf", "value", "roots", "tree_class")), out)
    assert out.tolist() == [[-1.0, 0.125]] * 3


def test_lexsort_groups_is_numpys_lexsort():
    rng = np.random.default_rng(0)
    for n, k in ((5000, 40), (7, 3), (0, 1), (300, 1)):
        g = rng.integers(0, k, n)
        key = rng.random(n)
        key[::5] = 0.25  # ties go by index, as in the stable lexsort
        out = np.empty(n, np.int64)
        _native.lexsort_groups(g, key, k, out)
        assert np.array_equal(out, ref.lexsort_groups(g, key))



def test_lexsort_groups_with_a_head_sorts_each_groups_first_head():
    """head > 0: each group's first head are numpy's lexsort's; its others follow in some order."""
    rng = np.random.default_rng(1)
    for n, k, head in ((5000, 40, 128), (30000, 10, 128), (7, 3, 2), (0, 1, 128), (129, 1, 128), (1000, 1, 1),
                       (4000, 2, 17)):
        g = rng.integers(0, k, n)
        key = rng.random(n)
        key[::7] = 0.25  # many ties: the index decides
        if n > 2000:
            key[:1000] = np.sort(key[:1000])  # a run already in order
        out = np.empty(n, np.int64)
        _native.lexsort_groups(g, key, k, out, head)
        full = ref.lexsort_groups(g, key)
        starts = np.r_[0, np.cumsum(np.bincount(g, minlength=k))]
        for a, b in zip(starts[:-1], starts[1:]):
            h = min(head, b - a)
            assert np.array_equal(out[a:a + h], full[a:a + h]) and np.array_equal(np.sort(out[a:b]), np.sort(full[a:b]))
    with pytest.raises(ValueError, match="head"):
        _native.lexsort_groups(np.zeros(3, np.int64), np.zeros(3), 1, np.empty(3, np.int64), -1)


def test_cluster_bounds_are_numpys_and_the_filter_renumbers_gaps():
    from delis.segment import SegmentConfig, filter_clusters

    pts = _clumps(2)
    rng = np.random.default_rng(2)
    labels = rng.integers(-1, 30, len(pts)) * 3   # ids 0, 3, 6, ...: gaps; -3: no cluster
    labels[labels < 0] = -1
    k = int(labels.max()) + 1
    counts, lo, hi = np.empty(k, np.int64), np.empty((k, 3)), np.empty((k, 3))
    _native.cluster_bounds(pts, labels, counts, lo, hi)
    want = ref.cluster_bounds(pts, labels, k)
    assert np.array_equal(counts, want[0]) and np.array_equal(lo, want[1]) and np.array_equal(hi, want[2])
    ids, n = np.unique(labels[labels >= 0], return_counts=True)
    cfg = SegmentConfig(min_points=int(np.median(n)), max_extent=30.0, max_height=30.0)
    out = filter_clusters(pts, labels, cfg)
    # the kept clusters are those of enough points, numbered 0.. in the order of their old ids
    kept = ids[n >= cfg.min_points]
    assert 0 < len(kept) < len(ids)
    expect = np.full(len(pts), -1)
    for new, old in enumerate(kept):
        expect[labels == old] = new
    assert np.array_equal(out, expect)


def test_stream_draws_are_the_numpy_streams():
    """Groups in any order and of any size (one of 0 items), offsets into the stream, a seed of 63
    bits: the kernel's draws are the reference's; the keys of the resampling are in [0, 1)."""
    from delis.clusters import cluster_keys

    rng = np.random.default_rng(6)
    for n, k, first in ((5000, 40, 0), (7, 3, 128), (0, 1, 0), (300, 1, 5)):
        g = rng.integers(0, k, n)
        counts = np.bincount(g, minlength=k) if n else np.zeros(k, np.int64)
        seed = int(rng.integers(0, 2 ** 63))
        out = np.empty(n, np.int64)
        _native.stream_draws(g, counts, seed, first, out)
        assert np.array_equal(out, ref.stream_draws(g, counts, seed, first))
        keys = cluster_keys(g, counts, seed)
        assert np.array_equal(keys, ref.cluster_keys(g, counts, seed)) and ((keys >= 0) & (keys < 1)).all()
    with pytest.raises(ValueError, match="stream_draws"):
        _native.stream_draws(np.array([0, 3]), np.array([1, 1]), 1, 0, np.empty(2, np.int64))


def _context_both(monkeypatch, points, labels, ground, k):
    """context_features with the compiled steps and with the numpy references."""
    import delis.context as C

    got = C.context_features(points, labels, ground, n_clusters=k)
    monkeypatch.setattr(C, "_kernels", lambda: (ref.context_sums, ref.context_rings, ref.azimuth_bins,
                                                 ref.elevation_rows))
    want = C.context_features(points, labels, ground, n_clusters=k)
    return got, want


def test_context_kernels_are_numpys_to_the_bit(monkeypatch):
    """Clusters across the image's seam (azimuth pi), cells holding several points, points of no
    cluster, a NaN, a cluster without points, one wholly hidden behind another."""
    rng = np.random.default_rng(3)
    pts = synthetic_scan(1).astype(np.float64)
    ground = pts[:, 2] < -1.6
    labels = np.full(len(pts), -1, np.int64)
    labels[~ground] = (np.arange(int((~ground).sum())) * 7 // int((~ground).sum())).astype(np.int64)
    seam = np.c_[rng.uniform(-9, -8, (400, 1)), rng.uniform(-0.3, 0.3, (400, 1)), rng.uniform(-1.5, 0, (400, 1)),
                 np.zeros((400, 1))]
    behind = seam.copy()
    behind[:, 0] -= 5
    pts = np.concatenate([pts, seam, behind, [[np.nan, 1.0, 0.0, 0.0]]])
    labels = np.concatenate([labels, np.full(400, 7), np.full(400, 8), [3]])
    ground = np.concatenate([ground, np.zeros(801, bool)])
    got, want = _context_both(monkeypatch, pts, labels, ground, 10)
    assert np.array_equal(got, want)
    assert got[8, 1] > 0.5 and got[7, 1] == 0  # hidden behind the one in front; not the front one
    assert got[9, 3] == 0 and got[9, 0] == 1  # no points: has_context, no rings


@pytest.mark.realdata
def test_context_kernels_are_numpys_on_a_real_scan(monkeypatch, object_root):
    from delis.io.readers import open_input
    from delis.pipeline import PipelineConfig, segment_scan

    scan = open_input(str(object_root))[0]
    segs = segment_scan(scan, PipelineConfig())
    from delis.ground import ground_mask

    pts = scan.points.copy()   # as the stages saw it: the road brought to 1.73 m down
    pts[:, 2] += np.float32(segs.z_offset)
    got, want = _context_both(monkeypatch, pts, segs.labels, ground_mask(pts), len(segs))
    assert np.array_equal(got, want)
    assert np.array_equal(got, segs.context)
    assert len(got) > 20 and got[:, 1].max() > 0


def _edge_points(n, rng):
    """float32 points whose numpy azimuth bin value lies on or next to a bin edge, at several
    ranges, beside random ones, the axes, zeros, -0.0, a NaN and an inf."""
    k = np.arange(n + 1)
    a = (k * (2 * np.pi / n) - np.pi)[:, None] + np.array([0.0, 1e-7, -1e-7, 1e-6, -1e-6])[None, :]
    r = rng.uniform(0.5, 80, a.size)
    edges = np.c_[r * np.cos(a.ravel()), r * np.sin(a.ravel())]
    odd = [[0, 0], [0, -0.0], [-0.0, 0], [-0.0, -0.0], [1, 0], [-1, 0], [-1, -0.0], [0, 1], [0, -1],
           [np.nan, 1], [1, np.inf], [-np.inf, -np.inf], [1e-30, -1e-30], [3, 3], [-3, -3]]
    return np.concatenate([edges, rng.normal(0, 25, (50000, 2)), odd]).astype(np.float32)


@pytest.mark.filterwarnings("ignore:invalid value encountered in cast:RuntimeWarning")  # the NaN points
@pytest.mark.parametrize("n", [180, 1024, 2000, 2048, 2250, 4096])
def test_azimuth_bins_are_numpys_at_the_edges(n):
    from delis.angles import azimuth_bins

    p = _edge_points(n, np.random.default_rng(n))
    x, y = p[:, 0].copy(), p[:, 1].copy()
    got = azimuth_bins(x, y, n)
    assert np.array_equal(got, ref.azimuth_bins(x, y, n))
    out, unsure = np.empty(len(x), np.int64), np.empty(len(x), np.uint8)
    # the kernel asks numpy for few points: the edges built above, and 1-2% of the random ones
    assert _native.azimuth_bins(x, y, float(np.float32(np.pi)), float(np.float32(n / (2 * np.pi))), n, 0.004, out,
                                unsure) < 0.02 * 50000 + len(x) - 50000


@pytest.mark.filterwarnings("ignore:invalid value encountered in cast:RuntimeWarning")  # the NaN points
@pytest.mark.parametrize("low, step, h", [(-24.9, 0.42, 64), (-16.0, 2.0, 16), (-25.0, 0.2, 128), (-2.0, 0.35, 64)])
def test_elevation_rows_are_numpys_at_the_edges(low, step, h):
    from delis.angles import elevation_rows

    rng = np.random.default_rng(h)
    el = np.deg2rad(low + step * np.arange(-2, h + 3))[:, None] + np.array([0.0, 1e-7, -1e-7, 1e-6])[None, :]
    r = rng.uniform(0.5, 80, el.size)
    rb = np.concatenate([r * np.cos(el.ravel()), np.abs(rng.normal(0, 20, 50000)), [0, 0, -0.0, 1, np.nan, 1]])
    z = np.concatenate([r * np.sin(el.ravel()), rng.normal(0, 2, 50000), [0, -0.0, 0, np.inf, 1, -1e-30]])
    rb, z = rb.astype(np.float32), z.astype(np.float32)
    assert np.array_equal(elevation_rows(z, rb, low, step, h), ref.elevation_rows(z, rb, low, step, h))


@pytest.mark.realdata
def test_angle_bins_are_numpys_on_every_real_scan(object_root):
    """Every point of every object frame, with the ground's sectors and the context's image."""
    from delis.angles import azimuth_bins, elevation_rows
    from delis.context import ContextConfig
    from delis.ground import GroundConfig
    from delis.io.readers import open_input

    g, c = GroundConfig(), ContextConfig()
    for scan in open_input(str(object_root)):
        p = np.asarray(scan.points[:, :3], np.float32)
        x, y, z = p[:, 0].copy(), p[:, 1].copy(), p[:, 2].copy()
        rb = np.sqrt(x * x + y * y)
        for n in (g.n_sectors, c.azimuth_bins):
            assert np.array_equal(azimuth_bins(x, y, n), ref.azimuth_bins(x, y, n)), scan.frame
        assert np.array_equal(elevation_rows(z, rb, c.min_elev_deg, c.row_deg, c.n_rows),
                              ref.elevation_rows(z, rb, c.min_elev_deg, c.row_deg, c.n_rows)), scan.frame


def test_angle_kernels_refuse_bad_arguments():
    x = np.zeros(4, np.float32)
    out, u = np.empty(4, np.int64), np.empty(4, np.uint8)
    with pytest.raises(ValueError, match="azimuth_bins"):
        _native.azimuth_bins(x, x, 3.2, 1.0, 0, 0.004, out, u)
    with pytest.raises(ValueError, match="azimuth_bins"):
        _native.azimuth_bins(x, x[:3], 3.2, 1.0, 8, 0.004, out, u)
    with pytest.raises(ValueError, match="elevation_rows"):
        _native.elevation_rows(x, x, 57.3, -24.9, 0.0, 64, 0.001, out, u)
    with pytest.raises(TypeError, match="elevation_rows"):
        _native.elevation_rows(x.astype(np.float64), x, 57.3, -24.9, 0.42, 64, 0.001, out, u)


@pytest.mark.realdata
def test_the_clusters_normalised_by_the_compiled_pass_are_numpys_to_the_bit(object_root):
    """delis.sample's normalisation and size features, compiled (centre_points, bev_extents) and
    in numpy: the same bits on every scan's resampled clusters, and on clusters far from the
    origin, of one point, all at one place, or a tenth of a millimetre wide; float64 input too."""
    from delis.io.readers import open_input
    from delis.pipeline import PipelineConfig, segment_scan
    from delis.sample import normalize, normalize_numpy, normalize_with_features, shape_features

    ds = open_input(str(object_root))
    rng = np.random.default_rng(1)
    stacks = [segment_scan(ds[i], PipelineConfig()).raw_points for i in range(0, len(ds), max(1, len(ds) // 8))]
    stacks += [rng.normal(0, 3, (40, 128, 3)).astype(np.float32) + 100, np.zeros((3, 128, 3), np.float32),
               np.ones((2, 1, 3), np.float32), (rng.normal(0, 1, (5, 7, 3)) * 1e-4).astype(np.float32),
               rng.normal(0, 5, (6, 128, 4)), np.zeros((0, 128, 3), np.float32)]
    for p in stacks:
        norm, feat = normalize_with_features(p)
        want_norm, want_feat = ref.normalize_with_features(p)
        assert norm.dtype == feat.dtype == np.float32
        assert np.array_equal(norm, want_norm) and np.array_equal(feat, want_feat)
        assert np.array_equal(normalize(p), normalize_numpy(p)) and np.array_equal(shape_features(p), want_feat)
    assert sum(len(p) for p in stacks) > 500
    p = np.zeros((2, 4, 3), np.float32)
    with pytest.raises(ValueError, match="centre_points: p must be"):
        _native.centre_points(p, np.empty((2, 3, 3), np.float32), np.empty_like(p), np.empty(2, np.float32),
                              np.empty((2, 4), np.float32))
    with pytest.raises(ValueError, match="bev_extents: c must be"):
        _native.bev_extents(p, np.zeros(3, np.float32), np.zeros(2, np.float32), np.empty((2, 2), np.float32))


def test_cluster_means_are_numpys_bincount_to_the_bit():
    """The centroids' kernel against np.bincount's sums / counts: clusters in any order, sizes from
    one point up, an empty cluster, large offsets that round; and build_segments on float64 (N, 4)."""
    from delis.clusters import build_segments
    from delis.sample import SampleConfig

    rng = np.random.default_rng(4)
    for n, k in ((1, 1), (500, 7), (60000, 150)):
        p = rng.normal(0, 10, (n, 3)) + rng.choice([0.0, 1e7], (n, 1))
        lab = rng.integers(0, k, n)
        counts = np.bincount(lab, minlength=k + 1)  # the last cluster has no point
        out = np.empty((k + 1, 3))
        _native.cluster_means(p, lab, counts, out)
        assert np.array_equal(out, ref.cluster_means(p, lab, counts))
    with pytest.raises(ValueError, match="cluster_means: a label outside"):
        _native.cluster_means(np.zeros((1, 3)), np.array([3]), np.ones(2, np.int64), np.empty((2, 3)))
    pts = np.c_[rng.normal(0, 5, (400, 3)), np.zeros(400)]
    segs = build_segments(pts, np.repeat(np.arange(4, dtype=np.int32), 100), SampleConfig())
    assert np.array_equal(segs.centroids, np.stack([pts[i * 100:(i + 1) * 100, :3].sum(0) / 100
                                                    for i in range(4)]).astype(np.float32))


def test_window_sums_are_numpys_summed_area_tables_to_the_bit():
    """The local ground's window sums, compiled and in numpy: random grids with empty and full
    cells, windows at the edges and past them (clipped), one cell; and a bad cell refused."""
    from delis.context import _window_sums

    rng = np.random.default_rng(6)
    for nx, ny, m, k in ((1, 1, 5, 2), (40, 25, 3000, 60), (170, 160, 14000, 130)):
        flat = rng.integers(0, nx * ny, m)
        gz = (rng.normal(-1.7, 0.3, m) + rng.choice([0.0, 1e4], m)).astype(np.float32)
        kx, ky = rng.integers(0, nx, k), rng.integers(0, ny, k)
        w = int(rng.integers(1, 5))
        win = (np.clip(kx - w, 0, nx), np.clip(kx + w + 1, 0, nx), np.clip(ky - w, 0, ny), np.clip(ky + w + 1, 0, ny))
        got, want = _window_sums(flat, gz, nx, ny, *win), ref.window_sums(flat, gz, nx, ny, *win)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    with pytest.raises(ValueError, match="window_sums: .* outside the grid"):
        _window_sums(np.array([4]), np.zeros(1, np.float32), 2, 2, *(np.zeros(1, np.int64),) * 4)


def test_context_kernels_refuse_labels_beyond_the_clusters():
    from delis.context import context_features

    pts = synthetic_scan(0)
    with pytest.raises(ValueError, match="context_sums"):
        context_features(pts, np.full(len(pts), 5), None, n_clusters=2)


# --- the glue: dtype, contiguity, writability ---------------------------------------------------

def test_int64_points_to_fit_boxes_are_refused_naming_the_argument():
    p = np.arange(30, dtype=np.int64).reshape(10, 3)  # 8-byte items, like float64: passed before
    with pytest.raises(TypeError, match=r"fit_boxes: p must be a float64 array, got format 'l'"):
        _native.fit_boxes(p, np.zeros(10, np.int64), 1, np.empty((1, 7)))
    with pytest.raises(TypeError, match="fit_boxes: labels must be a int64 array"):
        _native.fit_boxes(p.astype(float), np.zeros(10), 1, np.empty((1, 7)))


@pytest.mark.parametrize("bad, err, match", [
    (np.zeros(6, np.float32), TypeError, "keys must be a float64 array, got format 'f'"),
    (np.zeros(12)[::2], ValueError, "keys must be C-contiguous"),
    ([0.0] * 6, TypeError, "keys must be a float64 array, not list"),
    (np.zeros(6).astype(">f8"), TypeError, "keys must be a float64 array, got format '>d'"),
])
def test_the_glue_names_the_kernel_and_the_argument(bad, err, match):
    with pytest.raises(err, match=match):
        _native.lexsort_groups(np.zeros(6, np.int64), bad, 1, np.empty(6, np.int64))


def test_outputs_must_be_writable_and_inputs_of_the_right_kind():
    out = np.empty(3, np.int64)
    out.flags.writeable = False
    with pytest.raises(ValueError, match="lexsort_groups: order must be writable"):
        _native.lexsort_groups(np.zeros(3, np.int64), np.zeros(3), 1, out)
    x = np.zeros(3, np.float32)
    with pytest.raises(TypeError, match="ground_seed_sums: x must be a float32 array"):
        _native.ground_seed_sums(x.astype(np.float64), x, x, np.zeros(3, np.int64), 4, 10, 0.2, np.empty((4, 9)))
    with pytest.raises(TypeError, match="ground_heights: use_plane must be a uint8 \\(or bool\\) array"):
        _native.ground_heights(x, x, x, np.zeros(3, np.int64), np.zeros((1, 3)), np.zeros(1, np.int16),
                               np.zeros(1), 0.2, np.empty(3, np.uint8))
    # int64 as the standard-size format ('<q', e.g. from a memoryview cast) is int64 too
    g = memoryview(np.zeros(3, np.int64).tobytes()).cast("q")
    o = np.empty(3, np.int64)
    _native.lexsort_groups(g, np.array([0.3, 0.1, 0.2]), 1, o)
    assert o.tolist() == [1, 2, 0]


# --- the process's heap (delis/heap.py) -----------------------------------------------------------

_FAULTS = """
import resource, sys, numpy as np
def faults():
    # as a scan does: many arrays alive at once, then all freed
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(8):
        live = [np.ones(500_000) for _ in range(20)]   # 4 MB each, 80 MB in all
        del live
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
faults()                         # glibc's bounds settle
first = faults()
from delis.heap import keep_freed_memory
done = keep_freed_memory()
faults()                         # the heap grows once
print(done, first, faults())
"""


def test_kept_heap_stops_faulting_pages_in_for_each_array():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _FAULTS], capture_output=True, text=True, check=True).stdout.split()
    done, before, after = out[0] == "True", int(out[1]), int(out[2])
    import platform

    if platform.libc_ver()[0] != "glibc":
        assert not done
        pytest.skip("keep_freed_memory does nothing without glibc")
    assert done
    if before < 8 * 20 * 100:
        pytest.skip(f"this system faults in few pages per array even with glibc's bounds ({before} for 160 arrays "
                    "of 4 MB): nothing to compare")
    assert after < before / 10, (before, after)


def test_bias_relu_and_max_pool_are_numpys_to_the_bit():
    rng = np.random.default_rng(0)
    for m, w in ((4096, 8), (128, 64), (3, 1), (0, 5), (7, 33)):
        x = (rng.normal(size=(m, w)) * 3).astype(np.float32)
        b = rng.normal(size=w).astype(np.float32)
        if m:
            x[0, 0], x[-1, -1] = np.nan, -0.0
            b[0] = -x[min(1, m - 1), 0]  # a sum of exactly zero
        y = x.copy()
        _native.bias_relu(y, b)
        r = ref.bias_relu(x, b)
        assert np.array_equal(y.view(np.uint32), r.view(np.uint32)), (m, w)  # NaN and the sign of zero too
    for g, n, w in ((32, 128, 64), (1, 1, 4), (5, 3, 7), (2, 128, 128)):
        x = rng.normal(size=(g * n, w)).astype(np.float32)
        x[0, 1] = np.nan
        out = np.empty((g, w), np.float32)
        _native.max_pool(x, g, out)
        r = ref.max_pool(x, g)
        assert np.array_equal(out, r, equal_nan=True) and np.isnan(out[0, 1]), (g, n, w)
    with pytest.raises(ValueError, match="bias_relu"):
        _native.bias_relu(np.zeros((4, 3), np.float32), np.zeros(2, np.float32))
    with pytest.raises(ValueError, match="max_pool"):
        _native.max_pool(np.zeros((7, 3), np.float32), 2, np.zeros((2, 3), np.float32))
    with pytest.raises(ValueError, match="max_pool"):
        _native.max_pool(np.zeros((8, 3), np.float32), 2, np.zeros((2, 4), np.float32))
    with pytest.raises(TypeError, match="float32"):
        _native.bias_relu(np.zeros((4, 3)), np.zeros(3, np.float32))


def test_the_numpy_pointnet_with_its_kernels_is_the_numpy_formulas_to_the_bit(monkeypatch):
    """The bundled export's logits, with the compiled steps and with numpy's own, on real
    clusters: the same bits (the products are numpy's in both)."""
    from delis.classify import numpy_net
    from delis.classify.checkpoint import BUNDLED_MODEL
    from delis.classify.inputs import inputs_from_raw
    from delis.io.readers import open_input
    from delis.pipeline import PipelineConfig, segment_scan

    net = numpy_net.NumpyPointNet.load(BUNDLED_MODEL.with_suffix(".npz"))
    if net is None:
        pytest.skip("no numpy export of the bundled model")
    segs = segment_scan(open_input(str(SAMPLE))[0], PipelineConfig())
    x, e = inputs_from_raw(np.asarray(segs.raw_points, np.float32))
    c = np.asarray(segs.context, np.float32)[:, :net.n_context]
    fast = net(x, e, c)
    monkeypatch.setattr(numpy_net, "_bias_relu", ref.bias_relu)
    monkeypatch.setattr(numpy_net, "_max_pool", ref.max_pool)
    slow = net(x, e, c)
    assert len(fast) > 10 and np.array_equal(fast.view(np.uint32), slow.view(np.uint32))


def test_shape_moments_are_the_sums_in_numpys_order():
    rng = np.random.default_rng(1)
    for k, p in ((127, 128), (1, 1), (5, 7), (0, 128)):
        r = rng.normal(size=(k, p, 3)) * 5 + rng.normal(size=(k, 1, 3)) * 20
        d, cov = np.empty_like(r), np.empty((k, 3, 3))
        _native.shape_moments(r, d, cov)
        rd, rc = ref.shape_moments(r)
        assert np.array_equal(d, rd) and np.array_equal(cov, rc), (k, p)
        # which is what numpy's own mean and einsum give
        assert np.array_equal(d, r - r.mean(1, keepdims=True)) and np.array_equal(cov, np.einsum("kni,knj->kij", d, d))
    with pytest.raises(ValueError, match="shape_moments"):
        _native.shape_moments(np.zeros((2, 4, 2)), np.zeros((2, 4, 2)), np.zeros((2, 3, 3)))
