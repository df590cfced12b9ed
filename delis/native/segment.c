/* Segmentation kernels of delis._native: the radius-graph union-find (fixed reach, and a reach
 * per point for the adaptive segmenter) and the adaptive segmenter's splinter absorption
 * (delis/segment/radius_graph.py, delis/segment/adaptive.py). */
#include "glue.h"

#include <string.h>

static int radix_sort(uint64_t *key, int64_t *order, Py_ssize_t n, uint64_t *tmp, int64_t *itmp);

/* union_find(pts, ukeys, starts, ends, offs, r2, parent)
 * pts (n, 3) float64 sorted by cell; ukeys (m,) sorted cell keys; starts, ends (m,) point ranges;
 * offs (g, 3) int64 rows (key offset of column, dz_min, dz_max); parent (n,) int64 output: the
 * root point of every point. Each cell is a clique (its diagonal is shorter than r); two cells
 * merge on the first pair closer than r, and are not searched when they already share a root. */
PyObject *py_union_find(PyObject *self, PyObject *args) {
    PyObject *o_pts, *o_keys, *o_starts, *o_ends, *o_offs, *o_parent;
    double r2;
    Py_buffer *bp, *bk, *bs, *be, *bo, *bpar;
    args_t A = {"union_find", 0};
    if (!PyArg_ParseTuple(args, "OOOOOdO", &o_pts, &o_keys, &o_starts, &o_ends, &o_offs, &r2, &o_parent))
        return NULL;
    if (!(bp = arg(&A, o_pts, F64, 0, "pts")) || !(bk = arg(&A, o_keys, I64, 0, "ukeys")) ||
        !(bs = arg(&A, o_starts, I64, 0, "starts")) || !(be = arg(&A, o_ends, I64, 0, "ends")) ||
        !(bo = arg(&A, o_offs, I64, 0, "offs")) || !(bpar = arg(&A, o_parent, I64, 1, "parent")))
        goto fail;
    {
        const double *pts = (const double *)bp->buf;
        const int64_t *ukeys = (const int64_t *)bk->buf;
        const int64_t *starts = (const int64_t *)bs->buf;
        const int64_t *ends = (const int64_t *)be->buf;
        const int64_t *offs = (const int64_t *)bo->buf;
        int64_t *parent = (int64_t *)bpar->buf;
        Py_ssize_t n = bpar->len / 8, m = bk->len / 8, ncol = bo->len / 24;
        if (bp->len != n * 24 || bs->len != m * 8 || be->len != m * 8) {
            PyErr_SetString(PyExc_ValueError, "union_find: array sizes do not agree");
            goto fail;
        }
        int64_t *cursor = (int64_t *)calloc(ncol > 0 ? ncol : 1, sizeof(int64_t));
        if (!cursor) { PyErr_NoMemory(); goto fail; }
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t c = 0; c < m; c++)
            for (int64_t i = starts[c]; i < ends[c]; i++) parent[i] = starts[c];
        for (Py_ssize_t c = 0; c < m; c++) {
            int64_t s0 = starts[c], e0 = ends[c];
            for (Py_ssize_t g = 0; g < ncol; g++) {
                int64_t lo = ukeys[c] + offs[3 * g] + offs[3 * g + 1];
                int64_t hi = ukeys[c] + offs[3 * g] + offs[3 * g + 2];
                int64_t c2 = cursor[g];
                while (c2 < m && ukeys[c2] < lo) c2++;
                cursor[g] = c2; /* cell keys grow with c: every cursor only moves on */
                for (; c2 < m && ukeys[c2] <= hi; c2++) {
                    int64_t ra = find(parent, s0), rb = find(parent, starts[c2]);
                    if (ra == rb) continue;
                    int hit = 0;
                    for (int64_t i = s0; i < e0 && !hit; i++) {
                        const double *a = pts + 3 * i;
                        for (int64_t j = starts[c2]; j < ends[c2]; j++) {
                            const double *b = pts + 3 * j;
                            double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
                            if (dx * dx + dy * dy + dz * dz < r2) { hit = 1; break; }
                        }
                    }
                    if (hit) {
                        if (ra < rb) parent[rb] = ra; else parent[ra] = rb;
                    }
                }
            }
        }
        for (Py_ssize_t i = 0; i < n; i++) parent[i] = find(parent, i);
        Py_END_ALLOW_THREADS
        free(cursor);
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}

/* The squared gap between two boxes (lo x y z, hi x y z), and between a point and a box. */
static inline double gap1(double alo, double ahi, double blo, double bhi) {
    return blo > ahi ? blo - ahi : (alo > bhi ? alo - bhi : 0.0);
}

static inline double box_gap2(const double *a, const double *b) {
    double gx = gap1(a[0], a[3], b[0], b[3]), gy = gap1(a[1], a[4], b[1], b[4]), gz = gap1(a[2], a[5], b[2], b[5]);
    return gx * gx + gy * gy + gz * gz;
}

static inline double point_gap2(const double *p, const double *b) {
    double gx = gap1(p[0], p[0], b[0], b[3]), gy = gap1(p[1], p[1], b[1], b[4]), gz = gap1(p[2], p[2], b[2], b[5]);
    return gx * gx + gy * gy + gz * gz;
}

/* The first index at or after `from` whose key is at least `key` (keys increasing; m if none):
 * a step, then galloping (1, 2, 4, ...), then bisection of the last gap. */
static inline int64_t seek(const int64_t *keys, int64_t m, int64_t from, int64_t key) {
    if (from >= m || keys[from] >= key) return from;
    int64_t lo = from, step = 1; /* keys[lo] < key */
    while (lo + step < m && keys[lo + step] < key) { lo += step; step <<= 1; }
    int64_t hi = lo + step < m ? lo + step : m; /* keys[hi] >= key, or hi == m */
    while (hi - lo > 1) {
        int64_t mid = lo + (hi - lo) / 2;
        if (keys[mid] < key) lo = mid; else hi = mid;
    }
    return hi;
}

/* The (dx, dy) of a neighbour column's key offset (dx * dim + dy) * dim, |dx|, |dy| far below dim / 2. */
static inline void column_dxdy(int64_t off, int64_t dim, int64_t *dx, int64_t *dy) {
    int64_t o = off / dim;
    *dx = o >= 0 ? (o + dim / 2) / dim : -((dim / 2 - o) / dim);
    *dy = o - *dx * dim;
}

