/* The classifier's element-wise kernels, for delis._native: the numpy PointNet's bias and ReLU
 * after a layer's matrix product and its max-pool over a cluster's points
 * (delis/classify/numpy_net.py), and the shape features' centring and moment sums
 * (delis/classify/shape.py). The PointNet's products stay numpy's (OpenBLAS); these passes were
 * half the network's time, numpy making a new array per step and reducing over the middle axis
 * one element at a time. Each does numpy's arithmetic in numpy's order, to the bit. */
#include "glue.h"

/* numpy's np.maximum(a, b) for float32: a where a >= b or a is NaN, else b (so NaN spreads, and
 * np.maximum(-0.0, 0.0) is -0.0). */
static inline float np_maximum(float a, float b) { return (a >= b || a != a) ? a : b; }

SIMD_CLONES static void bias_relu_rows(float *restrict x, const float *restrict b, Py_ssize_t m, Py_ssize_t w) {
    for (Py_ssize_t r = 0; r < m; r++) {
        float *row = x + r * w;
        for (Py_ssize_t j = 0; j < w; j++) row[j] = np_maximum(row[j] + b[j], 0.0f);
    }
}

SIMD_CLONES static void max_pool_rows(const float *restrict x, float *restrict out, Py_ssize_t groups, Py_ssize_t n,
                                      Py_ssize_t w) {
    for (Py_ssize_t g = 0; g < groups; g++) {
        const float *blk = x + g * n * w;
        float *o = out + g * w;
        for (Py_ssize_t j = 0; j < w; j++) o[j] = blk[j];
        for (Py_ssize_t i = 1; i < n; i++) {
            const float *row = blk + i * w;
            for (Py_ssize_t j = 0; j < w; j++) {
                float v = row[j];
                o[j] = (v > o[j] || v != v) ? v : o[j];
            }
        }
    }
}

/* bias_relu(x, b): x (m, w) float32, C order, in place: x = np.maximum(x + b, 0), b (w,) float32:
 * the same float32 sum and the same maximum as numpy's, element by element. */
