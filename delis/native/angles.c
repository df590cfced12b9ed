/* The angle bins of the ground's sectors and the context's range image (delis/angles.py), for
 * delis._native. numpy's float32 arctan2 goes to the C library's atan2f one point at a time
 * (some 35 ns a point here, 4 ms a scan); these kernels compute each angle with a short
 * polynomial in double, good to about 1e-9 rad, which fixes the bin of every point not within
 * `eps` (in bin units) of a bin edge. Those few are flagged, and the caller recomputes them with
 * numpy's own formula, so every bin is numpy's: the result does not rest on how the C library or
 * numpy round. */
#include "glue.h"

#define CHUNK 512 /* points per pass: the angles of one chunk stay in L1 */

/* atan2(y, x) in double, for finite x, y not both zero: octant reduction to |u| <= tan(pi/8)
 * (one division), then the Taylor series of atan to u^21 (its remainder is under
 * 0.4143^23 / 23 < 2e-10). Written without branches, so that the loops vectorise. */
static inline double fast_atan2(double y, double x) {
    double ax = fabs(x), ay = fabs(y);
    double mx = ax > ay ? ax : ay, mn = ax > ay ? ay : ax;
    /* t = mn / mx over tan(pi / 8): atan t = pi/4 + atan((t - 1) / (t + 1)). The selections are
     * comparisons of doubles, not ints, so that they vectorise as masks. */
    double big = mn - 0.41421356237309503 * mx;
    double t = (big > 0 ? mn - mx : mn) / (big > 0 ? mn + mx : mx);
    double base = big > 0 ? 0.78539816339744831 : 0.0;
    double u2 = t * t;
    double p = 1.0 / 21.0;
    p = 1.0 / 19.0 - u2 * p;
    p = 1.0 / 17.0 - u2 * p;
    p = 1.0 / 15.0 - u2 * p;
    p = 1.0 / 13.0 - u2 * p;
    p = 1.0 / 11.0 - u2 * p;
    p = 1.0 / 9.0 - u2 * p;
    p = 1.0 / 7.0 - u2 * p;
    p = 1.0 / 5.0 - u2 * p;
    p = 1.0 / 3.0 - u2 * p;
    p = 1.0 - u2 * p;
    double r = base + t * p;
    r = ay > ax ? 1.5707963267948966 - r : r;
    r = x < 0 ? 3.1415926535897931 - r : r;
    return y < 0 ? -r : r;
}

/* v[i] = (atan2(y[i], x[i]) + offset) * scale for i < len, in double; NaN where x, y are not
 * finite or both zero (numpy decides those). Vectorises (restrict, double masks, -fno-trapping-math). */
SIMD_CLONES static void angles(const float *restrict y, const float *restrict x, double *restrict v, int len, double offset,
                   double scale) {
    for (int i = 0; i < len; i++) {
        double xi = x[i], yi = y[i], a = fabs(xi) + fabs(yi);
        double w = (fast_atan2(yi, a > 0.0 && a < INFINITY ? xi : 1.0) + offset) * scale;
        v[i] = a > 0.0 && a < INFINITY ? w : NAN;
    }
}

/* Whether v (finite, >= 0) lies within eps of an integer. */
static inline int near_edge(double v, double eps) {
    double f = v - (double)(int64_t)v;
    return (f < eps) | (f > 1.0 - eps);
}

/* The bin of an angle value v = (atan2 + offset) * scale (NaN: not finite) among n per turn, as
 * numpy's astype(int64) % n gives it; *u 1 where numpy must decide: v NaN or within eps of an edge. */
static inline int64_t turn_bin(double v, Py_ssize_t n, double eps, int *u) {
    double w = v > 0.0 ? v : 0.0; /* NaN and -0.0 give 0 (fmax was a call into libm) */
    int64_t b = (int64_t)w;
    *u = (v != v) | near_edge(w, eps);
    return b >= n ? b - n : b; /* w <= n (1 + 1e-7): one turn over at most */
}

/* The sector bins of one chunk (len <= CHUNK) of points, as azimuth_bins gives them (offset, scale,
 * n, eps as there): out (len,) int64 the bins, unsure (len,) uint8; returns the unsure count. */
static Py_ssize_t sector_chunk(const float *x, const float *y, int len, double offset, double scale, Py_ssize_t n,
                               double eps, int64_t *out, uint8_t *unsure) {
    double v[CHUNK];
    Py_ssize_t count = 0;
    angles(y, x, v, len, offset, scale);
    for (int i = 0; i < len; i++) {
        int u;
        out[i] = turn_bin(v[i], n, eps, &u);
        unsure[i] = (uint8_t)u;
        count += u;
    }
    return count;
}