/* union_find_scaled(pts, scale, cscale, bound, ukeys, starts, ends, offs, colmin, mind2, dim, parent[, groups])
 * The radius graph with a reach per point: points i, j join when |p_i - p_j|^2 < max(s_i, s_j)^2.
 * pts (n, 3) float64 sorted by cell, in units where the smallest reach is 1 (cells of side
 * just under 1/sqrt(3) are cliques); scale (n,) the reach s_i >= 1 of every point; cscale (m,)
 * the largest reach in each cell; bound (m,) an upper bound on the reach of any point that can
 * join a point of the cell; ukeys, starts, ends as for union_find; offs (g, 3) int64 rows (key
 * offset of column, dz_min, dz_max) of the forward neighbours ("after" the cell in key order),
 * sorted by colmin (g,), the smallest squared horizontal distance to the column; mind2 (g, w)
 * float64 the smallest squared distance to the cell at (column g, dz), dz = -(w-1)/2 ..
 * (w-1)/2; dim: the keys are (cx * dim + cy) * dim + cz, so a key / dim is the cell's xy-column.
 * Each cell searches the columns within its bound (near the sensor, where the reach is small and
 * the cells are many, the radius graph's few columns); a cell pair out of reach of both cells, or
 * already sharing a root, is not searched. groups (n,) int64 >= 0, optional: joins known beforehand,
 * every two points of one group joined first (a strip across a band edge, whose points the bands'
 * union-finds joined in part). */
