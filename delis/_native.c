/* Compiled kernels of delis: the radius-graph union-find (fixed reach, and a reach per point for
 * the adaptive segmenter), the adaptive segmenter's splinter absorption, the sector ground's
 * per-bin sums and heights, the min-area box fit, the L-shape heading search's criterion and the
 * shape classifier's trees.
 *
 * A plain CPython extension (no numpy headers): arrays come in through the buffer protocol,
 * C-contiguous, with the dtypes the Python wrappers in delis/segment/radius_graph.py and
 * delis/geometry.py guarantee (float64, int64). Importing it costs nothing measurable, which
 * matters when shell loops start `delis` once per scan.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

typedef struct {
    Py_buffer view;
    int held;
} buf_t;

static int get_buf(PyObject *obj, buf_t *b, Py_ssize_t itemsize, int writable, const char *name) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    b->held = 0;
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0) return -1;
    b->held = 1;
    if (b->view.itemsize != itemsize) {
        PyErr_Format(PyExc_TypeError, "%s: expected items of %zd bytes, got %zd", name, itemsize,
                     b->view.itemsize);
        return -1;
    }
    return 0;
}

static void release(buf_t *b) {
    if (b->held) PyBuffer_Release(&b->view);
    b->held = 0;
}

static inline int64_t find(int64_t *parent, int64_t i) {
    int64_t root = i;
    while (parent[root] != root) root = parent[root];
    while (parent[i] != root) { /* path compression */
        int64_t nxt = parent[i];
        parent[i] = root;
        i = nxt;
    }
    return root;
}

/* union_find(pts, ukeys, starts, ends, offs, r2, parent)
 * pts (n, 3) float64 sorted by cell; ukeys (m,) sorted cell keys; starts, ends (m,) point ranges;
 * offs (g, 3) int64 rows (key offset of column, dz_min, dz_max); parent (n,) int64 output: the
 * root point of every point. Each cell is a clique (its diagonal is shorter than r); two cells
 * merge on the first pair closer than r, and are not searched when they already share a root. */
