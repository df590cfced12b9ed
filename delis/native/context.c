/* The scan context of every cluster (delis/context.py), for delis._native: the range image and
 * the per-cluster sums in one pass over the points, then the rings and their occlusion in one
 * more. The angles (numpy's arctan2) stay in Python, so that the image's cells are numpy's;
 * everything here repeats numpy's arithmetic in numpy's order, and the results are equal. */
#include "glue.h"

/* Python's a % w for w > 0: never negative. */
static inline int64_t pymod(int64_t a, int64_t w) {
    int64_t r = a % w;
    return r < 0 ? r + w : r;
}

/* context_sums(lab, ri, cell, x, y, z, img, lab_img, cnt, sx, sy, zmin)
 * Per non-ground point i (in the order given): lab (n,) int64 its cluster (-1 none, else below
 * k), ri (n,) float32 its range, cell (n,) int64 its cell of the range image, x y z (n,) float32.
 * Writes img (h*w,) float32 (filled with inf by the caller) the range of the point written last
 * to each cell, lab_img (h*w,) int64 (filled with -2) its cluster; and per cluster (k,): cnt
 * float64 the points, sx sy float64 the sums of x and y (in point order, as np.bincount), zmin
 * float32 (filled with inf) the lowest z. */
PyObject *py_context_sums(PyObject *self, PyObject *args) {
    PyObject *o[12];
    args_t A = {"context_sums", 0};
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6], &o[7], &o[8],
                          &o[9], &o[10], &o[11]))
        return NULL;
    static const int type[12] = {I64, F32, I64, F32, F32, F32, F32, I64, F64, F64, F64, F32};
    static const char *name[12] = {"lab", "ri", "cell", "x", "y", "z", "img", "lab_img", "cnt", "sx", "sy", "zmin"};
    Py_buffer *b[12];
    for (int q = 0; q < 12; q++)
        if (!(b[q] = arg(&A, o[q], type[q], q >= 6, name[q]))) goto fail;
    {
        Py_ssize_t n = b[0]->len / 8, hw = b[6]->len / 4, k = b[8]->len / 8;
        for (int q = 1; q < 6; q++)
            if (b[q]->len / b[q]->itemsize != n) goto sizes;
        if (b[7]->len / 8 != hw || b[9]->len / 8 != k || b[10]->len / 8 != k || b[11]->len / 4 != k) goto sizes;
        const int64_t *lab = (const int64_t *)b[0]->buf, *cell = (const int64_t *)b[2]->buf;
        const float *ri = (const float *)b[1]->buf, *x = (const float *)b[3]->buf, *y = (const float *)b[4]->buf,
                    *z = (const float *)b[5]->buf;
        float *img = (float *)b[6]->buf, *zmin = (float *)b[11]->buf;
        int64_t *lab_img = (int64_t *)b[7]->buf;
        double *cnt = (double *)b[8]->buf, *sx = (double *)b[9]->buf, *sy = (double *)b[10]->buf;
        for (Py_ssize_t i = 0; i < n; i++)
            if (lab[i] < -1 || lab[i] >= k || cell[i] < 0 || cell[i] >= hw) {
                PyErr_SetString(PyExc_ValueError, "context_sums: a cluster id outside -1..k-1 or a cell outside the image");
                goto fail;
            }
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < n; i++) {
            int64_t c = cell[i], l = lab[i];
            img[c] = ri[i];
            lab_img[c] = l;
            if (l < 0) continue;
            cnt[l] += 1.0;
            sx[l] += (double)x[i];
            sy[l] += (double)y[i];
            if (z[i] < zmin[l]) zmin[l] = z[i];
        }
        Py_END_ALLOW_THREADS
    }
    release_args(&A);
    Py_RETURN_NONE;
sizes:
    PyErr_SetString(PyExc_ValueError, "context_sums: array sizes do not agree");
fail:
    release_args(&A);
    return NULL;
}