PyObject *py_union_find_scaled(PyObject *self, PyObject *args) {
    PyObject *o_pts, *o_sc, *o_csc, *o_bd, *o_keys, *o_starts, *o_ends, *o_offs, *o_cm, *o_md, *o_parent;
    Py_buffer *bp, *bsc, *bcs, *bbd, *bk, *bs, *be, *bo, *bcm, *bm, *bpar;
    args_t A = {"union_find_scaled", 0};
    long long dim;
    PyObject *o_grp = Py_None;
    Py_buffer *bg = NULL;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOLO|O", &o_pts, &o_sc, &o_csc, &o_bd, &o_keys, &o_starts, &o_ends, &o_offs,
                          &o_cm, &o_md, &dim, &o_parent, &o_grp))
        return NULL;
    if (!(bp = arg(&A, o_pts, F64, 0, "pts")) || !(bsc = arg(&A, o_sc, F64, 0, "scale")) ||
        !(bcs = arg(&A, o_csc, F64, 0, "cscale")) || !(bbd = arg(&A, o_bd, F64, 0, "bound")) ||
        !(bk = arg(&A, o_keys, I64, 0, "ukeys")) ||
        !(bs = arg(&A, o_starts, I64, 0, "starts")) || !(be = arg(&A, o_ends, I64, 0, "ends")) ||
        !(bo = arg(&A, o_offs, I64, 0, "offs")) || !(bcm = arg(&A, o_cm, F64, 0, "colmin")) ||
        !(bm = arg(&A, o_md, F64, 0, "mind2")) || !(bpar = arg(&A, o_parent, I64, 1, "parent")) ||
        (o_grp != Py_None && !(bg = arg(&A, o_grp, I64, 0, "groups"))))
        goto fail;
    {
        const double *pts = (const double *)bp->buf;
        const double *sc = (const double *)bsc->buf;
        const double *csc = (const double *)bcs->buf;
        const double *bound = (const double *)bbd->buf;
        const int64_t *ukeys = (const int64_t *)bk->buf;
        const int64_t *starts = (const int64_t *)bs->buf;
        const int64_t *ends = (const int64_t *)be->buf;
        const int64_t *offs = (const int64_t *)bo->buf;
        const double *colmin = (const double *)bcm->buf;
        const double *mind2 = (const double *)bm->buf;
        int64_t *parent = (int64_t *)bpar->buf;
        Py_ssize_t n = bpar->len / 8, m = bk->len / 8, ncol = bo->len / 24;
        Py_ssize_t w = ncol > 0 ? bm->len / 8 / ncol : 0, half = (w - 1) / 2;
        if (bp->len != n * 24 || bsc->len != n * 8 || bcs->len != m * 8 || bbd->len != m * 8 ||
            bs->len != m * 8 ||
            be->len != m * 8 || bcm->len != ncol * 8 ||
            (ncol > 0 && (bm->len != ncol * w * 8 || w % 2 != 1)) || (bg && bg->len != n * 8)) {
            PyErr_SetString(PyExc_ValueError, "union_find_scaled: array sizes do not agree");
            goto fail;
        }
        for (Py_ssize_t c = 0; c < m; c++)
            if (ukeys[c] < 0 || (c > 0 && ukeys[c] <= ukeys[c - 1]) || dim <= 0) {
                PyErr_SetString(PyExc_ValueError, "union_find_scaled: cell keys must be positive and increasing");
                goto fail;
            }
        for (Py_ssize_t g = 0; g < ncol; g++)
            if (offs[3 * g + 1] < -half || offs[3 * g + 2] > half || (g > 0 && colmin[g] < colmin[g - 1])) {
                PyErr_SetString(PyExc_ValueError, "union_find_scaled: offsets outside the table or unsorted");
                goto fail;
            }
        /* groups: the joins known beforehand (a strip's points that a band's union-find already
         * joined): a hash of group -> its first point */
        const int64_t *grp = bg ? (const int64_t *)bg->buf : NULL;
        size_t hs = 16;
        int hbits = 4;
        while (grp && hs < 2 * (size_t)n) { hs <<= 1; hbits++; }
        for (Py_ssize_t i = 0; grp && i < n; i++)
            if (grp[i] < 0) {
                PyErr_SetString(PyExc_ValueError, "union_find_scaled: a group is negative");
                goto fail;
            }
        int64_t *hk = grp ? (int64_t *)malloc(sizeof(int64_t) * hs) : NULL;
        int64_t *hv = grp ? (int64_t *)malloc(sizeof(int64_t) * hs) : NULL;
        if (grp && (!hk || !hv)) { free(hk); free(hv); PyErr_NoMemory(); goto fail; }
        int64_t *cursor = (int64_t *)calloc(ncol > 0 ? ncol : 1, sizeof(int64_t));
        int64_t *col_at = (int64_t *)malloc(sizeof(int64_t) * (size_t)(ncol > 0 ? ncol : 1));
        double *box = (double *)malloc(sizeof(double) * 6 * (size_t)(m > 0 ? m : 1)); /* per cell: lo, hi */
        uint8_t *occ = NULL;
        if (!cursor || !col_at || !box) {
            free(cursor); free(col_at); free(box); free(hk); free(hv);
            PyErr_NoMemory();
            goto fail;
        }
        /* Which xy-columns hold a cell: one bit each over the scan's xy extent and the reach around
         * it, so that an empty neighbour column costs a bit test, not a cursor's walk. Column g's
         * key offset is (dx * dim + dy) * dim with |dx|, |dy| far below dim / 2. */
        int64_t reach_xy = 0;
        for (Py_ssize_t g = 0; g < ncol; g++) {
            int64_t dx, dy;
            column_dxdy(offs[3 * g], dim, &dx, &dy);
            if (llabs(dx) > reach_xy) reach_xy = llabs(dx);
            if (llabs(dy) > reach_xy) reach_xy = llabs(dy);
        }
        int64_t xmin = 0, xmax = 0, ymin = 0, ymax = 0;
        for (Py_ssize_t c = 0; c < m; c++) {
            int64_t x = ukeys[c] / dim / dim, y = (ukeys[c] / dim) % dim;
            if (c == 0 || x < xmin) xmin = x;
            if (c == 0 || x > xmax) xmax = x;
            if (c == 0 || y < ymin) ymin = y;
            if (c == 0 || y > ymax) ymax = y;
        }
        xmin -= reach_xy; ymin -= reach_xy; xmax += reach_xy; ymax += reach_xy;
        int64_t ny = ymax - ymin + 1, cells = (xmax - xmin + 1) * ny;
        if (cells <= ((int64_t)1 << 28)) { /* 32 MB at most (a scan of 160 x 160 m takes 100 kB); else no bitmap */
            occ = (uint8_t *)calloc((size_t)(cells / 8 + 1), 1);
            if (!occ) { free(cursor); free(col_at); free(box); free(hk); free(hv); PyErr_NoMemory(); goto fail; }
            for (Py_ssize_t c = 0; c < m; c++) {
                int64_t at = (ukeys[c] / dim / dim - xmin) * ny + (ukeys[c] / dim) % dim - ymin;
                occ[at >> 3] |= (uint8_t)(1u << (at & 7));
            }
        }
        for (Py_ssize_t g = 0; g < ncol; g++) { /* column g's place in the bitmap, relative to a cell's */
            int64_t dx, dy;
            column_dxdy(offs[3 * g], dim, &dx, &dy);
            col_at[g] = dx * ny + dy;
        }
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t c = 0; c < m; c++) {
            double *bx = box + 6 * c;
            for (int d = 0; d < 3; d++) bx[d] = bx[3 + d] = pts[3 * starts[c] + d];
            for (int64_t i = starts[c]; i < ends[c]; i++) {
                parent[i] = starts[c];
                for (int d = 0; d < 3; d++) {
                    double v = pts[3 * i + d];
                    if (v < bx[d]) bx[d] = v;
                    if (v > bx[3 + d]) bx[3 + d] = v;
                }
            }
        }
        if (grp) {
            for (size_t h = 0; h < hs; h++) hk[h] = -1;
            for (Py_ssize_t i = 0; i < n; i++) {
                int64_t gi = grp[i];
                size_t h = (size_t)(((uint64_t)gi * 0x9E3779B97F4A7C15ull) >> (64 - hbits)); /* Fibonacci hashing */
                while (hk[h] != -1 && hk[h] != gi) h = (h + 1) & (hs - 1);
                if (hk[h] == -1) { hk[h] = gi; hv[h] = i; continue; }
                int64_t ra = find(parent, hv[h]), rb = find(parent, i);
                if (ra < rb) parent[rb] = ra; else if (rb < ra) parent[ra] = rb;
            }
        }
        /* The cells come in xy-columns (runs of one key / dim, by z): every cell of a run has the same
         * neighbour columns, so each neighbour column is looked up once a run, and skipped for the
         * whole run where it holds no cell within reach of the run's z span. */
        for (Py_ssize_t c = 0; c < m;) {
            int64_t run_id = ukeys[c] / dim;
            Py_ssize_t cend = c + 1;
            double run_bound2 = bound[c] * bound[c];
            while (cend < m && ukeys[cend] / dim == run_id) {
                double b2 = bound[cend] * bound[cend];
                if (b2 > run_bound2) run_bound2 = b2;
                cend++;
            }
            int64_t run_at = (run_id / dim - xmin) * ny + run_id % dim - ymin;
            int64_t run_root = -1;
            int run_stale = 1; /* a join in the run since run_root was found */
            for (Py_ssize_t g = 0; g < ncol && colmin[g] < run_bound2; g++) {
                int64_t off = offs[3 * g], dz_lo = offs[3 * g + 1], dz_hi = offs[3 * g + 2];
                int64_t at = run_at + col_at[g];
                if (occ && !(occ[at >> 3] & (1u << (at & 7)))) continue; /* empty: its cursor catches up later */
                /* the runs come in key order: every cursor only moves on, and after the empty
                 * columns it skipped it may lag far behind: gallop, then bisect */
                int64_t c2 = seek(ukeys, m, cursor[g], ukeys[c] + off + dz_lo);
                cursor[g] = c2;
                if (c2 >= m || ukeys[c2] > ukeys[cend - 1] + off + dz_hi) continue;
                /* a run that is one component already, beside a column whose cells within its z
                 * span are all in it too: nothing to join there (near the sensor, most root tests
                 * found the pair joined) */
                if (run_stale) { /* the run's one root, or -1: its cells are not one component yet */
                    run_root = find(parent, starts[c]);
                    for (Py_ssize_t cc = c + 1; cc < cend && run_root >= 0; cc++)
                        if (find(parent, starts[cc]) != run_root) run_root = -1;
                    run_stale = 0;
                }
                if (run_root >= 0) {
                    int same = 1;
                    for (int64_t q = c2; same && q < m && ukeys[q] <= ukeys[cend - 1] + off + dz_hi; q++)
                        same = find(parent, starts[q]) == run_root;
                    if (same) continue;
                }
                int64_t first = c2; /* the first candidate of the current cell: moves on up the run */
                for (Py_ssize_t cc = c; cc < cend; cc++) {
                    if (!(colmin[g] < bound[cc] * bound[cc])) continue;
                    int64_t base = ukeys[cc] + off;
                    int64_t lo = base + dz_lo, hi = base + dz_hi;
                    while (first < m && ukeys[first] < lo) first++;
                    if (first >= m || ukeys[first] > hi) continue;
                    int64_t s0 = starts[cc], e0 = ends[cc];
                    int64_t ra = find(parent, s0);
                    for (int64_t q = first; q < m && ukeys[q] <= hi; q++) {
                        double reach = csc[cc] > csc[q] ? csc[cc] : csc[q];
                        if (mind2[g * w + (ukeys[q] - base) + half] >= reach * reach) continue;
                        int64_t rb = find(parent, starts[q]);
                        if (ra == rb) continue;
                        /* The points' own boxes: no pair closer than the boxes' gap (exact in
                         * floating point too: rounding is monotone, and the sums go in the same
                         * order), so a gap beyond the reach skips the cell pair, and a point whose
                         * gap to the other box is beyond its reach skips its row of tests. */
                        const double *b2 = box + 6 * q;
                        if (box_gap2(box + 6 * cc, b2) >= reach * reach) continue;
                        int hit = 0;
                        for (int64_t i = s0; i < e0 && !hit; i++) {
                            const double *a = pts + 3 * i;
                            double si = sc[i];
                            double ri = si > csc[q] ? si : csc[q];
                            if (point_gap2(a, b2) >= ri * ri) continue;
                            for (int64_t j = starts[q]; j < ends[q]; j++) {
                                const double *b = pts + 3 * j;
                                double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
                                double sj = si > sc[j] ? si : sc[j];
                                if (dx * dx + dy * dy + dz * dz < sj * sj) { hit = 1; break; }
                            }
                        }
                        if (hit) {
                            run_stale = 1;
                            if (ra < rb) parent[rb] = ra; else { parent[ra] = rb; ra = rb; }
                        }
                    }
                }
            }
            c = cend;
        }
        for (Py_ssize_t i = 0; i < n; i++) parent[i] = find(parent, i);
        Py_END_ALLOW_THREADS
        free(cursor);
        free(col_at);
        free(box);
        free(hk);
        free(hv);
        free(occ);
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}

