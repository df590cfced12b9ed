"""The numpy (and scipy) references of the compiled kernels of ``delis._native``, one per kernel.

Each gives what its kernel gives, written for clarity, not speed; ``tests/stages/test_native.py`` holds
every kernel to its reference. Where a kernel promises the same floating-point result (the ground
sums, the box fit, the trees, the sort), the reference does the same arithmetic in the same order
and the test asks for equality; the L-shape criterion sums in another order (allclose); the
segmentation kernels give partitions, compared up to renumbering.

=====================  ==========================  =============================================
kernel                 reference                   used by
=====================  ==========================  =============================================
``union_find``         :func:`radius_components`   delis/segment/radius_graph.py (grid backend)
``union_find_scaled``  :func:`adaptive_components` delis/segment/adaptive.py (grid backend)
``absorb_fragments``   :func:`absorb_fragments`    delis/segment/adaptive.py
``cell_sort``          :func:`cell_sort`           delis/segment/adaptive.py (grid backend)
``adaptive_cells``     :func:`adaptive_cells`      delis/segment/adaptive.py (grid backend)
``ground_seed_sums``   :func:`ground_seed_sums`    delis/ground.py (and :func:`sector_ground`)
``ground_heights``     :func:`ground_heights`      delis/ground.py
``fit_boxes``          :func:`fit_boxes`           delis/geometry.py
``lshape_scores``      :func:`lshape_scores`       delis/boxes.py
``tree_raw``           :func:`tree_raw`            delis/classify/shape.py
``lexsort_groups``     :func:`lexsort_groups`      delis/clusters.py (resampling)
``cluster_bounds``     :func:`cluster_bounds`      delis/segment/__init__.py (the size filters)
``stream_draws``       :func:`stream_draws`        delis/clusters.py (:func:`cluster_keys`)
``context_sums``       :func:`context_sums`        delis/context.py
``context_rings``      :func:`context_rings`       delis/context.py
``azimuth_bins``       :func:`azimuth_bins`        delis/ground.py, delis/context.py (via delis/angles.py)
``elevation_rows``     :func:`elevation_rows`      delis/context.py (via delis/angles.py)
``bias_relu``          :func:`bias_relu`           delis/classify/numpy_net.py
``max_pool``           :func:`max_pool`            delis/classify/numpy_net.py
``shape_moments``      :func:`shape_moments`       delis/classify/shape.py
=====================  ==========================  =============================================
"""

from __future__ import annotations

import math

import numpy as np


# --- segmentation ------------------------------------------------------------------------------

def _components(n: int, pairs: np.ndarray) -> np.ndarray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1].astype(np.int64)


def radius_components(xyz: np.ndarray, r: float) -> np.ndarray:
    """(N, 3) -> (N,) component ids of the graph joining points closer than r (``union_find``)."""
    from scipy.spatial import cKDTree

    # query_pairs takes pairs with distance <= r; r shrunk by one ulp keeps "closer than r"
    pairs = cKDTree(xyz).query_pairs(np.nextafter(r, 0), output_type="ndarray")
    return _components(len(xyz), pairs)


def reach_scale(xyz: np.ndarray, reach_range: float, max_scale: float) -> np.ndarray:
    """(N, 3) -> (N,) s = clip(BEV range / reach_range, 1, max_scale)."""
    return np.clip(np.hypot(xyz[:, 0], xyz[:, 1]) / reach_range, 1.0, max_scale)


def adaptive_components(xyz: np.ndarray, radius: float, z_radius: float, reach_range: float,
                        max_scale: float) -> np.ndarray:
    """(N, 3) -> (N,) component ids of the adaptive graph (``union_find_scaled``): i and j join
    when |q_i - q_j| < max(s_i, s_j), q = (x / radius, y / radius, z / z_radius)."""
    from scipy.spatial import cKDTree

    q = xyz[:, :3] / np.array([radius, radius, z_radius])
    s = reach_scale(xyz, reach_range, max_scale)
    pairs = cKDTree(q).query_pairs(max_scale, output_type="ndarray")
    d2 = ((q[pairs[:, 0]] - q[pairs[:, 1]]) ** 2).sum(1)
    sp = np.maximum(s[pairs[:, 0]], s[pairs[:, 1]])
    return _components(len(xyz), pairs[d2 < sp * sp])