/* The buffers both kernels take: two float32 inputs a b (m,), out (m,) int64 and unsure (m,)
 * uint8, into b[0..3]; their length m, or -1 with the error set (named after the kernel). */
static Py_ssize_t bin_buffers(args_t *A, PyObject *oa, PyObject *ob, PyObject *oo, PyObject *ou, const char *na,
                              const char *nb, Py_buffer **b) {
    if (!(b[0] = arg(A, oa, F32, 0, na)) || !(b[1] = arg(A, ob, F32, 0, nb)) || !(b[2] = arg(A, oo, I64, 1, "out")) ||
        !(b[3] = arg(A, ou, U8, 1, "unsure")))
        return -1;
    Py_ssize_t m = b[0]->len / 4;
    if (b[1]->len / 4 != m || b[2]->len / 8 != m || b[3]->len != m) {
        PyErr_Format(PyExc_ValueError, "%s: array sizes do not agree", A->fn);
        return -1;
    }
    return m;
}

/* azimuth_bins(x, y, offset, scale, n, eps, out, unsure)
 * x y (m,) float32; offset scale: the float32 constants of numpy's
 * ((arctan2(y, x) + offset) * scale).astype(int64) % n (offset just over pi, so the value is not
 * negative). Writes out (m,) int64 that bin and unsure (m,) uint8: 1 where the point lies within
 * eps of a bin edge, or x, y are not finite or both zero (out is then a placeholder the caller
 * replaces). Returns the unsure count. */
PyObject *py_azimuth_bins(PyObject *self, PyObject *args) {
    PyObject *ox, *oy, *oo, *ou;
    double offset, scale, eps;
    Py_ssize_t n;
    args_t A = {"azimuth_bins", 0};
    if (!PyArg_ParseTuple(args, "OOddndOO", &ox, &oy, &offset, &scale, &n, &eps, &oo, &ou)) return NULL;
    Py_buffer *b[4];
    Py_ssize_t m = bin_buffers(&A, ox, oy, oo, ou, "x", "y", b), count = 0;
    if (m < 0) goto fail;
    if (n <= 0 || !(eps > 0 && eps < 0.5) || !(offset >= 3.1415926535897931)) {
        PyErr_SetString(PyExc_ValueError, "azimuth_bins: n must be positive, eps in (0, 0.5) and offset at least pi");
        goto fail;
    }
    {
        const float *x = (const float *)b[0]->buf, *y = (const float *)b[1]->buf;
        int64_t *out = (int64_t *)b[2]->buf;
        uint8_t *unsure = (uint8_t *)b[3]->buf;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t s0 = 0; s0 < m; s0 += CHUNK) {
            int len = (int)(m - s0 < CHUNK ? m - s0 : CHUNK);
            count += sector_chunk(x + s0, y + s0, len, offset, scale, n, eps, out + s0, unsure + s0);
        }
        Py_END_ALLOW_THREADS
    }
    release_args(&A);
    return PyLong_FromSsize_t(count);
fail:
    release_args(&A);
    return NULL;
}

/* elevation_rows(z, rb, deg, low, step, h, eps, out, unsure)
 * z rb (m,) float32; deg low step: the float32 constants of numpy's
 * clip(((arctan2(z, rb) * deg - low) / step).astype(int64), 0, h - 1). Writes out (m,) int64
 * that row and unsure (m,) uint8 as azimuth_bins does: 1 within eps of a row edge that the clip
 * keeps (1 .. h - 1; below 1 truncation and the clip give 0, past h - 1 the clip gives h - 1), or
 * where z, rb are not finite or both zero. Returns the unsure count. */