/* component_labels(parent, pa, pb, q, order, inv_side, offset, dim, out) -> the number of components
 * The components of the adaptive graph from its pieces (delis/segment/adaptive.py): parent (n,)
 * int64 a union-find forest over the sorted points, every parent at or before its point (each band's
 * union-find, which roots a set at its smallest point; it is changed), pa, pb
 * (k,) int64 pairs of sorted points that join too (found in the strips across the bands' edges);
 * q (n, 3) float64 the sorted scaled points and order (n,) int64 the input point of each. out (n,)
 * int64 gets every input point's component, the components numbered by the smallest key, among
 * their points, of a cell of the finest grid (inv_side, offset, dim as cell_sort): the order in
 * which a union-find over that one grid, which roots a component at its first point in key order,
 * numbers them. (That grid's cells are cliques, so no two components share a cell.) */
PyObject *py_component_labels(PyObject *self, PyObject *args) {
    PyObject *o_par, *o_pa, *o_pb, *o_q, *o_ord, *o_out;
    double inv_side, offset;
    long long dim;
    Py_buffer *bpar, *bpa, *bpb, *bq, *bo, *bout;
    args_t A = {"component_labels", 0};
    Py_ssize_t result = -1;
    if (!PyArg_ParseTuple(args, "OOOOOddLO", &o_par, &o_pa, &o_pb, &o_q, &o_ord, &inv_side, &offset, &dim, &o_out))
        return NULL;
    if (!(bpar = arg(&A, o_par, I64, 1, "parent")) || !(bpa = arg(&A, o_pa, I64, 0, "pa")) ||
        !(bpb = arg(&A, o_pb, I64, 0, "pb")) || !(bq = arg(&A, o_q, F64, 0, "q")) ||
        !(bo = arg(&A, o_ord, I64, 0, "order")) || !(bout = arg(&A, o_out, I64, 1, "out")))
        goto fail;
    {
        int64_t *parent = (int64_t *)bpar->buf, *out = (int64_t *)bout->buf;
        const int64_t *pa = (const int64_t *)bpa->buf, *pb = (const int64_t *)bpb->buf;
        const int64_t *order = (const int64_t *)bo->buf;
        const double *q = (const double *)bq->buf;
        Py_ssize_t n = bpar->len / 8, k = bpa->len / 8;
        int ok = bpb->len == k * 8 && bq->len == n * 24 && bo->len == n * 8 && bout->len == n * 8 && dim > 0;
        /* a parent never after its point (the union-finds root a set at its smallest point): no
         * cycle, so every find ends */
        for (Py_ssize_t i = 0; ok && i < n; i++)
            if (parent[i] < 0 || parent[i] > i || order[i] < 0 || order[i] >= n) ok = 0;
        for (Py_ssize_t i = 0; ok && i < k; i++)
            if (pa[i] < 0 || pa[i] >= n || pb[i] < 0 || pb[i] >= n) ok = 0;
        if (!ok) {
            PyErr_SetString(PyExc_ValueError, "component_labels: array sizes do not agree, an index is out of "
                                              "range, or a parent comes after its point");
            goto fail;
        }
        size_t nn = (size_t)(n > 0 ? n : 1);
        uint64_t *best = (uint64_t *)malloc(sizeof(uint64_t) * nn), *rk = (uint64_t *)malloc(sizeof(uint64_t) * nn);
        uint64_t *tmp = (uint64_t *)malloc(sizeof(uint64_t) * nn);
        int64_t *ri = (int64_t *)malloc(sizeof(int64_t) * nn), *itmp = (int64_t *)malloc(sizeof(int64_t) * nn);
        if (!best || !rk || !tmp || !ri || !itmp) {
            free(best); free(rk); free(tmp); free(ri); free(itmp);
            PyErr_NoMemory();
            goto fail;
        }
        int bad = 0, no_memory = 0;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < k; i++) {
            int64_t ra = find(parent, pa[i]), rb = find(parent, pb[i]);
            if (ra < rb) parent[rb] = ra; else if (rb < ra) parent[ra] = rb;
        }
        for (Py_ssize_t i = 0; i < n; i++) best[i] = UINT64_MAX;
        for (Py_ssize_t i = 0; i < n; i++) {
            int64_t c[3];
            for (int d = 0; d < 3; d++) {
                double v = q[3 * i + d] * inv_side + offset;
                if (!(v >= 0.0 && v < (double)dim)) { bad = 1; v = 0.0; }
                c[d] = (int64_t)v;
            }
            uint64_t key = (uint64_t)((c[0] * dim + c[1]) * dim + c[2]);
            int64_t r = find(parent, i);
            parent[i] = r;
            if (key < best[r]) best[r] = key;
        }
        Py_ssize_t nc = 0;
        uint64_t kmin = UINT64_MAX;
        for (Py_ssize_t i = 0; i < n; i++)
            if (parent[i] == i) {
                rk[nc] = best[i];
                ri[nc++] = i;
                if (best[i] < kmin) kmin = best[i];
            }
        for (Py_ssize_t c = 0; c < nc; c++) rk[c] -= kmin;
        no_memory = radix_sort(rk, ri, nc, tmp, itmp) < 0;
        int64_t *id = (int64_t *)best; /* free again: a root's component number */
        for (Py_ssize_t c = 0; c < nc; c++) id[ri[c]] = c;
        for (Py_ssize_t i = 0; i < n; i++) out[order[i]] = id[parent[i]];
        result = nc;
        Py_END_ALLOW_THREADS
        free(best); free(rk); free(tmp); free(ri); free(itmp);
        if (no_memory) { PyErr_NoMemory(); goto fail; }
        if (bad) {
            PyErr_SetString(PyExc_ValueError, "component_labels: a point's cell lies outside the grid");
            goto fail;
        }
    }
    release_args(&A);
    return PyLong_FromSsize_t(result);