static PyObject *py_union_find(PyObject *self, PyObject *args) {
    PyObject *o_pts, *o_keys, *o_starts, *o_ends, *o_offs, *o_parent;
    double r2;
    buf_t bp, bk, bs, be, bo, bpar;
    bp.held = bk.held = bs.held = be.held = bo.held = bpar.held = 0;
    if (!PyArg_ParseTuple(args, "OOOOOdO", &o_pts, &o_keys, &o_starts, &o_ends, &o_offs, &r2, &o_parent))
        return NULL;
    if (get_buf(o_pts, &bp, 8, 0, "pts") || get_buf(o_keys, &bk, 8, 0, "ukeys") ||
        get_buf(o_starts, &bs, 8, 0, "starts") || get_buf(o_ends, &be, 8, 0, "ends") ||
        get_buf(o_offs, &bo, 8, 0, "offs") || get_buf(o_parent, &bpar, 8, 1, "parent"))
        goto fail;
    {
        const double *pts = (const double *)bp.view.buf;
        const int64_t *ukeys = (const int64_t *)bk.view.buf;
        const int64_t *starts = (const int64_t *)bs.view.buf;
        const int64_t *ends = (const int64_t *)be.view.buf;
        const int64_t *offs = (const int64_t *)bo.view.buf;
        int64_t *parent = (int64_t *)bpar.view.buf;
        Py_ssize_t n = bpar.view.len / 8, m = bk.view.len / 8, ncol = bo.view.len / 24;
        if (bp.view.len != n * 24 || bs.view.len != m * 8 || be.view.len != m * 8) {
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
    release(&bp); release(&bk); release(&bs); release(&be); release(&bo); release(&bpar);
    Py_RETURN_NONE;
fail:
    release(&bp); release(&bk); release(&bs); release(&be); release(&bo); release(&bpar);
    return NULL;
}

/* union_find_scaled(pts, scale, cscale, bound, ukeys, starts, ends, offs, colmin, mind2, parent)
 * The radius graph with a reach per point: points i, j join when |p_i - p_j|^2 < max(s_i, s_j)^2.
 * pts (n, 3) float64 sorted by cell, in units where the smallest reach is 1 (cells of side
 * just under 1/sqrt(3) are cliques); scale (n,) the reach s_i >= 1 of every point; cscale (m,)
 * the largest reach in each cell; bound (m,) an upper bound on the reach of any point that can
 * join a point of the cell; ukeys, starts, ends as for union_find; offs (g, 3) int64 rows (key
 * offset of column, dz_min, dz_max) of the forward neighbours ("after" the cell in key order),
 * sorted by colmin (g,), the smallest squared horizontal distance to the column; mind2 (g, w)
 * float64 the smallest squared distance to the cell at (column g, dz), dz = -(w-1)/2 ..
 * (w-1)/2. Each cell searches the columns within its bound (near the sensor, where the reach is
 * small and the cells are many, the radius graph's few columns); a cell pair out of reach of
 * both cells, or already sharing a root, is not searched. */
static PyObject *py_union_find_scaled(PyObject *self, PyObject *args) {
    PyObject *o_pts, *o_sc, *o_csc, *o_bd, *o_keys, *o_starts, *o_ends, *o_offs, *o_cm, *o_md, *o_parent;
    buf_t bp, bsc, bcs, bbd, bk, bs, be, bo, bcm, bm, bpar;
    bp.held = bsc.held = bcs.held = bbd.held = bk.held = bs.held = be.held = bo.held = bcm.held = bm.held = 0;
    bpar.held = 0;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOO", &o_pts, &o_sc, &o_csc, &o_bd, &o_keys, &o_starts, &o_ends, &o_offs,
                          &o_cm, &o_md, &o_parent))
        return NULL;
    if (get_buf(o_pts, &bp, 8, 0, "pts") || get_buf(o_sc, &bsc, 8, 0, "scale") ||
        get_buf(o_csc, &bcs, 8, 0, "cscale") || get_buf(o_bd, &bbd, 8, 0, "bound") ||
        get_buf(o_keys, &bk, 8, 0, "ukeys") ||
        get_buf(o_starts, &bs, 8, 0, "starts") || get_buf(o_ends, &be, 8, 0, "ends") ||
        get_buf(o_offs, &bo, 8, 0, "offs") || get_buf(o_cm, &bcm, 8, 0, "colmin") ||
        get_buf(o_md, &bm, 8, 0, "mind2") || get_buf(o_parent, &bpar, 8, 1, "parent"))
        goto fail;
    {
        const double *pts = (const double *)bp.view.buf;
        const double *sc = (const double *)bsc.view.buf;
        const double *csc = (const double *)bcs.view.buf;
        const double *bound = (const double *)bbd.view.buf;
        const int64_t *ukeys = (const int64_t *)bk.view.buf;
        const int64_t *starts = (const int64_t *)bs.view.buf;
        const int64_t *ends = (const int64_t *)be.view.buf;
        const int64_t *offs = (const int64_t *)bo.view.buf;
        const double *colmin = (const double *)bcm.view.buf;
        const double *mind2 = (const double *)bm.view.buf;
        int64_t *parent = (int64_t *)bpar.view.buf;
        Py_ssize_t n = bpar.view.len / 8, m = bk.view.len / 8, ncol = bo.view.len / 24;
        Py_ssize_t w = ncol > 0 ? bm.view.len / 8 / ncol : 0, half = (w - 1) / 2;
        if (bp.view.len != n * 24 || bsc.view.len != n * 8 || bcs.view.len != m * 8 || bbd.view.len != m * 8 ||
            bs.view.len != m * 8 ||
            be.view.len != m * 8 || bcm.view.len != ncol * 8 ||
            (ncol > 0 && (bm.view.len != ncol * w * 8 || w % 2 != 1))) {
            PyErr_SetString(PyExc_ValueError, "union_find_scaled: array sizes do not agree");
            goto fail;
        }
        for (Py_ssize_t g = 0; g < ncol; g++)
            if (offs[3 * g + 1] < -half || offs[3 * g + 2] > half || (g > 0 && colmin[g] < colmin[g - 1])) {
                PyErr_SetString(PyExc_ValueError, "union_find_scaled: offsets outside the table or unsorted");
                goto fail;
            }
        int64_t *cursor = (int64_t *)calloc(ncol > 0 ? ncol : 1, sizeof(int64_t));
        if (!cursor) { PyErr_NoMemory(); goto fail; }
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t c = 0; c < m; c++)
            for (int64_t i = starts[c]; i < ends[c]; i++) parent[i] = starts[c];
        for (Py_ssize_t c = 0; c < m; c++) {
            int64_t s0 = starts[c], e0 = ends[c];
            double bound2 = bound[c] * bound[c];
            int64_t ra = find(parent, s0); /* kept up to date below: one find per cell, not per pair */
            for (Py_ssize_t g = 0; g < ncol && colmin[g] < bound2; g++) {
                int64_t base = ukeys[c] + offs[3 * g];
                int64_t lo = base + offs[3 * g + 1], hi = base + offs[3 * g + 2];
                int64_t c2 = cursor[g];
                while (c2 < m && ukeys[c2] < lo) c2++;
                cursor[g] = c2; /* lo grows with c: every cursor only moves on */
                for (; c2 < m && ukeys[c2] <= hi; c2++) {
                    double reach = csc[c] > csc[c2] ? csc[c] : csc[c2];
                    if (mind2[g * w + (ukeys[c2] - base) + half] >= reach * reach) continue;
                    int64_t rb = find(parent, starts[c2]);
                    if (ra == rb) continue;
                    int hit = 0;
                    for (int64_t i = s0; i < e0 && !hit; i++) {
                        const double *a = pts + 3 * i;
                        double si = sc[i];
                        for (int64_t j = starts[c2]; j < ends[c2]; j++) {
                            const double *b = pts + 3 * j;
                            double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
                            double s = si > sc[j] ? si : sc[j];
                            if (dx * dx + dy * dy + dz * dz < s * s) { hit = 1; break; }
                        }
                    }
                    if (hit) {
                        if (ra < rb) parent[rb] = ra; else { parent[ra] = rb; ra = rb; }
                    }
                }
            }
        }
        for (Py_ssize_t i = 0; i < n; i++) parent[i] = find(parent, i);
        Py_END_ALLOW_THREADS
        free(cursor);
    }
    release(&bp); release(&bsc); release(&bcs); release(&bbd); release(&bk); release(&bs); release(&be);
    release(&bo); release(&bcm); release(&bm); release(&bpar);
    Py_RETURN_NONE;
