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