fail:
    release_args(&A);
    return NULL;
}

/* absorb_fragments(xyz, labels, ncl, radius, z_radius, reach_range, max_scale, small, reach, out)
 * -> number of clusters after the joins.
 * xyz (n, 3) float64; labels (n,) int64 cluster ids 0..ncl-1; out (n,) int64. A cluster of fewer
 * than `small` points links to the cluster of the nearest point of another cluster, in the metric
 * of the adaptive graph (x / radius, y / radius, z / z_radius), that lies closer than
 * reach * max(s_i, s_j) (s = clip(BEV range / reach_range, 1, max_scale)); nearest over all the
 * cluster's points; ties go to the smaller point index. The clusters joined by the links are
 * numbered by their smallest old id, in order. Candidates come from a BEV grid (a counting sort
 * of all points) searched as far as the largest reach a point pair can have there. */
PyObject *py_absorb(PyObject *self, PyObject *args) {
    PyObject *o_xyz, *o_lab, *o_out;
    Py_ssize_t ncl, small;
    double radius, z_radius, reach_range, max_scale, reach;
    Py_buffer *bx, *bl, *bo;
    args_t A = {"absorb_fragments", 0};
    if (!PyArg_ParseTuple(args, "OOnddddndO", &o_xyz, &o_lab, &ncl, &radius, &z_radius, &reach_range, &max_scale,
                          &small, &reach, &o_out))
        return NULL;
    if (!(bx = arg(&A, o_xyz, F64, 0, "xyz")) || !(bl = arg(&A, o_lab, I64, 0, "labels")) ||
        !(bo = arg(&A, o_out, I64, 1, "out")))
        goto fail;
    if (!(radius > 0) || !(z_radius > 0) || !(reach_range > 0) || !(max_scale >= 1) || !(reach > 0) || ncl < 0) {
        PyErr_SetString(PyExc_ValueError, "absorb_fragments: bad parameters");
        goto fail;
    }
    {
        const double *xyz = (const double *)bx->buf;
        const int64_t *lab = (const int64_t *)bl->buf;
        int64_t *out = (int64_t *)bo->buf;
        Py_ssize_t n = bl->len / 8;
        if (bx->len != n * 24 || bo->len != n * 8) {
            PyErr_SetString(PyExc_ValueError, "absorb_fragments: array sizes do not agree");
            goto fail;
        }
        for (Py_ssize_t i = 0; i < n; i++)
            if (lab[i] < 0 || lab[i] >= ncl) {
                PyErr_SetString(PyExc_ValueError, "absorb_fragments: a label is outside 0..ncl-1");
                goto fail;
            }
        Py_ssize_t result = ncl;
        int64_t *counts = (int64_t *)calloc((size_t)(ncl > 0 ? ncl : 1), sizeof(int64_t));
        if (!counts) { PyErr_NoMemory(); goto fail; }
        for (Py_ssize_t i = 0; i < n; i++) counts[lab[i]]++;
        Py_ssize_t n_small = 0; /* clusters with points, fewer than small */
        for (Py_ssize_t c = 0; c < ncl; c++) n_small += counts[c] > 0 && counts[c] < small;
        if (n == 0 || n_small == 0 || ncl < 2) {
            for (Py_ssize_t i = 0; i < n; i++) out[i] = lab[i];
            free(counts);
            goto done;
        }
        double x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
        for (Py_ssize_t i = 0; i < n; i++) {
            double x = xyz[3 * i], y = xyz[3 * i + 1];
            if (x < x0) x0 = x;
            if (x > x1) x1 = x;
            if (y < y0) y0 = y;
            if (y > y1) y1 = y;
        }
        /* cells half the smallest reach wide; wider where the scene is so large that the grid
         * would outgrow the points */
        double h = 0.5 * reach * radius;
        Py_ssize_t limit = 4 * n > 4096 ? 4 * n : 4096, nx, ny;
        for (;;) {
            double fx = floor((x1 - x0) / h) + 1, fy = floor((y1 - y0) / h) + 1;
            if (fx * fy <= (double)limit) { nx = (Py_ssize_t)fx; ny = (Py_ssize_t)fy; break; }
            h *= 2;
        }
        /* a counting sort by cell (group_slots): cell c's points are order[cstart[c] .. cstart[c + 1]) */
        int64_t *cstart = (int64_t *)malloc(sizeof(int64_t) * (size_t)(nx * ny + 2));
        int64_t *cell = (int64_t *)malloc(sizeof(int64_t) * (size_t)n);
        int64_t *order = (int64_t *)malloc(sizeof(int64_t) * (size_t)n);
        int64_t *slot = (int64_t *)malloc(sizeof(int64_t) * (size_t)n); /* each point's place in order */
        double *q = (double *)malloc(sizeof(double) * 4 * (size_t)n); /* scaled x y z, s */
        int64_t *best_j = (int64_t *)malloc(sizeof(int64_t) * (size_t)ncl);
        double *best_d = (double *)malloc(sizeof(double) * (size_t)ncl);
        int64_t *parent = (int64_t *)malloc(sizeof(int64_t) * (size_t)ncl);
        if (!cstart || !cell || !order || !slot || !q || !best_j || !best_d || !parent) {
            free(counts); free(cstart); free(cell); free(order); free(slot); free(q); free(best_j); free(best_d);
            free(parent);
            PyErr_NoMemory();
            goto fail;
        }
        Py_BEGIN_ALLOW_THREADS
        double ir = 1.0 / radius, iz = 1.0 / z_radius, far = reach * max_scale;
        for (Py_ssize_t i = 0; i < n; i++) {
            const double *p = xyz + 3 * i;
            Py_ssize_t cx = (Py_ssize_t)((p[0] - x0) / h), cy = (Py_ssize_t)((p[1] - y0) / h);
            if (cx >= nx) cx = nx - 1;
            if (cy >= ny) cy = ny - 1;
            cell[i] = cx * ny + cy;
            double s = sqrt(p[0] * p[0] + p[1] * p[1]) / reach_range;
            q[4 * i] = p[0] * ir; q[4 * i + 1] = p[1] * ir; q[4 * i + 2] = p[2] * iz;
            q[4 * i + 3] = s < 1.0 ? 1.0 : (s > max_scale ? max_scale : s);
        }
        group_slots(cell, n, nx * ny, cstart, slot);
        for (Py_ssize_t i = 0; i < n; i++) order[slot[i]] = i;
        for (Py_ssize_t c = 0; c < ncl; c++) { best_j[c] = -1; best_d[c] = INFINITY; }
        for (Py_ssize_t i = 0; i < n; i++) {
            int64_t li = lab[i];
            if (counts[li] >= small) continue;
            const double *qi = q + 4 * i;
            /* a partner lies less than far * radius metres away (BEV), so its s is at most b */
            double b = (sqrt(xyz[3 * i] * xyz[3 * i] + xyz[3 * i + 1] * xyz[3 * i + 1]) + far * radius) / reach_range;
            b = b < 1.0 ? 1.0 : (b > max_scale ? max_scale : b);
            double rmax = reach * b * radius; /* metres, BEV */
            Py_ssize_t k = (Py_ssize_t)ceil(rmax / h);
            Py_ssize_t cx = cell[i] / ny, cy = cell[i] % ny;
            Py_ssize_t ax = cx - k < 0 ? 0 : cx - k, bx2 = cx + k >= nx ? nx - 1 : cx + k;
            Py_ssize_t ay = cy - k < 0 ? 0 : cy - k, by2 = cy + k >= ny ? ny - 1 : cy + k;
            double bd = best_d[li], pd = INFINITY; /* pd: this point's best */
            int64_t pj = -1;
            for (Py_ssize_t gx = ax; gx <= bx2; gx++) {
                /* the smallest BEV gap to column gx, in cells */
                Py_ssize_t ddx = gx < cx ? cx - gx - 1 : (gx > cx ? gx - cx - 1 : 0);
                for (Py_ssize_t gy = ay; gy <= by2; gy++) {
                    Py_ssize_t ddy = gy < cy ? cy - gy - 1 : (gy > cy ? gy - cy - 1 : 0);
                    if ((double)(ddx * ddx + ddy * ddy) * h * h >= rmax * rmax) continue;
                    Py_ssize_t g = gx * ny + gy;
                    for (int64_t t = cstart[g]; t < cstart[g + 1]; t++) {
                        int64_t j = order[t];
                        if (lab[j] == li) continue;
                        const double *qj = q + 4 * j;
                        double dx = qi[0] - qj[0], dy = qi[1] - qj[1], dz = qi[2] - qj[2];
                        double d2 = dx * dx + dy * dy + dz * dz;
                        double s = qi[3] > qj[3] ? qi[3] : qj[3];
                        if (d2 >= reach * reach * s * s) continue;
                        if (d2 < pd || (d2 == pd && j < pj)) { pd = d2; pj = j; }
                    }
                }
            }
            if (pj >= 0 && pd < bd) { best_d[li] = pd; best_j[li] = pj; } /* ties: the earlier point */
        }
        for (Py_ssize_t c = 0; c < ncl; c++) parent[c] = c;
        for (Py_ssize_t c = 0; c < ncl; c++) {
            if (best_j[c] < 0) continue;
            int64_t ra = find(parent, c), rb = find(parent, lab[best_j[c]]);
            if (ra < rb) parent[rb] = ra; else if (rb < ra) parent[ra] = rb;
        }
        /* the root of every group is its smallest id; number the groups in that order */
        Py_ssize_t next = 0;
        for (Py_ssize_t c = 0; c < ncl; c++) {
            int64_t r = find(parent, c);
            best_j[c] = r == c ? next++ : best_j[r];
        }
        for (Py_ssize_t i = 0; i < n; i++) out[i] = best_j[lab[i]];
        result = next;
        Py_END_ALLOW_THREADS
        free(counts); free(cstart); free(cell); free(order); free(slot); free(q); free(best_j); free(best_d);
        free(parent);
    done:
        release_args(&A);
        return PyLong_FromSsize_t(result);
    }
fail:
    release_args(&A);
    return NULL;
}