def cluster_means(p: np.ndarray, labels: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(k, 3) float64 ``cluster_means``: per cluster np.bincount's sum of its points / max(count, 1)."""
    k = len(counts)
    sums = np.stack([np.bincount(labels, weights=p[:, d], minlength=k) for d in range(3)], 1).astype(np.float64)
    return sums / np.maximum(counts, 1)[:, None]


def normalize_with_features(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``centre_points`` and ``bev_extents``, through delis/sample.py: the clusters' unit-sphere
    points and size features by numpy's formulas (the definitions live there)."""
    from ..sample import normalize_with_features_numpy

    return normalize_with_features_numpy(points)


def window_sums(flat, w, nx: int, ny: int, a0, a1, b0, b1):
    """``window_sums``: the local ground's summed-area window sums by numpy's steps (the
    definition lives in delis/context.py)."""
    from ..context import window_sums_numpy

    return window_sums_numpy(flat, w, nx, ny, a0, a1, b0, b1)


def component_labels(parent: np.ndarray, pa: np.ndarray, pb: np.ndarray, q: np.ndarray, order: np.ndarray,
                     inv_side: float, offset: float, dim: int) -> np.ndarray:
    """``component_labels``: the components of the forest ``parent`` and the pairs (pa, pb) over the
    sorted points, numbered by the smallest key of a cell ``(q * inv_side + offset)`` among their
    points; (n,) for the input points (sorted point i is input point ``order[i]``)."""
    n = len(parent)
    comp = _components(n, np.c_[np.r_[np.arange(n), pa], np.r_[parent, pb]])
    cells = (q * inv_side + offset).astype(np.int64)
    key = (cells[:, 0] * dim + cells[:, 1]) * dim + cells[:, 2]
    first = np.full(comp.max() + 1, np.iinfo(np.int64).max)
    np.minimum.at(first, comp, key)
    rank = np.empty_like(first)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    out = np.empty(n, dtype=np.int64)
    out[order] = rank[comp]
    return out


def absorb_fragments(xyz, labels, radius, z_radius, reach_range, max_scale, small, reach) -> np.ndarray:
    """``absorb_fragments`` by brute force: every small-cluster point against every point; the
    joined clusters numbered by their smallest old id, in order."""
    q = xyz[:, :3] / np.array([radius, radius, z_radius])
    s = reach_scale(xyz, reach_range, max_scale)
    counts = np.bincount(labels)
    k = len(counts)
    best = np.full(k, np.inf)
    link = np.full(k, -1)
    for i in np.flatnonzero(counts[labels] < small):  # in point order: ties go to the earlier point
        d2 = ((q - q[i]) ** 2).sum(1)
        ok = (labels != labels[i]) & (d2 < (reach * np.maximum(s, s[i])) ** 2)
        if ok.any():
            j = np.flatnonzero(ok)[np.argmin(d2[ok])]
            if d2[j] < best[labels[i]]:
                best[labels[i]], link[labels[i]] = d2[j], labels[j]
    a = np.flatnonzero(link >= 0)
    return _components(k, np.stack([a, link[a]], 1))[labels]


# --- the sector ground -------------------------------------------------------------------------

def ground_seed_sums(x, y, z, bins, nb: int, n_lowest: int, seed_band: float) -> np.ndarray:
    """(N,) float32 x, y, z and bins -> (nb, 9) float64: per bin, over its seeds (below the mean z
    of its n_lowest lowest points + seed_band), the count and the sums of x, y, z, xx, xy, yy, xz,
    yz (products in float32, sums in float64, in point order)."""
    oz = np.argsort(z)
    order = oz[np.argsort(bins[oz], kind="stable")]
    bs, zs = bins[order], z[order]
    starts = np.searchsorted(bs, np.arange(nb))
    counts = np.bincount(bins, minlength=nb)
    low = np.arange(len(bs)) - starts[bs] < n_lowest
    lpr = np.bincount(bs[low], weights=zs[low], minlength=nb) / np.maximum(np.minimum(counts, n_lowest), 1)
    seed = z < lpr[bins] + seed_band
    sb, xs, ys, zz = bins[seed], x[seed], y[seed], z[seed]
    cols = (np.ones_like(xs), xs, ys, zz, xs * xs, xs * ys, ys * ys, xs * zz, ys * zz)
    return np.stack([np.bincount(sb, weights=w, minlength=nb) for w in cols], 1)


def ground_heights(x, y, z, bins, coef, use_plane, flat, distance: float) -> np.ndarray:
    """(N,) bool: the point lies less than ``distance`` above its bin's plane (z = a x + b y + c,
    where use_plane) or flat height."""
    b = bins
    height = np.where(use_plane[b], z - (coef[b, 0] * x + coef[b, 1] * y + coef[b, 2]), z - flat[b])
    return height < distance


def sector_ground(p: np.ndarray, cfg) -> np.ndarray:
    """The whole sector ground (delis/ground.py's ``sectors``) in numpy: (N, >=3) -> (N,) bool."""
    from ..ground import _bins, _ring_edges

    p = np.asarray(p[:, :3], dtype=np.float32)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    edges = _ring_edges(cfg)
    nb = cfg.n_rings * cfg.n_sectors
    b = _bins(x, y, cfg, azimuth=azimuth_bins)
    n, sx, sy, sz, sxx, sxy, syy, sxz, syz = ground_seed_sums(x, y, z, b, nb, cfg.n_lowest, cfg.seed_band).T
    A = np.stack([np.stack([sxx, sxy, sx], -1), np.stack([sxy, syy, sy], -1), np.stack([sx, sy, n], -1)], -2)
    A = A + np.eye(3) * 1e-6
    rhs = np.stack([sxz, syz, sz], -1)
    enough = n >= 5
    coef = np.zeros((nb, 3))
    coef[enough] = np.linalg.solve(A[enough], rhs[enough][..., None])[..., 0]
    rm = 0.5 * (edges[:-1] + edges[1:])
    am = (np.arange(cfg.n_sectors) + 0.5) / cfg.n_sectors * 2 * np.pi - np.pi
    plane_h = (coef[:, 0] * (rm[:, None] * np.cos(am)).ravel() + coef[:, 1] * (rm[:, None] * np.sin(am)).ravel()
               + coef[:, 2])
    tan_s = np.tan(np.radians(cfg.max_slope_deg))
    slope_ok = np.hypot(coef[:, 0], coef[:, 1]) <= tan_s
    thr = [cfg.max_step + tan_s * (edges[k + 1] - edges[k]) for k in range(cfg.n_rings)]
    use_plane, flat_h = ground_walk(plane_h, enough & slope_ok, thr, -cfg.profile_height, cfg.n_sectors)
    return ground_heights(x, y, z, b, coef, use_plane, flat_h, cfg.distance)


def ground_walk(plane_h, good, thr, ref0: float, n_sectors: int):
    """(use_plane, flat_h) (nb,): the walk outward, ring by ring, every sector at once. A good bin
    whose plane height plane_h lies within its ring's thr of the sector's ref is used, and its
    height becomes the ref of the next ring; flat_h is the ref each bin saw (ref0 at first)."""
    ref = np.full(n_sectors, ref0)
    use_plane, flat_h = np.zeros(len(plane_h), dtype=bool), np.zeros(len(plane_h))
    for k in range(len(thr)):
        sl = slice(k * n_sectors, (k + 1) * n_sectors)
        ok = good[sl] & (np.abs(plane_h[sl] - ref) <= thr[k])
        use_plane[sl], flat_h[sl] = ok, ref
        ref = np.where(ok, plane_h[sl], ref)
    return use_plane, flat_h


# --- boxes -------------------------------------------------------------------------------------

def _cross(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _fit_one(p: np.ndarray) -> list:
    """One cluster's box (x, y, z, l, w, h, yaw), its points (P, 3) sorted by x, then y."""
    z0, z1 = float(p[:, 2].min()), float(p[:, 2].max())
    pts = [(float(a), float(b)) for a, b in p[:, :2]]
    hull: list = []  # Andrew's monotone chain: lower, then upper
    for q in pts:
        while len(hull) >= 2 and _cross(hull[-2], hull[-1], q) <= 0:
            hull.pop()
        hull.append(q)
    lo = len(hull) + 1
    for q in reversed(pts[:-1]):
        while len(hull) >= lo and _cross(hull[-2], hull[-1], q) <= 0:
            hull.pop()
        hull.append(q)
    if len(hull) > 1:
        hull.pop()  # the last point repeats the first
    h = len(hull)
    best, ba, bu0, bu1, bv0, bv1 = math.inf, 0.0, 0.0, 0.0, 0.0, 0.0
    for j in range(h):
        dx = hull[(j + 1) % h][0] - hull[j][0]
        dy = hull[(j + 1) % h][1] - hull[j][1]
        if dx == 0.0 and dy == 0.0 and h > 1:
            continue
        a = math.atan2(dy, dx) if h > 1 else 0.0
        ca, sa = math.cos(a), math.sin(a)
        us = [ca * x + sa * y for x, y in hull]
        vs = [-sa * x + ca * y for x, y in hull]
        u0, u1, v0, v1 = min(us), max(us), min(vs), max(vs)
        area = (u1 - u0) * (v1 - v0)
        # ties (collinear clusters have zero area): the longer rectangle
        if area < best - 1e-12 or (abs(area - best) <= 1e-12 and (u1 - u0) > (bu1 - bu0)):
            best, ba, bu0, bu1, bv0, bv1 = area, a, u0, u1, v0, v1
    l, w, a = bu1 - bu0, bv1 - bv0, ba
    uc, vc, ca, sa = 0.5 * (bu0 + bu1), 0.5 * (bv0 + bv1), math.cos(ba), math.sin(ba)
    if w > l:
        l, w, a = w, l, a + math.pi / 2
    y = math.fmod(a + math.pi / 2, math.pi)
    if y < 0:
        y += math.pi
    return [ca * uc - sa * vc, sa * uc + ca * vc, 0.5 * (z0 + z1), l, w, z1 - z0, y - math.pi / 2]


def fit_boxes(points: np.ndarray, labels: np.ndarray, k: int) -> np.ndarray:
    """(N, 3), (N,) ids 0..k-1 (others ignored) -> (k, 7) min-area BEV boxes ``(x, y, z, l, w, h,
    yaw)``, l >= w, yaw in [-pi/2, pi/2) (``fit_boxes``; zeros for an empty cluster): the convex
    hull by the monotone chain over the points sorted by (x, y, index), then the hull edge whose
    rectangle has the smallest area."""
    out = np.zeros((k, 7))
    for c in range(k):
        idx = np.flatnonzero(labels == c)
        if len(idx):
            p = points[idx]
            out[c] = _fit_one(p[np.lexsort((idx, p[:, 1], p[:, 0]))])
    return out


def lshape_scores(p: np.ndarray, angles: np.ndarray, criterion: str, d0: float) -> np.ndarray:
    """Scores (K, A) of headings angles (K, A) for centred points p (K, P, 2), larger is better:
    the L-shape criterion (variance, closeness or area) of Zhang et al. 2017 (``lshape_scores``)."""
    from ..boxes import edge_distances, project_on_axes

    c1, c2 = project_on_axes(p, angles)
    if criterion == "area":
        return -(np.ptp(c1, -1) * np.ptp(c2, -1))
    d1, d2 = edge_distances(c1), edge_distances(c2)
    if criterion == "closeness":
        return (1.0 / np.maximum(np.minimum(d1, d2), d0)).sum(-1)
    on1 = d1 < d2
    n1 = np.maximum(on1.sum(-1), 1)
    n2 = np.maximum((~on1).sum(-1), 1)
    e1, e2 = np.where(on1, d1, 0), np.where(on1, 0, d2)
    v1 = (e1 * e1).sum(-1) / n1 - (e1.sum(-1) / n1) ** 2
    v2 = (e2 * e2).sum(-1) / n2 - (e2.sum(-1) / n2) ** 2
    return -(v1 + v2)


def cell_sort(q: np.ndarray, inv_side: float, offset: float, dim: int):
    """The grid cells of points (n, 3) float64 and the points in cell order (``cell_sort``):
    (sorted keys, order, lohi): cells ``(q * inv_side + offset).astype(int64)``, keys ``(cx * dim +
    cy) * dim + cz``, order the stable argsort of the keys, lohi the smallest and largest cell per
    axis."""
    cells = (q * inv_side + offset).astype(np.int64)
    key = (cells[:, 0] * dim + cells[:, 1]) * dim + cells[:, 2]
    order = np.argsort(key, kind="stable")
    return key[order], order, np.r_[cells.min(0), cells.max(0)]


# --- the shape model's trees and the resampling's sort -----------------------------------------

def tree_raw(X: np.ndarray, a: dict) -> np.ndarray:
    """(K, F) features, the arrays of a :class:`delis.classify.shape.ShapeModel` -> (K, C) raw scores:
    the baseline plus every tree's leaf value, tree by tree (``tree_raw``)."""
    out = np.repeat(np.asarray(a["baseline"], np.float64)[None, :], len(X), axis=0)
    rows = np.arange(len(X))
    for root, c in zip(a["roots"].tolist(), a["tree_class"].tolist()):
        j = np.full(len(X), root)
        while True:
            inner = ~a["is_leaf"][j].astype(bool)
            if not inner.any():
                break
            ji = j[inner]
            v = X[rows[inner], a["feature"][ji]]
            left = np.where(np.isnan(v), a["missing_left"][ji].astype(bool), v <= a["threshold"][ji])
            j[inner] = np.where(left, a["left"][ji], a["right"][ji])
        out[:, c] += a["value"][j]
    return out


def lexsort_groups(groups: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """(N,) indices sorted by group, then key, then index (``lexsort_groups``)."""
    return np.lexsort((keys, groups))


def cluster_bounds(p: np.ndarray, labels: np.ndarray, k: int):
    """(counts (k,), lo (k, 3), hi (k, 3)) of the points (n, 3) of each cluster 0..k-1 (labels
    below 0: none; ``cluster_bounds``); +inf / -inf bounds for a cluster without points."""
    sel = labels >= 0
    lab, q = labels[sel], p[sel]
    lo, hi = np.full((k, 3), np.inf), np.full((k, 3), -np.inf)
    np.minimum.at(lo, lab, q)
    np.maximum.at(hi, lab, q)
    return np.bincount(lab, minlength=k), lo, hi


_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser on uint64 arrays (wrapping arithmetic): a bijection that scatters
    nearby inputs over all 64 bits."""
    with np.errstate(over="ignore"):
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def stream_draws(groups: np.ndarray, counts: np.ndarray, seed: int, first: int) -> np.ndarray:
    """(N,) int64: item ``first + rank`` (rank: the item's place among its group's, in order) of
    the random stream of (seed, the group's size), shifted right by 11 (``stream_draws``)."""
    groups = np.asarray(groups, dtype=np.int64)
    by = np.argsort(groups, kind="stable")
    start = np.r_[0, np.cumsum(np.bincount(groups, minlength=len(counts)))[:-1]].astype(np.int64)
    rank = np.empty(len(groups), np.int64)
    rank[by] = np.arange(len(groups)) - start[groups[by]]
    with np.errstate(over="ignore"):
        base = _mix(np.uint64(seed) ^ _mix(np.asarray(counts, dtype=np.uint64)[groups] * _GOLDEN))
        h = _mix(base + (rank + first).astype(np.uint64) * _GOLDEN)
    return (h >> np.uint64(11)).astype(np.int64)


def cluster_keys(lv: np.ndarray, counts: np.ndarray, seed: int) -> np.ndarray:
    """(N,) float64 keys in [0, 1) of :func:`delis.clusters.cluster_keys`: :func:`stream_draws`
    from item 0, times 2**-53."""
    return stream_draws(lv, counts, seed, 0).astype(np.float64) * (2.0 ** -53)


# --- the scan context --------------------------------------------------------------------------

def context_sums(lab, ri, cell, x, y, z, k: int, hw: int):
    """The range image and the per-cluster sums of :func:`delis.context.context_features`
    (``context_sums``): img (hw,) float32, the range of the point written last to each cell (inf:
    none), lab_img (hw,) int64 its cluster (-2: none); per cluster (k,) cnt, sx, sy float64 (its
    points, x and y sums) and zmin float32 (its lowest z; inf: no point)."""
    img = np.full(hw, np.inf, np.float32)
    img[cell] = ri
    lab_img = np.full(hw, -2, np.int64)
    lab_img[cell] = lab
    sel = lab >= 0
    lc = lab[sel]
    cnt = np.bincount(lc, minlength=k).astype(np.float64)
    sx = np.bincount(lc, weights=x[sel].astype(np.float64), minlength=k)
    sy = np.bincount(lc, weights=y[sel].astype(np.float64), minlength=k)
    zmin = np.full(k, np.inf, np.float32)
    np.minimum.at(zmin, lc, z[sel])
    return img, lab_img, cnt, sx, sy, zmin


def context_rings(lab, ri, col, row, ccent, img, lab_img, w: int, window: int, margin: float):
    """Per cluster (k,) of :func:`delis.context.context_features` (``context_rings``): n_rings
    int64 (its image rows), n_occ float64 (the occluded ones), cmin, cmax int64 (the columns its
    rings span relative to its centroid's column ``ccent``; w and -w for none)."""
    k, h = len(ccent), len(img) // w
    sel = lab >= 0
    lc, rc, cc, rwc = lab[sel], ri[sel], col[sel], row[sel]
    relc = (cc - ccent[lc] + w // 2) % w - w // 2
    key = lc * h + rwc
    kmin = np.full(k * h, w, np.int64)
    kmax = np.full(k * h, -w, np.int64)
    kr = np.full(k * h, np.inf, np.float32)
    np.minimum.at(kmin, key, relc)
    np.maximum.at(kmax, key, relc)
    np.minimum.at(kr, key, rc)
    rings = np.flatnonzero(kr < np.inf)
    ring_cl, ring_row = rings // h, rings % h
    lim = kr[rings] - np.float32(margin)
    occ = np.zeros(len(rings), bool)
    for side, ends in ((-1, kmin[rings]), (1, kmax[rings])):
        base = ccent[ring_cl] + ends
        for dr in (-1, 0, 1):
            rr = ring_row + dr
            okr = (rr >= 0) & (rr < h)
            rr = np.clip(rr, 0, h - 1) * w
            for d in range(1, window + 1):
                c2 = rr + (base + side * d) % w
                occ |= okr & (img[c2] < lim) & (lab_img[c2] != ring_cl)
    n_rings = np.bincount(ring_cl, minlength=k)
    n_occ = np.bincount(ring_cl, weights=occ, minlength=k)
    cmin = np.full(k, w, np.int64)
    cmax = np.full(k, -w, np.int64)
    np.minimum.at(cmin, ring_cl, kmin[rings])
    np.maximum.at(cmax, ring_cl, kmax[rings])
    return n_rings, n_occ.astype(np.float64), cmin, cmax


# --- angles ------------------------------------------------------------------------------------

def azimuth_bins(x, y, n: int) -> np.ndarray:
    """The bins are defined by numpy's float32 formula (delis/angles.py); the kernel decides a bin
    in double unless the point lies at a bin edge, where it hands the point to this formula."""
    from ..angles import azimuth_bins_numpy

    return azimuth_bins_numpy(x, y, n)


def elevation_rows(z, rb, low_deg: float, step_deg: float, h: int) -> np.ndarray:
    """As :func:`azimuth_bins`, for the rows of the context's range image."""
    from ..angles import elevation_rows_numpy

    return elevation_rows_numpy(z, rb, low_deg, step_deg, h)


# --- the numpy PointNet's element-wise steps ---------------------------------------------------

def bias_relu(x: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(m, w) float32 -> ``np.maximum(x + b, 0)`` (``bias_relu``, which writes it into x)."""
    return np.maximum(x + b, 0)


def max_pool(x: np.ndarray, groups: int) -> np.ndarray:
    """(groups * n, w) float32 -> (groups, w): the max over each group's n rows (``max_pool``)."""
    return x.reshape(groups, -1, x.shape[1]).max(1)


def shape_moments(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(k, p, 3) float64 -> (d, cov): the points minus their cluster's mean, and the sums of
    d_i * d_j over the points, one term at a time in the points' order (``shape_moments``; what
    numpy's r.mean(1) and np.einsum("kni,knj->kij", d, d) do)."""
    s = np.zeros((len(r), 1, 3))
    for i in range(r.shape[1]):
        s += r[:, i:i + 1]
    d = r - s / r.shape[1]
    cov = np.zeros((len(r), 3, 3))
    for i in range(r.shape[1]):
        cov += d[:, i, :, None] * d[:, i, None, :]
    return d, cov


def adaptive_cells(xyz: np.ndarray, radius: float, z_radius: float, reach_range: float, max_scale: float,
                   inv_side: float, offset: float, dim: int, edges=(), inv_sides=None) -> dict:
    """What :func:`delis.segment.adaptive.adaptive_labels` hands its union-finds (``adaptive_cells``):
    the scaled points q, reaches s and t = range / reach_range in band-then-cell order, and per cell
    its points' range, key, largest reach and the bound on the reach of a point that can join it;
    with the sort (``keys``, ``order``, ``lohi``) of :func:`cell_sort`, in the grid of each point's
    band (the number of ``edges`` at or below its s; band b's inverse side ``inv_sides[b]``, else
    ``inv_side`` for one band), and the first cell of every band (``band_cells``)."""
    q = xyz[:, :3] * (1.0 / np.array([radius, radius, z_radius]))
    rho = np.sqrt(xyz[:, 0] * xyz[:, 0] + xyz[:, 1] * xyz[:, 1])
    t = rho * (1.0 / reach_range)
    s = np.clip(t, 1.0, max_scale)
    inv = np.array([inv_side] if inv_sides is None else inv_sides, dtype=np.float64)
    band = np.searchsorted(np.asarray(edges, dtype=np.float64), s, side="right")
    cells = (q * inv[band][:, None] + offset).astype(np.int64)
    key = (cells[:, 0] * dim + cells[:, 1]) * dim + cells[:, 2]
    order = np.lexsort((key, band))  # stable
    keys, bands = key[order], band[order]
    starts = np.flatnonzero(np.r_[True, (keys[1:] != keys[:-1]) | (bands[1:] != bands[:-1])])
    far = np.maximum.reduceat(rho[order], starts) + max_scale * radius
    return {"q": q[order], "s": s[order], "t": t[order], "keys": keys, "order": order,
            "lohi": np.r_[cells.min(0), cells.max(0)], "starts": starts, "ends": np.append(starts[1:], len(xyz)),
            "ukeys": keys[starts], "cscale": np.maximum.reduceat(s[order], starts),
            "bound": np.clip(far / reach_range, 1.0, max_scale),
            "band_cells": np.searchsorted(bands[starts], np.arange(len(inv) + 1))}