fail:
    release(&bp); release(&bsc); release(&bcs); release(&bbd); release(&bk); release(&bs); release(&be);
    release(&bo); release(&bcm); release(&bm); release(&bpar);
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
static PyObject *py_absorb(PyObject *self, PyObject *args) {
    PyObject *o_xyz, *o_lab, *o_out;
    Py_ssize_t ncl, small;
    double radius, z_radius, reach_range, max_scale, reach;
    buf_t bx, bl, bo;
    bx.held = bl.held = bo.held = 0;
    if (!PyArg_ParseTuple(args, "OOnddddndO", &o_xyz, &o_lab, &ncl, &radius, &z_radius, &reach_range, &max_scale,
                          &small, &reach, &o_out))
        return NULL;
    if (get_buf(o_xyz, &bx, 8, 0, "xyz") || get_buf(o_lab, &bl, 8, 0, "labels") || get_buf(o_out, &bo, 8, 1, "out"))
        goto fail;
    if (!(radius > 0) || !(z_radius > 0) || !(reach_range > 0) || !(max_scale >= 1) || !(reach > 0) || ncl < 0) {
        PyErr_SetString(PyExc_ValueError, "absorb_fragments: bad parameters");
        goto fail;
    }
    {
        const double *xyz = (const double *)bx.view.buf;
        const int64_t *lab = (const int64_t *)bl.view.buf;
        int64_t *out = (int64_t *)bo.view.buf;
        Py_ssize_t n = bl.view.len / 8;
        if (bx.view.len != n * 24 || bo.view.len != n * 8) {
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
        Py_ssize_t n_small = 0;
        for (Py_ssize_t i = 0; i < n; i++) n_small += counts[lab[i]] < small;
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
        int64_t *cstart = (int64_t *)calloc((size_t)(nx * ny + 1), sizeof(int64_t));
        int64_t *cell = (int64_t *)malloc(sizeof(int64_t) * (size_t)n);
        int64_t *order = (int64_t *)malloc(sizeof(int64_t) * (size_t)n);
        double *q = (double *)malloc(sizeof(double) * 4 * (size_t)n); /* scaled x y z, s */
        int64_t *best_j = (int64_t *)malloc(sizeof(int64_t) * (size_t)ncl);
        double *best_d = (double *)malloc(sizeof(double) * (size_t)ncl);
        int64_t *parent = (int64_t *)malloc(sizeof(int64_t) * (size_t)ncl);
        if (!cstart || !cell || !order || !q || !best_j || !best_d || !parent) {
            free(counts); free(cstart); free(cell); free(order); free(q); free(best_j); free(best_d); free(parent);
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
            cstart[cell[i] + 1]++;
            double s = sqrt(p[0] * p[0] + p[1] * p[1]) / reach_range;
            q[4 * i] = p[0] * ir; q[4 * i + 1] = p[1] * ir; q[4 * i + 2] = p[2] * iz;
            q[4 * i + 3] = s < 1.0 ? 1.0 : (s > max_scale ? max_scale : s);
        }
        for (Py_ssize_t c = 0; c < nx * ny; c++) cstart[c + 1] += cstart[c];
        for (Py_ssize_t i = 0; i < n; i++) order[cstart[cell[i]]++] = i; /* cstart[c] now ends cell c */
        for (Py_ssize_t c = nx * ny; c > 0; c--) cstart[c] = cstart[c - 1];
        cstart[0] = 0;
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
        free(counts); free(cstart); free(cell); free(order); free(q); free(best_j); free(best_d); free(parent);
    done:
        release(&bx); release(&bl); release(&bo);
        return PyLong_FromSsize_t(result);
    }
fail:
    release(&bx); release(&bl); release(&bo);
    return NULL;
}

/* ground_seed_sums(x, y, z, bins, nb, n_lowest, seed_band, sums)
 * x, y, z (n,) float32; bins (n,) int64 in 0..nb-1; sums (nb, 9) float64 output: per bin, over
 * its seeds (the points below the mean z of its n_lowest lowest points + seed_band), the count and
 * the sums of x, y, z, x*x, x*y, y*y, x*z, y*z (products in float32, sums in float64, in point
 * order), the least-squares plane's normal equations (see delis/ground.py). The arithmetic is
 * numpy's, step by step, so that the planes are the same to the last bit. */
static PyObject *py_ground_sums(PyObject *self, PyObject *args) {
    PyObject *o_x, *o_y, *o_z, *o_b, *o_s;
    Py_ssize_t nb, k;
    double band;
    buf_t bx, by, bz, bb, bs;
    bx.held = by.held = bz.held = bb.held = bs.held = 0;
    if (!PyArg_ParseTuple(args, "OOOOnndO", &o_x, &o_y, &o_z, &o_b, &nb, &k, &band, &o_s)) return NULL;
    if (get_buf(o_x, &bx, 4, 0, "x") || get_buf(o_y, &by, 4, 0, "y") || get_buf(o_z, &bz, 4, 0, "z") ||
        get_buf(o_b, &bb, 8, 0, "bins") || get_buf(o_s, &bs, 8, 1, "sums"))
        goto fail;
    {
        const float *x = (const float *)bx.view.buf, *y = (const float *)by.view.buf, *z = (const float *)bz.view.buf;
        const int64_t *b = (const int64_t *)bb.view.buf;
        double *sums = (double *)bs.view.buf;
        Py_ssize_t n = bz.view.len / 4;
        if (bx.view.len != n * 4 || by.view.len != n * 4 || bb.view.len != n * 8 || nb < 1 ||
            bs.view.len != nb * 72 || k < 1) {
            PyErr_SetString(PyExc_ValueError, "ground_seed_sums: array sizes do not agree");
            goto fail;
        }
        for (Py_ssize_t i = 0; i < n; i++)
            if (b[i] < 0 || b[i] >= nb) {
                PyErr_SetString(PyExc_ValueError, "ground_seed_sums: a bin is outside 0..nb-1");
                goto fail;
            }
        float *low = (float *)malloc(sizeof(float) * (size_t)nb * (size_t)k); /* each bin's k lowest, ascending */
        int64_t *cnt = (int64_t *)calloc((size_t)nb, sizeof(int64_t));
        double *lpr = (double *)malloc(sizeof(double) * (size_t)nb);
        if (!low || !cnt || !lpr) { free(low); free(cnt); free(lpr); PyErr_NoMemory(); goto fail; }
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < n; i++) {
            int64_t c = b[i];
            float v = z[i], *l = low + c * k;
            int64_t m = cnt[c] < k ? cnt[c] : k;
            cnt[c]++;
            if (m == k && !(v < l[k - 1])) continue;
            int64_t j = m == k ? k - 1 : m; /* insertion into the sorted run */
            while (j > 0 && l[j - 1] > v) { l[j] = l[j - 1]; j--; }
            l[j] = v;
        }
        for (Py_ssize_t c = 0; c < nb; c++) {
            int64_t m = cnt[c] < k ? cnt[c] : k;
            double s = 0.0;
            for (int64_t j = 0; j < m; j++) s += (double)low[c * k + j];
            lpr[c] = s / (double)(m > 1 ? m : 1);
        }
        for (Py_ssize_t q = 0; q < nb * 9; q++) sums[q] = 0.0;
        for (Py_ssize_t i = 0; i < n; i++) {
            int64_t c = b[i];
            if (!((double)z[i] < lpr[c] + band)) continue;
            float xi = x[i], yi = y[i], zi = z[i];
            float xx = xi * xi, xy = xi * yi, yy = yi * yi, xz = xi * zi, yz = yi * zi;
            double *o = sums + 9 * c;
            o[0] += 1.0; o[1] += (double)xi; o[2] += (double)yi; o[3] += (double)zi;
            o[4] += (double)xx; o[5] += (double)xy; o[6] += (double)yy; o[7] += (double)xz; o[8] += (double)yz;
        }
        Py_END_ALLOW_THREADS
        free(low); free(cnt); free(lpr);
    }
    release(&bx); release(&by); release(&bz); release(&bb); release(&bs);
    Py_RETURN_NONE;
fail:
    release(&bx); release(&by); release(&bz); release(&bb); release(&bs);
    return NULL;
}

