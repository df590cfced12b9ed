/* Box kernels of delis._native: the min-area BEV box fit (delis/geometry.py) and the L-shape
 * heading search's criterion (delis/boxes.py). */
#include "glue.h"

#include <float.h>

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

typedef struct { double x, y, z; int64_t i; } pt_t;

static inline int less_xy(const pt_t *p, const pt_t *q) {
    if (p->x != q->x) return p->x < q->x;
    if (p->y != q->y) return p->y < q->y;
    return p->i < q->i;
}
DEFINE_SORT(sort_xy, pt_t, less_xy)

/* Sorts a[0..n) by less_xy, as sort_xy does, by an LSD radix sort on x where that gives the same
 * order: every x exact in float32 (KITTI's coordinates are float32) and no x or y NaN, else (and
 * for few points, where the merge sort is as fast) by sort_xy. The radix sort is stable and a[]
 * comes in index order, so equal x stay in index order; each run of equal x is then sorted by
 * less_xy (by y, then index). x and -x of 0 get one key, as they compare equal. key, ktmp (n,)
 * uint64 and b (n,) pt_t are scratch. */
static void sort_xy_radix(pt_t *a, pt_t *tmp, size_t n, uint64_t *key, uint64_t *ktmp, pt_t *b) {
    int exact = n >= 128 && (uint64_t)n < ((uint64_t)1 << 32);
    for (size_t i = 0; exact && i < n; i++) /* (a double past float's range may not be cast) */
        exact = fabs(a[i].x) <= FLT_MAX && (double)(float)a[i].x == a[i].x && a[i].y == a[i].y;
    if (!exact) {
        sort_xy(a, tmp, n);
        return;
    }
    size_t hist[4][256];
    memset(hist, 0, sizeof hist);
    for (size_t i = 0; i < n; i++) {
        float f = (float)a[i].x;
        uint32_t u;
        if (f == 0.0f) f = 0.0f;
        memcpy(&u, &f, 4);
        u ^= (u >> 31) ? 0xFFFFFFFFu : 0x80000000u; /* the floats' order as unsigned ints */
        key[i] = ((uint64_t)u << 32) | (uint64_t)i;
        for (int d = 0; d < 4; d++) hist[d][(u >> (8 * d)) & 255]++;
    }
    uint64_t *src = key, *dst = ktmp;
    for (int d = 0; d < 4; d++) {
        size_t *h = hist[d];
        if (h[((src[0] >> 32) >> (8 * d)) & 255] == n) continue; /* one byte value: nothing to move */
        size_t sum = 0;
        for (int v = 0; v < 256; v++) { size_t t = h[v]; h[v] = sum; sum += t; }
        for (size_t i = 0; i < n; i++) dst[h[((src[i] >> 32) >> (8 * d)) & 255]++] = src[i];
        uint64_t *t = src; src = dst; dst = t;
    }
    for (size_t i = 0; i < n; i++) b[i] = a[src[i] & 0xFFFFFFFFu];
    memcpy(a, b, n * sizeof(pt_t));
    for (size_t i = 0; i < n;) { /* runs of one x: by y, then index */
        size_t j = i + 1;
        while (j < n && (src[j] >> 32) == (src[i] >> 32)) j++;
        if (j - i > 1) sort_xy(a + i, tmp, j - i);
        i = j;
    }
}

/* fit_boxes(p, labels, k, out)
 * p (n, 3) float64; labels (n,) int64, clusters 0..k-1 (others ignored); out (k, 7) float64: the
 * boxes of fit_sorted, with the sort by (cluster, x, y, index) done here: a counting sort
 * by cluster, then one small sort per cluster. */