/* context_rings(lab, ri, col, row, ccent, img, lab_img, w, window, margin, n_rings, n_occ, cmin, cmax)
 * The rings of each cluster: its (cluster, image row) pairs. lab ri as for context_sums; col row
 * (n,) int64 the point's image column (0..w-1) and row (0..h-1); ccent (k,) int64 the column of
 * the cluster's centroid; img lab_img the image context_sums wrote. A ring spans the columns of
 * its points relative to ccent (within +-w/2); it is occluded when a cell beyond either end
 * (1..window columns on, in its row or the rows above and below) holds a point of another
 * cluster (or none) nearer than the ring's nearest point less margin. Writes per cluster (k,):
 * n_rings int64, n_occ float64 (its occluded rings), cmin cmax int64 the columns its rings
 * span (w and -w for a cluster without points). */
PyObject *py_context_rings(PyObject *self, PyObject *args) {
    PyObject *o[11];
    Py_ssize_t w, window;
    double margin_d;
    args_t A = {"context_rings", 0};
    if (!PyArg_ParseTuple(args, "OOOOOOOnndOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6], &w, &window,
                          &margin_d, &o[7], &o[8], &o[9], &o[10]))
        return NULL;
    static const int type[11] = {I64, F32, I64, I64, I64, F32, I64, I64, F64, I64, I64};
    static const char *name[11] = {"lab", "ri", "col", "row", "ccent", "img", "lab_img", "n_rings", "n_occ", "cmin",
                                   "cmax"};
    Py_buffer *b[11];
    int64_t *kmin = NULL, *kmax = NULL;
    float *kr = NULL;
    for (int q = 0; q < 11; q++)
        if (!(b[q] = arg(&A, o[q], type[q], q >= 7, name[q]))) goto fail;
    {
        Py_ssize_t n = b[0]->len / 8, k = b[4]->len / 8, hw = b[5]->len / 4;
        if (w <= 0 || hw % w != 0 || window < 0) {
            PyErr_SetString(PyExc_ValueError, "context_rings: the image width must divide its size");
            goto fail;
        }
        Py_ssize_t h = hw / w;
        if (b[1]->len / 4 != n || b[2]->len / 8 != n || b[3]->len / 8 != n || b[6]->len / 8 != hw ||
            b[7]->len / 8 != k || b[8]->len / 8 != k || b[9]->len / 8 != k || b[10]->len / 8 != k) {
            PyErr_SetString(PyExc_ValueError, "context_rings: array sizes do not agree");
            goto fail;
        }
        const int64_t *lab = (const int64_t *)b[0]->buf, *col = (const int64_t *)b[2]->buf,
                      *row = (const int64_t *)b[3]->buf, *ccent = (const int64_t *)b[4]->buf,
                      *lab_img = (const int64_t *)b[6]->buf;
        const float *ri = (const float *)b[1]->buf, *img = (const float *)b[5]->buf;
        int64_t *n_rings = (int64_t *)b[7]->buf, *cmin = (int64_t *)b[9]->buf, *cmax = (int64_t *)b[10]->buf;
        double *n_occ = (double *)b[8]->buf;
        for (Py_ssize_t i = 0; i < n; i++)
            if (lab[i] < -1 || lab[i] >= k || col[i] < 0 || col[i] >= w || row[i] < 0 || row[i] >= h) {
                PyErr_SetString(PyExc_ValueError, "context_rings: a cluster id, column or row out of range");
                goto fail;
            }
        size_t kh = (size_t)(k * h > 0 ? k * h : 1);
        kmin = (int64_t *)malloc(sizeof(int64_t) * kh);
        kmax = (int64_t *)malloc(sizeof(int64_t) * kh);
        kr = (float *)malloc(sizeof(float) * kh);
        if (!kmin || !kmax || !kr) { PyErr_NoMemory(); goto fail; }
        const float margin = (float)margin_d, inf = INFINITY;
        Py_BEGIN_ALLOW_THREADS
        for (size_t j = 0; j < (size_t)(k * h); j++) { kmin[j] = w; kmax[j] = -w; kr[j] = inf; }
        for (Py_ssize_t i = 0; i < n; i++) {
            int64_t l = lab[i];
            if (l < 0) continue;
            int64_t rel = pymod(col[i] - ccent[l] + w / 2, w) - w / 2;
            int64_t key = l * h + row[i];
            if (rel < kmin[key]) kmin[key] = rel;
            if (rel > kmax[key]) kmax[key] = rel;
            if (ri[i] < kr[key]) kr[key] = ri[i];
        }
        for (Py_ssize_t l = 0; l < k; l++) {
            n_rings[l] = 0; n_occ[l] = 0.0; cmin[l] = w; cmax[l] = -w;
            for (Py_ssize_t r = 0; r < h; r++) {
                int64_t key = l * h + r;
                if (!(kr[key] < inf)) continue;
                n_rings[l]++;
                if (kmin[key] < cmin[l]) cmin[l] = kmin[key];
                if (kmax[key] > cmax[l]) cmax[l] = kmax[key];
                float lim = kr[key] - margin;
                int occ = 0;
                for (int side = -1; side <= 1 && !occ; side += 2) {
                    int64_t base = ccent[l] + (side < 0 ? kmin[key] : kmax[key]);
                    for (int64_t dr = -1; dr <= 1 && !occ; dr++) {
                        int64_t rr = r + dr;
                        if (rr < 0 || rr >= h) continue;
                        for (int64_t d = 1; d <= window; d++) {
                            int64_t c2 = rr * w + pymod(base + side * d, w);
                            if (img[c2] < lim && lab_img[c2] != l) { occ = 1; break; }
                        }
                    }
                }
                n_occ[l] += occ;
            }
        }
        Py_END_ALLOW_THREADS
    }
    free(kmin); free(kmax); free(kr);
    release_args(&A);
    Py_RETURN_NONE;
fail:
    free(kmin); free(kmax); free(kr);
    release_args(&A);
    return NULL;
}