/* ground_heights(x, y, z, bins, coef, use_plane, flat, distance, out)
 * out (n,) uint8: 1 where the point lies less than `distance` above its bin's ground: the plane
 * coef (nb, 3) float64 (z = a x + b y + c) where use_plane (nb,) uint8, else the flat height
 * flat (nb,) float64. numpy's arithmetic (float64, left to right). */
static PyObject *py_ground_heights(PyObject *self, PyObject *args) {
    PyObject *o_x, *o_y, *o_z, *o_b, *o_c, *o_u, *o_f, *o_out;
    double dist;
    buf_t bx, by, bz, bb, bc, bu, bf, bo;
    bx.held = by.held = bz.held = bb.held = bc.held = bu.held = bf.held = bo.held = 0;
    if (!PyArg_ParseTuple(args, "OOOOOOOdO", &o_x, &o_y, &o_z, &o_b, &o_c, &o_u, &o_f, &dist, &o_out)) return NULL;
    if (get_buf(o_x, &bx, 4, 0, "x") || get_buf(o_y, &by, 4, 0, "y") || get_buf(o_z, &bz, 4, 0, "z") ||
        get_buf(o_b, &bb, 8, 0, "bins") || get_buf(o_c, &bc, 8, 0, "coef") || get_buf(o_u, &bu, 1, 0, "use_plane") ||
        get_buf(o_f, &bf, 8, 0, "flat") || get_buf(o_out, &bo, 1, 1, "out"))
        goto fail;
    {
        const float *x = (const float *)bx.view.buf, *y = (const float *)by.view.buf, *z = (const float *)bz.view.buf;
        const int64_t *b = (const int64_t *)bb.view.buf;
        const double *coef = (const double *)bc.view.buf, *flat = (const double *)bf.view.buf;
        const uint8_t *use = (const uint8_t *)bu.view.buf;
        uint8_t *out = (uint8_t *)bo.view.buf;
        Py_ssize_t n = bz.view.len / 4, nb = bf.view.len / 8;
        if (bx.view.len != n * 4 || by.view.len != n * 4 || bb.view.len != n * 8 || bo.view.len != n ||
            bc.view.len != nb * 24 || bu.view.len != nb) {
            PyErr_SetString(PyExc_ValueError, "ground_heights: array sizes do not agree");
            goto fail;
        }
        for (Py_ssize_t i = 0; i < n; i++)
            if (b[i] < 0 || b[i] >= nb) {
                PyErr_SetString(PyExc_ValueError, "ground_heights: a bin is outside 0..nb-1");
                goto fail;
            }
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < n; i++) {
            int64_t c = b[i];
            double h;
            if (use[c]) {
                const double *cf = coef + 3 * c;
                volatile double ax = cf[0] * (double)x[i], by_ = cf[1] * (double)y[i]; /* no fused multiply-add */
                h = (double)z[i] - ((ax + by_) + cf[2]);
            } else {
                h = (double)z[i] - flat[c];
            }
            out[i] = h < dist;
        }
        Py_END_ALLOW_THREADS
    }
    release(&bx); release(&by); release(&bz); release(&bb); release(&bc); release(&bu); release(&bf); release(&bo);
    Py_RETURN_NONE;
fail:
    release(&bx); release(&by); release(&bz); release(&bb); release(&bc); release(&bu); release(&bf); release(&bo);
    return NULL;
}