PyObject *py_bias_relu(PyObject *self, PyObject *args) {
    PyObject *o_x, *o_b;
    Py_buffer *bx, *bb;
    args_t A = {"bias_relu", 0};
    if (!PyArg_ParseTuple(args, "OO", &o_x, &o_b)) return NULL;
    if (!(bx = arg(&A, o_x, F32, 1, "x")) || !(bb = arg(&A, o_b, F32, 0, "b"))) goto fail;
    {
        Py_ssize_t w = bb->len / 4;
        if (bx->ndim != 2 || bx->shape[1] != w) {
            PyErr_SetString(PyExc_ValueError, "bias_relu: x must be (m, w) with b (w,)");
            goto fail;
        }
        float *x = (float *)bx->buf;
        const float *b = (const float *)bb->buf;
        Py_ssize_t m = bx->shape[0];
        Py_BEGIN_ALLOW_THREADS
        bias_relu_rows(x, b, m, w);
        Py_END_ALLOW_THREADS
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}

/* max_pool(x, groups, out): x (groups * n, w) float32, C order; out (groups, w) float32:
 * out[g] = x[g * n : (g + 1) * n].max(0), NaN spreading as in numpy's max. The maximum of floats is
 * exact, so the order of the rows does not matter (but for which zero a column of -0.0 and 0.0
 * keeps: a bias is added next, which makes them one). */
PyObject *py_max_pool(PyObject *self, PyObject *args) {
    PyObject *o_x, *o_out;
    Py_ssize_t groups;
    Py_buffer *bx, *bo;
    args_t A = {"max_pool", 0};
    if (!PyArg_ParseTuple(args, "OnO", &o_x, &groups, &o_out)) return NULL;
    if (!(bx = arg(&A, o_x, F32, 0, "x")) || !(bo = arg(&A, o_out, F32, 1, "out"))) goto fail;
    {
        if (bx->ndim != 2 || bo->ndim != 2 || bo->shape[0] != groups || bx->shape[1] != bo->shape[1] || groups <= 0 ||
            bx->shape[0] % groups != 0 || bx->shape[0] == 0) {
            PyErr_SetString(PyExc_ValueError, "max_pool: x must be (groups * n, w), n >= 1, and out (groups, w)");
            goto fail;
        }
        Py_ssize_t w = bo->shape[1], n = bx->shape[0] / groups;
        const float *x = (const float *)bx->buf;
        float *out = (float *)bo->buf;
        Py_BEGIN_ALLOW_THREADS
        max_pool_rows(x, out, groups, n, w);
        Py_END_ALLOW_THREADS
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}

/* shape_moments(r, d, cov): r (k, p, 3) float64, C order: each cluster's resampled points; d (k,
 * p, 3) float64 out: r minus its cluster's mean (numpy's r.mean(1): the sum over the points in
 * their order, then / p); cov (k, 3, 3) float64 out: the sums over the points, in their order, of
 * d_i * d_j (np.einsum("kni,knj->kij", d, d), which sums a strided axis one term at a time), not
 * yet divided by p. delis/classify/shape.py's features. */
PyObject *py_shape_moments(PyObject *self, PyObject *args) {
    PyObject *o_r, *o_d, *o_c;
    Py_buffer *br, *bd, *bc;
    args_t A = {"shape_moments", 0};
    if (!PyArg_ParseTuple(args, "OOO", &o_r, &o_d, &o_c)) return NULL;
    if (!(br = arg(&A, o_r, F64, 0, "r")) || !(bd = arg(&A, o_d, F64, 1, "d")) || !(bc = arg(&A, o_c, F64, 1, "cov")))
        goto fail;
    {
        if (br->ndim != 3 || br->shape[2] != 3 || br->shape[1] < 1 || bd->len != br->len ||
            bc->len != br->shape[0] * 9 * 8) {
            PyErr_SetString(PyExc_ValueError, "shape_moments: r must be (k, p >= 1, 3), d as r, cov (k, 3, 3)");
            goto fail;
        }
        Py_ssize_t k = br->shape[0], p = br->shape[1];
        const double *r = (const double *)br->buf;
        double *d = (double *)bd->buf, *cov = (double *)bc->buf;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t c = 0; c < k; c++) {
            const double *rc = r + c * p * 3;
            double *dc = d + c * p * 3, *cc = cov + c * 9;
            double s0 = 0.0, s1 = 0.0, s2 = 0.0;
            for (Py_ssize_t i = 0; i < p; i++) {
                s0 += rc[3 * i];
                s1 += rc[3 * i + 1];
                s2 += rc[3 * i + 2];
            }
            double m0 = s0 / (double)p, m1 = s1 / (double)p, m2 = s2 / (double)p;
            double a[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
            for (Py_ssize_t i = 0; i < p; i++) {
                double x = rc[3 * i] - m0, y = rc[3 * i + 1] - m1, z = rc[3 * i + 2] - m2;
                dc[3 * i] = x;
                dc[3 * i + 1] = y;
                dc[3 * i + 2] = z;
                a[0] += x * x; a[1] += x * y; a[2] += x * z;
                a[3] += y * x; a[4] += y * y; a[5] += y * z;
                a[6] += z * x; a[7] += z * y; a[8] += z * z;
            }
            for (int q = 0; q < 9; q++) cc[q] = a[q];
        }
        Py_END_ALLOW_THREADS
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}

/* numpy's np.minimum(a, b) for float32: a where a <= b or a is NaN, else b. */
static inline float np_minimum(float a, float b) { return (a <= b || a != a) ? a : b; }

/* centre_points(p, c, norm, r, sums): p (k, n, 3) float32, C order: resampled clusters, n >= 1.
 * numpy's steps of delis/sample.py's normalize_with_features, to the bit: m = p.mean(axis=-2,
 * dtype=float64) (the sum over the points in their order, then / n) cast to float32; c = p - m
 * (out, (k, n, 3)); r (k,) = sqrt(max over the points of c.c, summed x, y, z in that order); norm
 * (k, n, 3) = c / max(r, 1e-6); and sums (k, 4) float32: the sums over the points, in their order,
 * of c_x * c_x, c_y * c_y and c_x * c_y (np.einsum over a strided axis, one term at a time), and
 * the z extent max(c_z) - min(c_z). */
PyObject *py_centre_points(PyObject *self, PyObject *args) {
    PyObject *o_p, *o_c, *o_n, *o_r, *o_s;
    Py_buffer *bp, *bc, *bn, *br, *bs;
    args_t A = {"centre_points", 0};
    if (!PyArg_ParseTuple(args, "OOOOO", &o_p, &o_c, &o_n, &o_r, &o_s)) return NULL;
    if (!(bp = arg(&A, o_p, F32, 0, "p")) || !(bc = arg(&A, o_c, F32, 1, "c")) || !(bn = arg(&A, o_n, F32, 1, "norm")) ||
        !(br = arg(&A, o_r, F32, 1, "r")) || !(bs = arg(&A, o_s, F32, 1, "sums")))
        goto fail;
    {
        if (bp->ndim != 3 || bp->shape[2] != 3 || bp->shape[1] < 1 || bc->len != bp->len || bn->len != bp->len ||
            br->len != bp->shape[0] * 4 || bs->len != bp->shape[0] * 16) {
            PyErr_SetString(PyExc_ValueError, "centre_points: p must be (k, n >= 1, 3), c and norm as p, r (k,), sums (k, 4)");
            goto fail;
        }
        Py_ssize_t k = bp->shape[0], n = bp->shape[1];
        const float *p = (const float *)bp->buf;
        float *c = (float *)bc->buf, *nm = (float *)bn->buf, *r = (float *)br->buf, *sums = (float *)bs->buf;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t q = 0; q < k; q++) {
            const float *pq = p + q * n * 3;
            float *cq = c + q * n * 3, *nq = nm + q * n * 3;
            double s0 = 0.0, s1 = 0.0, s2 = 0.0;
            for (Py_ssize_t i = 0; i < n; i++) {
                s0 += (double)pq[3 * i];
                s1 += (double)pq[3 * i + 1];
                s2 += (double)pq[3 * i + 2];
            }
            float m0 = (float)(s0 / (double)n), m1 = (float)(s1 / (double)n), m2 = (float)(s2 / (double)n);
            float big = 0.0f, aa = 0.0f, dd = 0.0f, bb = 0.0f, zlo = 0.0f, zhi = 0.0f;
            for (Py_ssize_t i = 0; i < n; i++) {
                float x = pq[3 * i] - m0, y = pq[3 * i + 1] - m1, z = pq[3 * i + 2] - m2;
                cq[3 * i] = x;
                cq[3 * i + 1] = y;
                cq[3 * i + 2] = z;
                float xx = x * x, yy = y * y, zz = z * z;
                float dot = xx + yy;
                dot = dot + zz;
                big = i ? np_maximum(big, dot) : dot;
                aa = aa + xx;
                dd = dd + yy;
                bb = bb + x * y;
                zlo = i ? np_minimum(zlo, z) : z;
                zhi = i ? np_maximum(zhi, z) : z;
            }
            float rq = sqrtf(big), div = np_maximum(rq, 1e-6f);
            for (Py_ssize_t i = 0; i < 3 * n; i++) nq[i] = cq[i] / div;
            r[q] = rq;
            sums[4 * q] = aa;
            sums[4 * q + 1] = dd;
            sums[4 * q + 2] = bb;
            sums[4 * q + 3] = zhi - zlo;
        }
        Py_END_ALLOW_THREADS
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}

/* bev_extents(c, cs, sn, out): c (k, n, 3) float32 centred clusters, cs sn (k,) float32 the cosine
 * and sine of each one's principal BEV axis; out (k, 2) float32: the extents along the axis (x cs +
 * y sn) and across it (y cs - x sn), max - min, numpy's float32 arithmetic (delis/sample.py). */
PyObject *py_bev_extents(PyObject *self, PyObject *args) {
    PyObject *o_c, *o_cs, *o_sn, *o_o;
    Py_buffer *bc, *bcs, *bsn, *bo;
    args_t A = {"bev_extents", 0};
    if (!PyArg_ParseTuple(args, "OOOO", &o_c, &o_cs, &o_sn, &o_o)) return NULL;
    if (!(bc = arg(&A, o_c, F32, 0, "c")) || !(bcs = arg(&A, o_cs, F32, 0, "cs")) ||
        !(bsn = arg(&A, o_sn, F32, 0, "sn")) || !(bo = arg(&A, o_o, F32, 1, "out")))
        goto fail;
    {
        if (bc->ndim != 3 || bc->shape[2] != 3 || bc->shape[1] < 1 || bcs->len != bc->shape[0] * 4 ||
            bsn->len != bcs->len || bo->len != bc->shape[0] * 8) {
            PyErr_SetString(PyExc_ValueError, "bev_extents: c must be (k, n >= 1, 3), cs and sn (k,), out (k, 2)");
            goto fail;
        }
        Py_ssize_t k = bc->shape[0], n = bc->shape[1];
        const float *c = (const float *)bc->buf, *cs = (const float *)bcs->buf, *sn = (const float *)bsn->buf;
        float *out = (float *)bo->buf;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t q = 0; q < k; q++) {
            const float *cq = c + q * n * 3;
            float a = cs[q], s = sn[q], lo0 = 0.0f, hi0 = 0.0f, lo1 = 0.0f, hi1 = 0.0f;
            for (Py_ssize_t i = 0; i < n; i++) {
                float x = cq[3 * i], y = cq[3 * i + 1];
                float u = x * a, v = y * s;
                float major = u + v;
                float w = y * a, t = x * s;
                float minor = w - t;
                lo0 = i ? np_minimum(lo0, major) : major;
                hi0 = i ? np_maximum(hi0, major) : major;
                lo1 = i ? np_minimum(lo1, minor) : minor;
                hi1 = i ? np_maximum(hi1, minor) : minor;
            }
            out[2 * q] = hi0 - lo0;
            out[2 * q + 1] = hi1 - lo1;
        }
        Py_END_ALLOW_THREADS
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}