PyObject *py_elevation_rows(PyObject *self, PyObject *args) {
    PyObject *oz, *or_, *oo, *ou;
    double deg, low, step, eps;
    Py_ssize_t h;
    args_t A = {"elevation_rows", 0};
    if (!PyArg_ParseTuple(args, "OOdddndOO", &oz, &or_, &deg, &low, &step, &h, &eps, &oo, &ou)) return NULL;
    Py_buffer *b[4];
    Py_ssize_t m = bin_buffers(&A, oz, or_, oo, ou, "z", "rb", b), count = 0;
    if (m < 0) goto fail;
    if (h <= 0 || !(step > 0) || !(deg > 0) || !(eps > 0 && eps < 0.5)) {
        PyErr_SetString(PyExc_ValueError, "elevation_rows: h, deg and step must be positive and eps in (0, 0.5)");
        goto fail;
    }
    {
        const float *z = (const float *)b[0]->buf, *rb = (const float *)b[1]->buf;
        int64_t *out = (int64_t *)b[2]->buf;
        uint8_t *unsure = (uint8_t *)b[3]->buf;
        const double top = (double)(h - 1);
        double v[CHUNK];
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t s0 = 0; s0 < m; s0 += CHUNK) {
            int len = (int)(m - s0 < CHUNK ? m - s0 : CHUNK);
            /* (atan2 * deg - low) / step, as (atan2 - low / deg) * (deg / step) in double */
            angles(z + s0, rb + s0, v, len, -low / deg, deg / step);
            for (int i = 0; i < len; i++) {
                int odd = v[i] != v[i];
                double w = v[i] > 0.0 ? v[i] : 0.0; /* NaN and -0.0 give 0 */
                w = w < top + 0.5 ? w : top + 0.5;
                int u = odd | ((w > 1.0 - eps) & (w < top + eps) & near_edge(w, eps));
                out[s0 + i] = (int64_t)w;
                unsure[s0 + i] = (uint8_t)u;
                count += u;
            }
        }
        Py_END_ALLOW_THREADS
    }
    release_args(&A);
    return PyLong_FromSsize_t(count);
fail:
    release_args(&A);
    return NULL;
}

/* q[i] = fr * sqrt(sqrt(x[i] x[i] + y[i] y[i]) / mr) for i < len, in float32: the ring value of
 * polar_bins. Vectorises (-fno-math-errno lets sqrtf be the instruction). */
SIMD_CLONES static void ring_values(const float *restrict x, const float *restrict y, float *restrict q, int len,
                                    float mr, float fr) {
    for (int i = 0; i < len; i++) q[i] = fr * sqrtf(sqrtf(x[i] * x[i] + y[i] * y[i]) / mr);
}

/* polar_bins(x, y, n_rings, n_sectors, max_range, offset, scale, eps, out, unsure)
 * The ground's polar bin of every point (delis/ground.py's _bins): ring * n_sectors + sector, with
 * ring = minimum(int64(n_rings * sqrt(sqrt(x * x + y * y) / max_range)), n_rings - 1) in float32,
 * numpy's arithmetic step by step (max_range rounded to float32, as numpy takes a Python float),
 * and sector azimuth_bins' (offset, scale, eps as there). unsure as azimuth_bins', and also where
 * the ring's float32 value is past int64: the caller recomputes those bins with numpy. Returns the
 * unsure count. */
PyObject *py_polar_bins(PyObject *self, PyObject *args) {
    PyObject *ox, *oy, *oo, *ou;
    double max_range, offset, scale, eps;
    Py_ssize_t nr, n;
    args_t A = {"polar_bins", 0};
    if (!PyArg_ParseTuple(args, "OOnnddddOO", &ox, &oy, &nr, &n, &max_range, &offset, &scale, &eps, &oo, &ou))
        return NULL;
    Py_buffer *b[4];
    Py_ssize_t m = bin_buffers(&A, ox, oy, oo, ou, "x", "y", b), count = 0;
    if (m < 0) goto fail;
    if (n <= 0 || nr <= 0 || !(max_range > 0) || !(eps > 0 && eps < 0.5) || !(offset >= 3.1415926535897931)) {
        PyErr_SetString(PyExc_ValueError, "polar_bins: n_rings, n_sectors and max_range must be positive, eps in "
                                          "(0, 0.5) and offset at least pi");
        goto fail;
    }
    {
        const float *x = (const float *)b[0]->buf, *y = (const float *)b[1]->buf;
        int64_t *out = (int64_t *)b[2]->buf;
        uint8_t *unsure = (uint8_t *)b[3]->buf;
        const float mr = (float)max_range, fr = (float)nr, big = 9.2e18f; /* under 2^63 */
        float q[CHUNK];
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t s0 = 0; s0 < m; s0 += CHUNK) {
            int len = (int)(m - s0 < CHUNK ? m - s0 : CHUNK);
            count += sector_chunk(x + s0, y + s0, len, offset, scale, n, eps, out + s0, unsure + s0);
            ring_values(x + s0, y + s0, q, len, mr, fr);
            for (int i = 0; i < len; i++) { /* the chunk's sectors are still in the cache */
                int far = !(q[i] < big); /* NaN fails q < big */
                int64_t ring = far ? 0 : (int64_t)q[i];
                ring = ring < nr - 1 ? ring : nr - 1;
                out[s0 + i] += ring * n;
                count += far & !unsure[s0 + i];
                unsure[s0 + i] |= (uint8_t)far;
            }
        }
        Py_END_ALLOW_THREADS
    }
    release_args(&A);
    return PyLong_FromSsize_t(count);
fail:
    release_args(&A);
    return NULL;
}