static inline double cross(const double *o, const double *a, const double *b) {
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
}

/* fit_sorted(p, starts, k, out, hull): p (n, 3) sorted by cluster, then x, then y; starts (k+1,)
 * cluster ranges; out (k, 7): x y z l w h yaw, the smallest-area BEV rectangle (one side lies on a
 * hull edge) and the z extent, l >= w, yaw in [-pi/2, pi/2); hull: scratch of 2 (2n + 2) doubles. */
static void fit_sorted(const double *p, const int64_t *starts, Py_ssize_t k, double *out, double *hull) {
    for (Py_ssize_t c = 0; c < k; c++) {
        int64_t s = starts[c], e = starts[c + 1];
        double *o = out + 7 * c;
        for (int q = 0; q < 7; q++) o[q] = 0.0;
        if (e <= s) continue;
        double z0 = p[3 * s + 2], z1 = z0;
        for (int64_t i = s; i < e; i++) {
            double z = p[3 * i + 2];
            if (z < z0) z0 = z;
            if (z > z1) z1 = z;
        }
        /* Andrew's monotone chain */
        int64_t h = 0;
        for (int64_t i = s; i < e; i++) {
            while (h >= 2 && cross(hull + 2 * (h - 2), hull + 2 * (h - 1), p + 3 * i) <= 0) h--;
            hull[2 * h] = p[3 * i]; hull[2 * h + 1] = p[3 * i + 1]; h++;
        }
        int64_t lo = h + 1;
        for (int64_t i = e - 2; i >= s; i--) {
            while (h >= lo && cross(hull + 2 * (h - 2), hull + 2 * (h - 1), p + 3 * i) <= 0) h--;
            hull[2 * h] = p[3 * i]; hull[2 * h + 1] = p[3 * i + 1]; h++;
        }
        if (h > 1) h--; /* the last point repeats the first */
        double best = INFINITY, ba = 0, bu0 = 0, bu1 = 0, bv0 = 0, bv1 = 0;
        for (int64_t j = 0; j < h; j++) {
            double dx = hull[2 * ((j + 1) % h)] - hull[2 * j];
            double dy = hull[2 * ((j + 1) % h) + 1] - hull[2 * j + 1];
            if (dx == 0.0 && dy == 0.0 && h > 1) continue;
            double a = h > 1 ? atan2(dy, dx) : 0.0, ca = cos(a), sa = sin(a);
            double u0 = INFINITY, u1 = -INFINITY, v0 = INFINITY, v1 = -INFINITY;
            for (int64_t q = 0; q < h; q++) {
                double u = ca * hull[2 * q] + sa * hull[2 * q + 1];
                double v = -sa * hull[2 * q] + ca * hull[2 * q + 1];
                if (u < u0) u0 = u;
                if (u > u1) u1 = u;
                if (v < v0) v0 = v;
                if (v > v1) v1 = v;
            }
            double area = (u1 - u0) * (v1 - v0);
            /* ties (collinear clusters have zero area): take the longer rectangle */
            if (area < best - 1e-12 || (fabs(area - best) <= 1e-12 && (u1 - u0) > (bu1 - bu0))) {
                best = area; ba = a; bu0 = u0; bu1 = u1; bv0 = v0; bv1 = v1;
            }
        }
        double l = bu1 - bu0, w = bv1 - bv0, a = ba;
        double uc = 0.5 * (bu0 + bu1), vc = 0.5 * (bv0 + bv1), ca = cos(ba), sa = sin(ba);
        if (w > l) { double t = l; l = w; w = t; a += M_PI / 2; }
        o[0] = ca * uc - sa * vc;
        o[1] = sa * uc + ca * vc;
        o[2] = 0.5 * (z0 + z1);
        o[3] = l; o[4] = w; o[5] = z1 - z0;
        double y = fmod(a + M_PI / 2, M_PI);
        if (y < 0) y += M_PI;
        o[6] = y - M_PI / 2;
    }
}

/* A stable counting sort by group: slot (n,) gets each item's place (-1 for an item outside
 * 0..k-1), and start (k + 2,) the groups' ranges: group c's items take slots start[c] to
 * start[c + 1] - 1. */
static void group_slots(const int64_t *g, Py_ssize_t n, Py_ssize_t k, int64_t *start, int64_t *slot) {
    for (Py_ssize_t c = 0; c < k + 2; c++) start[c] = 0;
    for (Py_ssize_t i = 0; i < n; i++)
        if (g[i] >= 0 && g[i] < k) start[g[i] + 2]++;
    for (Py_ssize_t c = 0; c < k; c++) start[c + 2] += start[c + 1];
    for (Py_ssize_t i = 0; i < n; i++) slot[i] = (g[i] >= 0 && g[i] < k) ? start[g[i] + 1]++ : -1;
}

typedef struct { double x, y, z; int64_t i; } pt_t;

static int cmp_xy(const void *a, const void *b) {
    const pt_t *p = (const pt_t *)a, *q = (const pt_t *)b;
    if (p->x != q->x) return p->x < q->x ? -1 : 1;
    if (p->y != q->y) return p->y < q->y ? -1 : 1;
    return (p->i > q->i) - (p->i < q->i);
}

/* fit_boxes(p, labels, k, out)
 * p (n, 3) float64; labels (n,) int64, clusters 0..k-1 (others ignored); out (k, 7) float64: the
 * boxes of fit_sorted, with the sort by (cluster, x, y, index) done here: a counting sort
 * by cluster, then one small sort per cluster. */
