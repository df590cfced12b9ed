"""The radius-neighbour graph: any two points closer than r share a cluster (DELIS's definition).

The clusters are the connected components of the graph whose edges join points closer than r.
Two backends give the same partition:

- ``grid`` (default): points are bucketed into cubic cells of side r, so every neighbour of a
  point lies in its own or one of the 26 adjacent cells; a union-find walks each cell against
  itself and its 13 "forward" neighbours, and skips the distance test when both points already
  share a root. That skip is what makes it fast: dense surfaces (a car at 8 m has a point every
  few centimetres) merge after a few tests instead of enumerating every pair. Compiled with numba.
- ``kdtree``: scipy ``cKDTree.query_pairs`` + ``csgraph.connected_components``; it lists every
  pair, which is exact and simple, and the reference the tests hold ``grid`` to.
"""

from __future__ import annotations

import numpy as np


def radius_labels(xyz: np.ndarray, r: float, backend: str = "grid") -> np.ndarray:
    """(N, 3) float64 -> (N,) int64 component id per point (0..C-1), edges where distance < r."""
    if r <= 0:
        raise ValueError("radius must be positive")
    if backend == "kdtree":
        return kdtree_components(xyz, r)
    if backend != "grid":
        raise ValueError(f"unknown radius backend {backend!r} (expected grid or kdtree)")
    n = len(xyz)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    cells = np.floor((xyz - xyz.min(0)) / r).astype(np.int64)
    dims = cells.max(0) + 3  # margin so neighbour keys never wrap
    cells += 1
    key = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    order = np.argsort(key, kind="stable")
    skey = key[order]
    ukeys, starts = np.unique(skey, return_index=True)
    ends = np.append(starts[1:], n)
    pts = xyz[order]
    offs = _forward_offsets(dims)
    roots = _grid_union_find(pts, ukeys, starts, ends, offs, r * r)
    _, comp = np.unique(roots, return_inverse=True)
    out = np.empty(n, dtype=np.int64)
    out[order] = comp
    return out


def kdtree_components(xyz: np.ndarray, r: float) -> np.ndarray:
    """Reference: every pair closer than r from a KD-tree, then connected components."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(xyz)
    # query_pairs takes pairs with distance <= r; r shrunk by one ulp keeps "closer than r"
    pairs = cKDTree(xyz).query_pairs(np.nextafter(r, 0), output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(g, directed=False)
    return labels.astype(np.int64)


def _forward_offsets(dims: np.ndarray) -> np.ndarray:
    """Key offsets of the 13 neighbour cells that come "after" a cell (the other 13 see it)."""
    offs = []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                o = (dx * dims[1] + dy) * dims[2] + dz
                if o > 0:
                    offs.append(o)
    return np.array(offs, dtype=np.int64)


def _load_kernel():
    import numba

    @numba.njit(cache=True)
    def find(parent, i):
        root = i
        while parent[root] != root:
            root = parent[root]
        while parent[i] != root:  # path compression
            nxt = parent[i]
            parent[i] = root
            i = nxt
        return root

    @numba.njit(cache=True)
    def link(parent, pts, s0, e0, s1, e1, same, r2):
        # union every pair (i in [s0, e0), j in [s1, e1)) closer than r; j > i within one cell
        for i in range(s0, e0):
            ri = find(parent, i)
            for j in range(i + 1 if same else s1, e1):
                rj = find(parent, j)
                if ri == rj:
                    continue
                d = ((pts[i, 0] - pts[j, 0]) ** 2 + (pts[i, 1] - pts[j, 1]) ** 2
                     + (pts[i, 2] - pts[j, 2]) ** 2)
                if d < r2:
                    if ri < rj:
                        parent[rj] = ri
                    else:
                        parent[ri] = rj
                        ri = rj

    @numba.njit(cache=True)
    def cell_root(parent, s0, e0):
        # the root shared by every point of a cell, or -1 when they differ
        r = find(parent, s0)
        for i in range(s0 + 1, e0):
            if find(parent, i) != r:
                return -1
        return r

    @numba.njit(cache=True)
    def union_find(pts, ukeys, starts, ends, offs, r2):
        n = pts.shape[0]
        parent = np.arange(n)
        m = ukeys.shape[0]
        for c in range(m):
            link(parent, pts, starts[c], ends[c], starts[c], ends[c], True, r2)
        for c in range(m):
            s0, e0 = starts[c], ends[c]
            for o in offs:
                k = ukeys[c] + o
                c2 = np.searchsorted(ukeys, k)
                if c2 >= m or ukeys[c2] != k:
                    continue
                s1, e1 = starts[c2], ends[c2]
                # two cells already in one component need no test at all
                ra = cell_root(parent, s0, e0)
                if ra >= 0 and ra == cell_root(parent, s1, e1):
                    continue
                link(parent, pts, s0, e0, s1, e1, False, r2)
        for i in range(n):
            parent[i] = find(parent, i)
        return parent

    return union_find


_KERNEL = None


def _grid_union_find(pts, ukeys, starts, ends, offs, r2):
    global _KERNEL
    if _KERNEL is None:
        _KERNEL = _load_kernel()
    return _KERNEL(pts, ukeys, starts, ends, offs, r2)