/* window_sums(flat, w, nx, ny, a0, a1, b0, b1, n, t)
 * The window sums of delis/context.py's local ground, numpy's arithmetic in numpy's order: over an
 * nx x ny grid, the counts and the sums of w (float32, as float64) of the points in each cell
 * (flat (m,) int64 cells, np.bincount's sums in point order), each turned into a summed-area table
 * (np.cumsum down the rows, then along them, float64, padded by a row and a column of zeros);
 * then for window q, rows a0..a1 and columns b0..b1 (a1, b1 past the end, all (k,) int64, 0 <= a0
 * <= a1 <= nx), n[q] = C[a1, b1] - C[a0, b1] - C[a1, b0] + C[a0, b0] and t[q] the same of the sums. */
PyObject *py_window_sums(PyObject *self, PyObject *args) {
    PyObject *o_f, *o_w, *o_a0, *o_a1, *o_b0, *o_b1, *o_n, *o_t;
    Py_ssize_t nx, ny;
    Py_buffer *bf, *bw, *ba0, *ba1, *bb0, *bb1, *bn, *bt;
    args_t A = {"window_sums", 0};
    if (!PyArg_ParseTuple(args, "OOnnOOOOOO", &o_f, &o_w, &nx, &ny, &o_a0, &o_a1, &o_b0, &o_b1, &o_n, &o_t))
        return NULL;
    if (!(bf = arg(&A, o_f, I64, 0, "flat")) || !(bw = arg(&A, o_w, F32, 0, "w")) ||
        !(ba0 = arg(&A, o_a0, I64, 0, "a0")) || !(ba1 = arg(&A, o_a1, I64, 0, "a1")) ||
        !(bb0 = arg(&A, o_b0, I64, 0, "b0")) || !(bb1 = arg(&A, o_b1, I64, 0, "b1")) ||
        !(bn = arg(&A, o_n, F64, 1, "n")) || !(bt = arg(&A, o_t, F64, 1, "t")))
        goto fail;
    {
        Py_ssize_t m = bf->len / 8, k = ba0->len / 8;
        const int64_t *flat = (const int64_t *)bf->buf, *a0 = (const int64_t *)ba0->buf;
        const int64_t *a1 = (const int64_t *)ba1->buf, *b0 = (const int64_t *)bb0->buf;
        const int64_t *b1 = (const int64_t *)bb1->buf;
        const float *w = (const float *)bw->buf;
        double *n = (double *)bn->buf, *t = (double *)bt->buf;
        int ok = bw->len == m * 4 && ba1->len == k * 8 && bb0->len == k * 8 && bb1->len == k * 8 &&
                 bn->len == k * 8 && bt->len == k * 8 && nx > 0 && ny > 0 && nx <= (1 << 20) && ny <= (1 << 20);
        for (Py_ssize_t i = 0; ok && i < m; i++)
            if (flat[i] < 0 || flat[i] >= nx * ny) ok = 0;
        for (Py_ssize_t q = 0; ok && q < k; q++)
            if (a0[q] < 0 || a0[q] > a1[q] || a1[q] > nx || b0[q] < 0 || b0[q] > b1[q] || b1[q] > ny) ok = 0;
        if (!ok) {
            PyErr_SetString(PyExc_ValueError, "window_sums: array sizes do not agree, or a cell or window is "
                                              "outside the grid");
            goto fail;
        }
        Py_ssize_t W = ny + 1, cells = (nx + 1) * W;
        double *C = (double *)calloc((size_t)cells, sizeof(double)), *S = (double *)calloc((size_t)cells, sizeof(double));
        if (!C || !S) { free(C); free(S); PyErr_NoMemory(); goto fail; }
        Py_BEGIN_ALLOW_THREADS
        /* the counts (whole numbers, exact in float64 as numpy's int counts cast) and sums, in the
         * padded grid's cells (1 + i, 1 + j) */
        {
            for (Py_ssize_t i = 0; i < m; i++) {
                Py_ssize_t at = (1 + flat[i] / ny) * W + 1 + flat[i] % ny;
                C[at] += 1.0;
                S[at] += (double)w[i];
            }
            /* cumsum(0): down each column; then cumsum(1): along each row */
            for (Py_ssize_t i = 2; i <= nx; i++)
                for (Py_ssize_t j = 1; j <= ny; j++) {
                    C[i * W + j] = C[(i - 1) * W + j] + C[i * W + j];
                    S[i * W + j] = S[(i - 1) * W + j] + S[i * W + j];
                }
            for (Py_ssize_t i = 1; i <= nx; i++)
                for (Py_ssize_t j = 2; j <= ny; j++) {
                    C[i * W + j] = C[i * W + j - 1] + C[i * W + j];
                    S[i * W + j] = S[i * W + j - 1] + S[i * W + j];
                }
            for (Py_ssize_t q = 0; q < k; q++) {
                Py_ssize_t p11 = a1[q] * W + b1[q], p01 = a0[q] * W + b1[q], p10 = a1[q] * W + b0[q];
                Py_ssize_t p00 = a0[q] * W + b0[q];
                n[q] = C[p11] - C[p01] - C[p10] + C[p00];
                t[q] = S[p11] - S[p01] - S[p10] + S[p00];
            }
        }
        Py_END_ALLOW_THREADS
        free(C); free(S);
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}

/* context_points(points, ground, labels, idx, x, y, z, rb, ri, lab)
 * The range image's points of delis/context.py in one pass over points (n, >=3) float32, in
 * numpy's float32 arithmetic: the points not ground (ground (n,) uint8) whose x + y + z is finite,
 * with rb = sqrt(x x + y y) and ri = sqrt(x x + y y + z z), and ri > 0.5. Writes, in point order,
 * their indices idx (n,) int64, x y z rb ri (n,) float32 and their clusters lab (n,) int64 (of
 * labels (n,) int64); returns how many. */
PyObject *py_context_points(PyObject *self, PyObject *args) {
    PyObject *o[10];
    args_t A = {"context_points", 0};
    if (!PyArg_ParseTuple(args, "OOOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6], &o[7], &o[8], &o[9]))
        return NULL;
    Py_ssize_t n, c, m = 0;
    const float *p = point_rows(&A, o[0], &n, &c);
    Py_buffer *b[10];
    static const int type[10] = {0, U8, I64, I64, F32, F32, F32, F32, F32, I64};
    static const char *name[10] = {"points", "ground", "labels", "idx", "x", "y", "z", "rb", "ri", "lab"};
    if (!p) goto fail;
    for (int q = 1; q < 10; q++) {
        if (!(b[q] = arg(&A, o[q], type[q], q >= 3, name[q]))) goto fail;
        if (b[q]->len != n * b[q]->itemsize) {
            PyErr_SetString(PyExc_ValueError, "context_points: array sizes do not agree");
            goto fail;
        }
    }
    {
        const uint8_t *g = (const uint8_t *)b[1]->buf;
        const int64_t *labels = (const int64_t *)b[2]->buf;
        int64_t *idx = (int64_t *)b[3]->buf, *lab = (int64_t *)b[9]->buf;
        float *x = (float *)b[4]->buf, *y = (float *)b[5]->buf, *z = (float *)b[6]->buf;
        float *rb = (float *)b[7]->buf, *ri = (float *)b[8]->buf;
        for (Py_ssize_t i = 0; i < n; i++) {
            if (g[i]) continue;
            const float *q = p + i * c;
            float xi = q[0], yi = q[1], zi = q[2];
            if (!isfinite((xi + yi) + zi)) continue;
            float rb2 = xi * xi + yi * yi, r = sqrtf(rb2 + zi * zi);
            if (!(r > 0.5f)) continue;
            idx[m] = i, x[m] = xi, y[m] = yi, z[m] = zi, rb[m] = sqrtf(rb2), ri[m] = r, lab[m] = labels[i];
            m++;
        }
    }
    release_args(&A);
    return PyLong_FromSsize_t(m);
fail:
    release_args(&A);
    return NULL;
}

/* ground_sample(points, ground, step, x, y, z)
 * Every step-th ground point (ground (n,) uint8, counted in point order) of points (n, >=3)
 * float32 whose x + y + z (float32) is finite: their x y z into x y z (n / step + 1,) float32, in
 * point order; returns how many. */
PyObject *py_ground_sample(PyObject *self, PyObject *args) {
    PyObject *o_p, *o_g, *o_x, *o_y, *o_z;
    Py_ssize_t step;
    args_t A = {"ground_sample", 0};
    if (!PyArg_ParseTuple(args, "OOnOOO", &o_p, &o_g, &step, &o_x, &o_y, &o_z)) return NULL;
    Py_ssize_t n, c, m = 0, k = 0;
    const float *p = point_rows(&A, o_p, &n, &c);
    Py_buffer *bg, *bx, *by, *bz;
    if (!p || !(bg = arg(&A, o_g, U8, 0, "ground")) || !(bx = arg(&A, o_x, F32, 1, "x")) ||
        !(by = arg(&A, o_y, F32, 1, "y")) || !(bz = arg(&A, o_z, F32, 1, "z")))
        goto fail;
    if (step <= 0 || bg->len != n || bx->len / 4 < n / step + 1 || by->len != bx->len || bz->len != bx->len) {
        PyErr_SetString(PyExc_ValueError, "ground_sample: step must be positive, x y z hold n / step + 1");
        goto fail;
    }
    {
        const uint8_t *g = (const uint8_t *)bg->buf;
        float *x = (float *)bx->buf, *y = (float *)by->buf, *z = (float *)bz->buf;
        for (Py_ssize_t i = 0; i < n; i++) {
            if (!g[i]) continue;
            if (k++ % step) continue;
            const float *q = p + i * c;
            if (!isfinite((q[0] + q[1]) + q[2])) continue;
            x[m] = q[0], y[m] = q[1], z[m] = q[2];
            m++;
        }
    }
    release_args(&A);
    return PyLong_FromSsize_t(m);
fail:
    release_args(&A);
    return NULL;
}