static PyObject *py_fit_boxes_labels(PyObject *self, PyObject *args) {
    PyObject *o_p, *o_l, *o_out;
    Py_ssize_t k;
    buf_t bp, bl, bo;
    bp.held = bl.held = bo.held = 0;
    if (!PyArg_ParseTuple(args, "OOnO", &o_p, &o_l, &k, &o_out)) return NULL;
    if (get_buf(o_p, &bp, 8, 0, "p") || get_buf(o_l, &bl, 8, 0, "labels") || get_buf(o_out, &bo, 8, 1, "out"))
        goto fail;
    {
        const double *p = (const double *)bp.view.buf;
        const int64_t *lab = (const int64_t *)bl.view.buf;
        double *out = (double *)bo.view.buf;
        Py_ssize_t n = bl.view.len / 8;
        if (k < 0 || bp.view.len != n * 24 || bo.view.len != k * 56) {
            PyErr_SetString(PyExc_ValueError, "fit_boxes: array sizes do not agree");
            goto fail;
        }
        int64_t *starts = (int64_t *)malloc(sizeof(int64_t) * ((size_t)k + 2));
        int64_t *slot = (int64_t *)malloc(sizeof(int64_t) * (size_t)(n > 0 ? n : 1));
        pt_t *sp = (pt_t *)malloc(sizeof(pt_t) * (size_t)(n > 0 ? n : 1));
        double *sorted = (double *)malloc(sizeof(double) * 3 * (size_t)(n > 0 ? n : 1));
        double *hull = (double *)malloc(sizeof(double) * 2 * (size_t)(2 * n + 2));
        if (!starts || !slot || !sp || !sorted || !hull) {
            free(starts); free(slot); free(sp); free(sorted); free(hull);
            PyErr_NoMemory();
            goto fail;
        }
        Py_BEGIN_ALLOW_THREADS
        group_slots(lab, n, k, starts, slot);
        for (Py_ssize_t i = 0; i < n; i++) {
            if (slot[i] < 0) continue;
            pt_t *t = sp + slot[i];
            t->x = p[3 * i]; t->y = p[3 * i + 1]; t->z = p[3 * i + 2]; t->i = i;
        }
        for (Py_ssize_t c = 0; c < k; c++) qsort(sp + starts[c], (size_t)(starts[c + 1] - starts[c]), sizeof(pt_t), cmp_xy);
        for (Py_ssize_t t = 0; t < starts[k]; t++) {
            sorted[3 * t] = sp[t].x; sorted[3 * t + 1] = sp[t].y; sorted[3 * t + 2] = sp[t].z;
        }
        fit_sorted(sorted, starts, k, out, hull);
        Py_END_ALLOW_THREADS
        free(starts); free(slot); free(sp); free(sorted); free(hull);
    }
    release(&bp); release(&bl); release(&bo);
    Py_RETURN_NONE;
fail:
    release(&bp); release(&bl); release(&bo);
    return NULL;
}

/* tree_raw(X, feature, threshold, left, right, missing_left, is_leaf, value, roots, tree_class, out)
 * Gradient-boosted trees (scikit-learn's HistGradientBoosting layout, exported by
 * delis/model/shape.py): X (k, f) float64; per node (all trees' nodes in one table): feature
 * int64, threshold float64 (x <= threshold goes left; NaN goes left where missing_left), left,
 * right int64 (node indices into the table), is_leaf uint8, value float64; roots (t,) int64 the
 * root node of each tree, tree_class (t,) int64 the output column it adds to; out (k, c) float64
 * (holding the baseline) gets every tree's leaf value added. */
static PyObject *py_tree_raw(PyObject *self, PyObject *args) {
    PyObject *o[11];
    buf_t b[11];
    for (int q = 0; q < 11; q++) b[q].held = 0;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6], &o[7], &o[8], &o[9],
                          &o[10]))
        return NULL;
    static const Py_ssize_t size[11] = {8, 8, 8, 8, 8, 1, 1, 8, 8, 8, 8};
    static const char *name[11] = {"X", "feature", "threshold", "left", "right", "missing_left", "is_leaf", "value",
                                   "roots", "tree_class", "out"};
    for (int q = 0; q < 11; q++)
        if (get_buf(o[q], &b[q], size[q], q == 10, name[q])) goto fail;
    {
        const double *X = (const double *)b[0].view.buf;
        const int64_t *feat = (const int64_t *)b[1].view.buf;
        const double *thr = (const double *)b[2].view.buf;
        const int64_t *left = (const int64_t *)b[3].view.buf, *right = (const int64_t *)b[4].view.buf;
        const uint8_t *mleft = (const uint8_t *)b[5].view.buf, *leaf = (const uint8_t *)b[6].view.buf;
        const double *val = (const double *)b[7].view.buf;
        const int64_t *roots = (const int64_t *)b[8].view.buf, *tcls = (const int64_t *)b[9].view.buf;
        double *out = (double *)b[10].view.buf;
        Py_ssize_t nn = b[1].view.len / 8, nt = b[8].view.len / 8;
        if (b[2].view.len != nn * 8 || b[3].view.len != nn * 8 || b[4].view.len != nn * 8 || b[5].view.len != nn ||
            b[6].view.len != nn || b[7].view.len != nn * 8 || b[9].view.len != nt * 8 || b[0].view.ndim != 2 ||
            b[10].view.ndim != 2 || b[0].view.shape[0] != b[10].view.shape[0]) {
            PyErr_SetString(PyExc_ValueError, "tree_raw: array sizes do not agree");
            goto fail;
        }
        Py_ssize_t k = b[0].view.shape[0], nf = b[0].view.shape[1], nc = b[10].view.shape[1];
        for (Py_ssize_t t = 0; t < nt; t++)
            if (roots[t] < 0 || roots[t] >= nn || tcls[t] < 0 || tcls[t] >= nc) {
                PyErr_SetString(PyExc_ValueError, "tree_raw: a root or class is out of range");
                goto fail;
            }
        for (Py_ssize_t j = 0; j < nn; j++)
            if (!leaf[j] && (feat[j] < 0 || feat[j] >= nf || left[j] < 0 || left[j] >= nn || right[j] < 0 ||
                             right[j] >= nn || left[j] <= j || right[j] <= j)) {
                PyErr_SetString(PyExc_ValueError, "tree_raw: a node's feature or children are out of range");
                goto fail;
            }
        Py_BEGIN_ALLOW_THREADS
        /* tree by tree: one tree's nodes stay in the cache while every row walks it */
        for (Py_ssize_t t = 0; t < nt; t++) {
            int64_t root = roots[t], c = tcls[t];
            for (Py_ssize_t r = 0; r < k; r++) {
                const double *x = X + r * nf;
                int64_t j = root;
                while (!leaf[j]) {
                    double v = x[feat[j]];
                    j = (v != v) ? (mleft[j] ? left[j] : right[j]) : (v <= thr[j] ? left[j] : right[j]);
                }
                out[r * nc + c] += val[j];
            }
        }
        Py_END_ALLOW_THREADS
    }
    for (int q = 0; q < 11; q++) release(&b[q]);
    Py_RETURN_NONE;