/* A stable LSD radix sort of order (n,) by key (n,) (both permuted in place; tmp and itmp (n,)
 * scratch): as few passes of at most 13 bits as the largest key needs. -1 when out of memory. */
static int radix_sort(uint64_t *key, int64_t *order, Py_ssize_t n, uint64_t *tmp, int64_t *itmp) {
    enum { MAXBITS = 13 };
    uint64_t top = 0;
    for (Py_ssize_t i = 0; i < n; i++)
        if (key[i] > top) top = key[i];
    int bits = 0;
    while (bits < 64 && (top >> bits) != 0) bits++;
    int passes = (bits + MAXBITS - 1) / MAXBITS, width = passes ? (bits + passes - 1) / passes : 0;
    if (!passes) return 0;
    size_t *cnt = (size_t *)malloc(sizeof(size_t) << MAXBITS);
    if (!cnt) return -1;
    uint64_t *src = key, *dst = tmp, mask = ((uint64_t)1 << width) - 1;
    int64_t *isrc = order, *idst = itmp;
    for (int p = 0; p < passes; p++) {
        int shift = p * width;
        memset(cnt, 0, sizeof(size_t) << width);
        for (Py_ssize_t i = 0; i < n; i++) cnt[(src[i] >> shift) & mask]++;
        size_t s = 0;
        for (uint64_t b = 0; b <= mask; b++) { size_t c = cnt[b]; cnt[b] = s; s += c; }
        for (Py_ssize_t i = 0; i < n; i++) {
            size_t at = cnt[(src[i] >> shift) & mask]++;
            dst[at] = src[i];
            idst[at] = isrc[i];
        }
        uint64_t *t = src; src = dst; dst = t;
        int64_t *it = isrc; isrc = idst; idst = it;
    }
    if (isrc != order) { /* an odd number of passes: the result is in the scratch */
        memcpy(order, isrc, sizeof(int64_t) * (size_t)n);
        memcpy(key, src, sizeof(uint64_t) * (size_t)n);
    }
    free(cnt);
    return 0;
}

/* The work of cell_sort on plain buffers (no Python calls: it may run without the GIL): fills
 * keys, order and lohi; sets *too_far where a cell is beyond int64 (lohi is then all -1). -1 when
 * out of memory, else 0. With band (n,) (else NULL: every point in band 0), point i's cell is
 * taken in its band's grid, of inv_sides[band[i]], and the points are sorted by band, then by key. */