PyObject *py_fit_boxes_labels(PyObject *self, PyObject *args) {
    PyObject *o_p, *o_l, *o_out;
    Py_ssize_t k;
    Py_buffer *bp, *bl, *bo;
    args_t A = {"fit_boxes", 0};
    if (!PyArg_ParseTuple(args, "OOnO", &o_p, &o_l, &k, &o_out)) return NULL;
    if (!(bp = arg(&A, o_p, F64, 0, "p")) || !(bl = arg(&A, o_l, I64, 0, "labels")) ||
        !(bo = arg(&A, o_out, F64, 1, "out")))
        goto fail;
    {
        const double *p = (const double *)bp->buf;
        const int64_t *lab = (const int64_t *)bl->buf;
        double *out = (double *)bo->buf;
        Py_ssize_t n = bl->len / 8;
        if (k < 0 || bp->len != n * 24 || bo->len != k * 56) {
            PyErr_SetString(PyExc_ValueError, "fit_boxes: array sizes do not agree");
            goto fail;
        }
        int64_t *starts = (int64_t *)malloc(sizeof(int64_t) * ((size_t)k + 2));
        int64_t *slot = (int64_t *)malloc(sizeof(int64_t) * (size_t)(n > 0 ? n : 1));
        pt_t *sp = (pt_t *)malloc(sizeof(pt_t) * (size_t)(n > 0 ? n : 1));
        double *sorted = (double *)malloc(sizeof(double) * 3 * (size_t)(n > 0 ? n : 1));
        double *hull = (double *)malloc(sizeof(double) * 2 * (size_t)(2 * n + 2));
        pt_t *tmp = (pt_t *)malloc(sizeof(pt_t) * (size_t)(n / 2 + 1)); /* the sort's scratch */
        uint64_t *key = (uint64_t *)malloc(sizeof(uint64_t) * 2 * (size_t)(n > 0 ? n : 1));
        pt_t *b = (pt_t *)malloc(sizeof(pt_t) * (size_t)(n > 0 ? n : 1));
        if (!starts || !slot || !sp || !sorted || !hull || !tmp || !key || !b) {
            free(starts); free(slot); free(sp); free(sorted); free(hull); free(tmp); free(key); free(b);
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
        for (Py_ssize_t c = 0; c < k; c++)
            sort_xy_radix(sp + starts[c], tmp, (size_t)(starts[c + 1] - starts[c]), key, key + n, b);
        for (Py_ssize_t t = 0; t < starts[k]; t++) {
            sorted[3 * t] = sp[t].x; sorted[3 * t + 1] = sp[t].y; sorted[3 * t + 2] = sp[t].z;
        }
        fit_sorted(sorted, starts, k, out, hull);
        Py_END_ALLOW_THREADS
        free(starts); free(slot); free(sp); free(sorted); free(hull); free(tmp); free(key); free(b);
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}

/* lshape_scores(p, angles, criterion, d0, out)
 * The L-shape search's criterion (delis/boxes.py, Zhang et al. 2017) for every candidate
 * heading: p (k, n, 2) float64, each cluster's points centred; angles (k, a) float64; criterion
 * 0 = variance, 1 = closeness, 2 = area; out (k, a) float64, larger is better. On each axis the
 * visible bound is the one whose distances to the points have the smaller sum of squares (from
 * the axis's min, max, sum and sum of squares, one pass), then a second pass scores the points. */
PyObject *py_lshape_scores(PyObject *self, PyObject *args) {
    PyObject *o_p, *o_a, *o_out;
    int crit;
    double d0;
    Py_buffer *bp, *ba, *bo;
    args_t A = {"lshape_scores", 0};
    if (!PyArg_ParseTuple(args, "OOidO", &o_p, &o_a, &crit, &d0, &o_out)) return NULL;
    if (!(bp = arg(&A, o_p, F64, 0, "p")) || !(ba = arg(&A, o_a, F64, 0, "angles")) ||
        !(bo = arg(&A, o_out, F64, 1, "out")))
        goto fail;
    {
        const double *p = (const double *)bp->buf, *ang = (const double *)ba->buf;
        double *out = (double *)bo->buf;
        Py_ssize_t ka = ba->len / 8;
        if (bp->ndim != 3 || bp->shape[2] != 2 || bo->len != ba->len || crit < 0 || crit > 2
            || (bp->shape[0] > 0 && ka % bp->shape[0] != 0)) {
            PyErr_SetString(PyExc_ValueError, "lshape_scores: array shapes do not agree");
            goto fail;
        }
        Py_ssize_t k = bp->shape[0], n = bp->shape[1], a = k ? ka / k : 0;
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
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}