fail:
    for (int q = 0; q < 11; q++) release(&b[q]);
    return NULL;
}

typedef struct { double r; int64_t i; } rkey_t;

static int cmp_key(const void *a, const void *b) {
    const rkey_t *p = (const rkey_t *)a, *q = (const rkey_t *)b;
    if (p->r != q->r) return p->r < q->r ? -1 : 1;
    return (p->i > q->i) - (p->i < q->i);
}

/* lexsort_groups(groups, keys, k, order)
 * groups (n,) int64 in 0..k-1; keys (n,) float64 (no NaN); order (n,) int64 output: the indices
 * sorted by group, then key, then index: numpy's lexsort((keys, groups)), as a counting sort by
 * group and one small sort per group (delis/clusters.py's resampling). */
static PyObject *py_lexsort_groups(PyObject *self, PyObject *args) {
    PyObject *o_g, *o_k, *o_o;
    Py_ssize_t k;
    buf_t bg, bk, bo;
    bg.held = bk.held = bo.held = 0;
    if (!PyArg_ParseTuple(args, "OOnO", &o_g, &o_k, &k, &o_o)) return NULL;
    if (get_buf(o_g, &bg, 8, 0, "groups") || get_buf(o_k, &bk, 8, 0, "keys") || get_buf(o_o, &bo, 8, 1, "order"))
        goto fail;
    {
        const int64_t *g = (const int64_t *)bg.view.buf;
        const double *key = (const double *)bk.view.buf;
        int64_t *order = (int64_t *)bo.view.buf;
        Py_ssize_t n = bg.view.len / 8;
        if (k < 0 || bk.view.len != n * 8 || bo.view.len != n * 8) {
            PyErr_SetString(PyExc_ValueError, "lexsort_groups: array sizes do not agree");
            goto fail;
        }
        for (Py_ssize_t i = 0; i < n; i++)
            if (g[i] < 0 || g[i] >= k || key[i] != key[i]) {
                PyErr_SetString(PyExc_ValueError, "lexsort_groups: a group outside 0..k-1 or a NaN key");
                goto fail;
            }
        int64_t *start = (int64_t *)malloc(sizeof(int64_t) * ((size_t)k + 2));
        int64_t *slot = (int64_t *)malloc(sizeof(int64_t) * (size_t)(n > 0 ? n : 1));
        rkey_t *t = (rkey_t *)malloc(sizeof(rkey_t) * (size_t)(n > 0 ? n : 1));
        if (!start || !slot || !t) { free(start); free(slot); free(t); PyErr_NoMemory(); goto fail; }
        Py_BEGIN_ALLOW_THREADS
        group_slots(g, n, k, start, slot); /* every group is in range: checked above */
        for (Py_ssize_t i = 0; i < n; i++) {
            rkey_t *e = t + slot[i];
            e->r = key[i]; e->i = i;
        }
        for (Py_ssize_t c = 0; c < k; c++) qsort(t + start[c], (size_t)(start[c + 1] - start[c]), sizeof(rkey_t), cmp_key);
        for (Py_ssize_t i = 0; i < n; i++) order[i] = t[i].i;
        Py_END_ALLOW_THREADS
        free(start); free(slot); free(t);
    }
    release(&bg); release(&bk); release(&bo);
    Py_RETURN_NONE;
fail:
    release(&bg); release(&bk); release(&bo);
    return NULL;
}

/* lshape_scores(p, angles, criterion, d0, out)
 * The L-shape search's criterion (delis/boxes.py, Zhang et al. 2017) for every candidate
 * heading: p (k, n, 2) float64, each cluster's points centred; angles (k, a) float64; criterion
 * 0 = variance, 1 = closeness, 2 = area; out (k, a) float64, larger is better. On each axis the
 * visible bound is the one whose distances to the points have the smaller sum of squares (from
 * the axis's min, max, sum and sum of squares, one pass), then a second pass scores the points. */