static int cell_sort_core(const double *q, Py_ssize_t n, const uint8_t *band, const double *inv_sides, double offset,
                          int64_t dim, int64_t *keys, int64_t *order, int64_t *lohi, int *too_far_out) {
    size_t nn = (size_t)(n > 0 ? n : 1);
    uint64_t *ck = (uint64_t *)malloc(sizeof(uint64_t) * nn);
    uint64_t *ck2 = (uint64_t *)malloc(sizeof(uint64_t) * nn);
    int64_t *idx2 = (int64_t *)malloc(sizeof(int64_t) * nn);
    if (!ck || !ck2 || !idx2) { free(ck); free(ck2); free(idx2); return -1; }
    int too_far = 0, no_memory = 0;
    int64_t lo[3] = {INT64_MAX, INT64_MAX, INT64_MAX}, hi[3] = {INT64_MIN, INT64_MIN, INT64_MIN};
    for (Py_ssize_t i = 0; i < n; i++) {
        int64_t c[3];
        double inv_side = inv_sides[band ? band[i] : 0];
        for (int d = 0; d < 3; d++) {
            double v = q[3 * i + d] * inv_side + offset;
            if (!(v >= 0.0 && v < 9.0e18)) { too_far = 1; v = 0.0; } /* NaN, or beyond int64 */
            c[d] = (int64_t)v;
            if (c[d] < lo[d]) lo[d] = c[d];
            if (c[d] > hi[d]) hi[d] = c[d];
        }
        keys[i] = (c[0] * dim + c[1]) * dim + c[2];
    }
    for (int d = 0; d < 3; d++) { lohi[d] = n ? lo[d] : 0; lohi[3 + d] = n ? hi[d] : 0; }
    /* the keys relative to the smallest cell (they order as the keys do), after the band's */
    uint64_t nx = n ? (uint64_t)(hi[0] - lo[0]) + 1 : 1, ny = n ? (uint64_t)(hi[1] - lo[1]) + 1 : 1;
    uint64_t nz = n ? (uint64_t)(hi[2] - lo[2]) + 1 : 1, span = nx * ny * nz;
    for (Py_ssize_t i = 0; i < n; i++) {
        int64_t c[3];
        double inv_side = inv_sides[band ? band[i] : 0];
        for (int d = 0; d < 3; d++) c[d] = (int64_t)(too_far ? 0.0 : q[3 * i + d] * inv_side + offset);
        ck[i] = ((uint64_t)(c[0] - lo[0]) * ny + (uint64_t)(c[1] - lo[1])) * nz + (uint64_t)(c[2] - lo[2]);
        if (band && !too_far) ck[i] += (uint64_t)band[i] * span;
        order[i] = i;
    }
    no_memory = radix_sort(ck, order, n, ck2, idx2) < 0;
    /* the keys in sorted order (ck2 is free again) */
    int64_t *sk = (int64_t *)ck2;
    for (Py_ssize_t i = 0; i < n; i++) sk[i] = keys[order[i]];
    memcpy(keys, sk, sizeof(int64_t) * (size_t)n);
    free(ck); free(ck2); free(idx2);
    if (too_far)
        for (int d = 0; d < 6; d++) lohi[d] = -1;
    *too_far_out = too_far;
    return no_memory ? -1 : 0;
}

/* cell_sort(q, inv_side, offset, dim, keys, order, lohi)
 * The cells of the adaptive graph's grid (delis/segment/adaptive.py) and the points in cell
 * order: q (n, 3) float64; a point's cell is c_d = (int64)(q_d * inv_side + offset) per axis
 * (offset keeps them positive, so that the cast is the floor), its key (c_x * dim + c_y) * dim
 * + c_z. Writes order (n,) int64 the points sorted by key, stably (numpy's argsort(kind="stable")),
 * keys (n,) int64 the sorted keys, and lohi (6,) int64 the smallest and largest cell per axis
 * (x, y, z lows, then highs; all -1 where a coordinate is NaN or its cell beyond int64, and the
 * rest is then not to be used). The sort is a stable radix sort on the keys relative to the
 * smallest cell, which order as the keys do. */