static PyObject *py_lshape_scores(PyObject *self, PyObject *args) {
    PyObject *o_p, *o_a, *o_out;
    int crit;
    double d0;
    buf_t bp, ba, bo;
    bp.held = ba.held = bo.held = 0;
    if (!PyArg_ParseTuple(args, "OOidO", &o_p, &o_a, &crit, &d0, &o_out)) return NULL;
    if (get_buf(o_p, &bp, 8, 0, "p") || get_buf(o_a, &ba, 8, 0, "angles") || get_buf(o_out, &bo, 8, 1, "out"))
        goto fail;
    {
        const double *p = (const double *)bp.view.buf, *ang = (const double *)ba.view.buf;
        double *out = (double *)bo.view.buf;
        Py_ssize_t ka = ba.view.len / 8;
        if (bp.view.ndim != 3 || bp.view.shape[2] != 2 || bo.view.len != ba.view.len || crit < 0 || crit > 2
            || (bp.view.shape[0] > 0 && ka % bp.view.shape[0] != 0)) {
            PyErr_SetString(PyExc_ValueError, "lshape_scores: array shapes do not agree");
            goto fail;
        }
        Py_ssize_t k = bp.view.shape[0], n = bp.view.shape[1], a = k ? ka / k : 0;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t c = 0; c < k; c++) {
            const double *q = p + 2 * n * c;
            for (Py_ssize_t j = 0; j < a; j++) {
                double t = ang[c * a + j], cs = cos(t), sn = sin(t);
                double lo1 = INFINITY, hi1 = -INFINITY, lo2 = INFINITY, hi2 = -INFINITY;
                double s1 = 0, ss1 = 0, s2 = 0, ss2 = 0;
                for (Py_ssize_t i = 0; i < n; i++) {
                    double x = q[2 * i], y = q[2 * i + 1];
                    double u = cs * x + sn * y, v = -sn * x + cs * y;
                    if (u < lo1) lo1 = u;
                    if (u > hi1) hi1 = u;
                    if (v < lo2) lo2 = v;
                    if (v > hi2) hi2 = v;
                    s1 += u; ss1 += u * u; s2 += v; ss2 += v * v;
                }
                double score;
                if (crit == 2) {
                    score = -((hi1 - lo1) * (hi2 - lo2));
                } else {
                    /* sum (u - lo)^2 against sum (hi - u)^2 */
                    int use_lo1 = (ss1 - 2 * lo1 * s1 + n * lo1 * lo1) < (ss1 - 2 * hi1 * s1 + n * hi1 * hi1);
                    int use_lo2 = (ss2 - 2 * lo2 * s2 + n * lo2 * lo2) < (ss2 - 2 * hi2 * s2 + n * hi2 * hi2);
                    double close = 0, e1 = 0, q1 = 0, e2 = 0, q2 = 0;
                    Py_ssize_t n1 = 0;
                    for (Py_ssize_t i = 0; i < n; i++) {
                        double x = q[2 * i], y = q[2 * i + 1];
                        double u = cs * x + sn * y, v = -sn * x + cs * y;
                        double d1 = use_lo1 ? u - lo1 : hi1 - u, d2 = use_lo2 ? v - lo2 : hi2 - v;
                        if (crit == 1) {
                            double d = d1 < d2 ? d1 : d2;
                            close += 1.0 / (d > d0 ? d : d0);
                        } else if (d1 < d2) {
                            e1 += d1; q1 += d1 * d1; n1++;
                        } else {
                            e2 += d2; q2 += d2 * d2;
                        }
                    }
                    if (crit == 1) {
                        score = close;
                    } else {
                        double m1 = n1 > 0 ? (double)n1 : 1.0, m2 = n - n1 > 0 ? (double)(n - n1) : 1.0;
                        score = -((q1 / m1 - (e1 / m1) * (e1 / m1)) + (q2 / m2 - (e2 / m2) * (e2 / m2)));
                    }
                }
                out[c * a + j] = score;
            }
        }
        Py_END_ALLOW_THREADS
    }
    release(&bp); release(&ba); release(&bo);
    Py_RETURN_NONE;
fail:
    release(&bp); release(&ba); release(&bo);
    return NULL;
}

static PyMethodDef methods[] = {
    {"union_find", py_union_find, METH_VARARGS, "Radius-graph union-find over clique cells (see radius_graph.py)."},
    {"union_find_scaled", py_union_find_scaled, METH_VARARGS,
     "Radius-graph union-find with a reach per point (see delis/segment/adaptive.py)."},
    {"absorb_fragments", py_absorb, METH_VARARGS,
     "Join clusters of few points to their nearest cluster (see delis/segment/adaptive.py)."},
    {"ground_seed_sums", py_ground_sums, METH_VARARGS,
     "Per-bin sums over the ground seeds of delis/ground.py's sector planes."},
    {"ground_heights", py_ground_heights, METH_VARARGS, "Ground mask from per-bin planes (delis/ground.py)."},
    {"lexsort_groups", py_lexsort_groups, METH_VARARGS, "Indices sorted by group, then key (numpy's lexsort)."},
    {"tree_raw", py_tree_raw, METH_VARARGS, "Raw scores of gradient-boosted trees (see delis/model/shape.py)."},
    {"fit_boxes", py_fit_boxes_labels, METH_VARARGS, "Min-area BEV boxes of labelled clusters (see delis/geometry.py)."},
    {"lshape_scores", py_lshape_scores, METH_VARARGS, "The L-shape search's criterion per heading (see delis/boxes.py)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_native", "delis compiled kernels", -1, methods};

PyMODINIT_FUNC PyInit__native(void) { return PyModule_Create(&module); }