PyObject *py_cell_sort(PyObject *self, PyObject *args) {
    PyObject *o_q, *o_keys, *o_order, *o_lohi;
    double inv_side, offset;
    long long dim;
    args_t A = {"cell_sort", 0};
    Py_buffer *bq, *bk, *bo, *bl;
    if (!PyArg_ParseTuple(args, "OddLOOO", &o_q, &inv_side, &offset, &dim, &o_keys, &o_order, &o_lohi)) return NULL;
    if (!(bq = arg(&A, o_q, F64, 0, "q")) || !(bk = arg(&A, o_keys, I64, 1, "keys")) ||
        !(bo = arg(&A, o_order, I64, 1, "order")) || !(bl = arg(&A, o_lohi, I64, 1, "lohi")))
        goto fail;
    {
        Py_ssize_t n = bk->len / 8;
        if (bq->len != n * 24 || bo->len != n * 8 || bl->len != 6 * 8 || dim <= 0) {
            PyErr_SetString(PyExc_ValueError, "cell_sort: array sizes do not agree");
            goto fail;
        }
        int too_far = 0, status;
        Py_BEGIN_ALLOW_THREADS
        status = cell_sort_core((const double *)bq->buf, n, NULL, &inv_side, offset, dim, (int64_t *)bk->buf,
                                (int64_t *)bo->buf, (int64_t *)bl->buf, &too_far);
        Py_END_ALLOW_THREADS
        if (status < 0) { PyErr_NoMemory(); goto fail; }
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}

/* numpy's np.clip(v, lo, hi) of a number (not NaN), lo <= hi: the lower bound, then the upper. */
static inline double np_clip(double v, double lo, double hi) {
    v = v < lo ? lo : v;
    return v > hi ? hi : v;
}

/* adaptive_cells(xyz, scale, rinv, max_scale, add, reach_range, edges, inv_sides, offset, dim,
 *                q, s, t, keys, order, lohi, starts, ends, ukeys, cscale, bound, band_cells) -> m
 * What delis/segment/adaptive.py's adaptive_labels computes before its union-find, in one call,
 * with numpy's arithmetic: for xyz (n, 3) float64, q = xyz * scale (3,) per axis, rho =
 * sqrt(x * x + y * y), t = rho * rinv, s = clip(t, 1, max_scale); a point's band is the number of
 * edges (ascending, (nb - 1,) float64) at or below its s, and its cell is taken in the grid of its
 * band, of inv_sides[band] ((nb,) float64), as cell_sort does; the points sorted by band, then by
 * key (stably: keys, order, lohi as cell_sort's, lohi over every band). Then, in that order, q
 * (n, 3), s (n,) and t (n,) of the sorted points, and per cell (the first m rows of starts, ends,
 * ukeys, cscale, bound, all (n,)): its points' range, key, largest s, and bound = clip((largest
 * rho + add) / reach_range, 1, max_scale); band_cells (nb + 1,) the first cell of every band, and
 * m. m = the number of cells (-1 with lohi all -1 where a cell is beyond int64: the rest is then
 * not written). */
PyObject *py_adaptive_cells(PyObject *self, PyObject *args) {
    PyObject *o[16];
    double rinv, max_scale, add, reach_range, offset;
    long long dim;
    args_t A = {"adaptive_cells", 0};
    Py_buffer *b[16];
    if (!PyArg_ParseTuple(args, "OOddddOOdLOOOOOOOOOOOO", &o[0], &o[1], &rinv, &max_scale, &add, &reach_range, &o[2],
                          &o[3], &offset, &dim, &o[4], &o[5], &o[6], &o[7], &o[8], &o[9], &o[10], &o[11], &o[12],
                          &o[13], &o[14], &o[15]))
        return NULL;
    static const int type[16] = {F64, F64, F64, F64, F64, F64, F64, I64, I64, I64, I64, I64, I64, F64, F64, I64};
    static const char *name[16] = {"xyz", "scale", "edges", "inv_sides", "q", "s", "t", "keys", "order", "lohi",
                                   "starts", "ends", "ukeys", "cscale", "bound", "band_cells"};
    for (int k = 0; k < 16; k++)
        if (!(b[k] = arg(&A, o[k], type[k], k >= 4, name[k]))) goto fail;
    {
        Py_ssize_t n = b[0]->len / 24, ne = b[2]->len / 8, nb = ne + 1;
        int ok = b[0]->len == n * 24 && b[1]->len == 24 && b[3]->len == nb * 8 && b[4]->len == n * 24 &&
                 b[9]->len == 48 && b[15]->len == (nb + 1) * 8 && dim > 0 && nb <= 64;
        for (int k = 5; k < 15; k++)
            if (k != 9 && b[k]->len != n * 8) ok = 0;
        const double *edges = (const double *)b[2]->buf, *inv_sides = (const double *)b[3]->buf;
        for (Py_ssize_t e = 1; ok && e < ne; e++)
            if (!(edges[e] > edges[e - 1])) ok = 0;
        if (!ok) {
            PyErr_SetString(PyExc_ValueError, "adaptive_cells: array sizes do not agree, or the edges do not ascend");
            goto fail;
        }
        const double *xyz = (const double *)b[0]->buf, *sc = (const double *)b[1]->buf;
        double *qs = (double *)b[4]->buf, *ss = (double *)b[5]->buf, *ts = (double *)b[6]->buf;
        double *cscale = (double *)b[13]->buf, *bound = (double *)b[14]->buf;
        int64_t *keys = (int64_t *)b[7]->buf, *order = (int64_t *)b[8]->buf, *lohi = (int64_t *)b[9]->buf;
        int64_t *starts = (int64_t *)b[10]->buf, *ends = (int64_t *)b[11]->buf, *ukeys = (int64_t *)b[12]->buf;
        int64_t *band_cells = (int64_t *)b[15]->buf;
        size_t nn = (size_t)(n > 0 ? n : 1);
        double *q = (double *)malloc(sizeof(double) * 3 * nn), *rho = (double *)malloc(sizeof(double) * nn);
        double *s = (double *)malloc(sizeof(double) * nn);
        uint8_t *band = ne ? (uint8_t *)malloc(nn) : NULL;
        if (!q || !rho || !s || (ne && !band)) { free(q); free(rho); free(s); free(band); PyErr_NoMemory(); goto fail; }
        int too_far = 0, status;
        Py_ssize_t m = 0;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < n; i++) {
            const double *p = xyz + 3 * i;
            q[3 * i] = p[0] * sc[0];
            q[3 * i + 1] = p[1] * sc[1];
            q[3 * i + 2] = p[2] * sc[2];
            rho[i] = sqrt(p[0] * p[0] + p[1] * p[1]);
            s[i] = np_clip(rho[i] * rinv, 1.0, max_scale);
            if (ne) {
                uint8_t k = 0;
                while (k < ne && edges[k] <= s[i]) k++;
                band[i] = k;
            }
        }
        status = cell_sort_core(q, n, band, inv_sides, offset, dim, keys, order, lohi, &too_far);
        if (status == 0 && !too_far) {
            /* in cell order: the points, and per cell its first point, key, largest s and (in
             * bound, for now) largest rho; a cell ends where the key or the band changes */
            Py_ssize_t bnow = 0;
            band_cells[0] = 0;
            for (Py_ssize_t i = 0; i < n; i++) {
                int64_t j = order[i];
                if (i + 16 < n) { /* the gather is random: ask for the rows ahead */
                    int64_t f = order[i + 16];
                    PREFETCH(q + 3 * f);
                    PREFETCH(s + f);
                    PREFETCH(rho + f);
                    if (band) PREFETCH(band + f);
                }
                qs[3 * i] = q[3 * j];
                qs[3 * i + 1] = q[3 * j + 1];
                qs[3 * i + 2] = q[3 * j + 2];
                ss[i] = s[j];
                ts[i] = rho[j] * rinv;
                Py_ssize_t bj = band ? band[j] : 0;
                while (bnow < bj) band_cells[++bnow] = m;
                if (i == 0 || keys[i] != keys[i - 1] || (band && band[j] != band[order[i - 1]])) {
                    starts[m] = i;
                    ukeys[m] = keys[i];
                    cscale[m] = s[j];
                    bound[m] = rho[j];
                    m++;
                } else {
                    if (s[j] > cscale[m - 1]) cscale[m - 1] = s[j];
                    if (rho[j] > bound[m - 1]) bound[m - 1] = rho[j];
                }
            }
            while (bnow < nb) band_cells[++bnow] = m;
            for (Py_ssize_t c = 0; c < m; c++) {
                ends[c] = c + 1 < m ? starts[c + 1] : n;
                bound[c] = np_clip((bound[c] + add) / reach_range, 1.0, max_scale);
            }
        }
        Py_END_ALLOW_THREADS
        free(q); free(rho); free(s); free(band);
        if (status < 0) { PyErr_NoMemory(); goto fail; }
        release_args(&A);
        return PyLong_FromSsize_t(too_far ? -1 : m);
    }
fail:
    release_args(&A);
    return NULL;
}
