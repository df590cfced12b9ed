/* Kernels by group, for delis._native: the resampling's per-cluster random streams and its sort
 * by group (delis/clusters.py), and the per-cluster counts and bounds of the size filters
 * (delis/segment/__init__.py). */
#include "glue.h"

#include <stddef.h>

typedef struct { double r; int64_t i; } rkey_t;

static inline int less_key(const rkey_t *p, const rkey_t *q) {
    return p->r != q->r ? p->r < q->r : p->i < q->i;
}
DEFINE_SORT(sort_keys, rkey_t, less_key)

/* Quickselect: a[0..m) become the m smallest of a[0..n) (0 < m < n), in no order; the order is
 * total (keys end in the index), so which they are does not depend on how they are found. Hoare's
 * partition around the middle item; after 2 log2(n) + 8 rounds (never, with random keys) the rest
 * is sorted whole. */
static void select_head(rkey_t *a, rkey_t *tmp, size_t n, size_t m) {
    ptrdiff_t lo = 0, hi = (ptrdiff_t)n - 1, t = (ptrdiff_t)m - 1; /* a[t] is to be the m-th smallest */
    int rounds = 8;
    for (size_t v = n; v > 1; v >>= 1) rounds += 2;
    while (hi - lo > 16) {
        if (rounds-- == 0) { sort_keys(a + lo, tmp, (size_t)(hi - lo + 1)); return; }
        rkey_t pivot = a[lo + (hi - lo) / 2];
        ptrdiff_t i = lo - 1, j = hi + 1;
        for (;;) {
            do i++; while (less_key(&a[i], &pivot));
            do j--; while (less_key(&pivot, &a[j]));
            if (i >= j) break;
            rkey_t x = a[i]; a[i] = a[j]; a[j] = x;
        }
        if (t <= j) hi = j; else lo = j + 1; /* a[lo..j] <= a[j+1..hi] */
    }
    sort_keys(a + lo, tmp, (size_t)(hi - lo + 1));
}

/* lexsort_groups(groups, keys, k, order[, head])
 * groups (n,) int64 in 0..k-1; keys (n,) float64 (no NaN); order (n,) int64 output: the indices
 * sorted by group, then key, then index: numpy's lexsort((keys, groups)), as a counting sort by
 * group and one small sort per group (delis/clusters.py's resampling). With head > 0, only the
 * first head of each group are sorted (the resampling reads no more): a group's others follow
 * them in no order. */
PyObject *py_lexsort_groups(PyObject *self, PyObject *args) {
    PyObject *o_g, *o_k, *o_o;
    Py_ssize_t k, head = 0;
    Py_buffer *bg, *bk, *bo;
    args_t A = {"lexsort_groups", 0};
    if (!PyArg_ParseTuple(args, "OOnO|n", &o_g, &o_k, &k, &o_o, &head)) return NULL;
    if (!(bg = arg(&A, o_g, I64, 0, "groups")) || !(bk = arg(&A, o_k, F64, 0, "keys")) ||
        !(bo = arg(&A, o_o, I64, 1, "order")))
        goto fail;
    {
        const int64_t *g = (const int64_t *)bg->buf;
        const double *key = (const double *)bk->buf;
        int64_t *order = (int64_t *)bo->buf;
        Py_ssize_t n = bg->len / 8;
        if (k < 0 || head < 0 || bk->len != n * 8 || bo->len != n * 8) {
            PyErr_SetString(PyExc_ValueError, "lexsort_groups: array sizes do not agree (or a negative head)");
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
        rkey_t *tmp = (rkey_t *)malloc(sizeof(rkey_t) * (size_t)(n / 2 + 1)); /* the sort's scratch */
        if (!start || !slot || !t || !tmp) {
            free(start); free(slot); free(t); free(tmp);
            PyErr_NoMemory();
            goto fail;
        }
        Py_BEGIN_ALLOW_THREADS
        group_slots(g, n, k, start, slot); /* every group is in range: checked above */
        for (Py_ssize_t i = 0; i < n; i++) {
            rkey_t *e = t + slot[i];
            e->r = key[i]; e->i = i;
        }
        for (Py_ssize_t c = 0; c < k; c++) {
            size_t m = (size_t)(start[c + 1] - start[c]);
            if (head > 0 && m > (size_t)head) {
                select_head(t + start[c], tmp, m, (size_t)head);
                m = (size_t)head;
            }
            sort_keys(t + start[c], tmp, m);
        }
        for (Py_ssize_t i = 0; i < n; i++) order[i] = t[i].i;
        Py_END_ALLOW_THREADS
        free(start); free(slot); free(t); free(tmp);
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}

/* cluster_bounds(p, labels, counts, lo, hi)
 * p (n, 3) float64, finite (a NaN is never a bound); labels (n,) int64 (below 0: no cluster; else
 * below k); writes per cluster
 * (k = len(counts)): counts int64 its points, lo hi (k, 3) float64 the smallest and largest
 * coordinate (+inf and -inf for a cluster without points). One pass, no sort (the size and
 * extent filters of delis/segment/__init__.py). */
PyObject *py_cluster_bounds(PyObject *self, PyObject *args) {
    PyObject *o_p, *o_l, *o_c, *o_lo, *o_hi;
    Py_buffer *bp, *bl, *bc, *blo, *bhi;
    args_t A = {"cluster_bounds", 0};
    if (!PyArg_ParseTuple(args, "OOOOO", &o_p, &o_l, &o_c, &o_lo, &o_hi)) return NULL;
    if (!(bp = arg(&A, o_p, F64, 0, "p")) || !(bl = arg(&A, o_l, I64, 0, "labels")) ||
        !(bc = arg(&A, o_c, I64, 1, "counts")) || !(blo = arg(&A, o_lo, F64, 1, "lo")) ||
        !(bhi = arg(&A, o_hi, F64, 1, "hi")))
        goto fail;
    {
        Py_ssize_t n = bl->len / 8, k = bc->len / 8;
        if (bp->len != n * 24 || blo->len != k * 24 || bhi->len != k * 24) {
            PyErr_SetString(PyExc_ValueError, "cluster_bounds: array sizes do not agree");
            goto fail;
        }
        const double *p = (const double *)bp->buf;
        const int64_t *lab = (const int64_t *)bl->buf;
        int64_t *cnt = (int64_t *)bc->buf;
        double *lo = (double *)blo->buf, *hi = (double *)bhi->buf;
        for (Py_ssize_t i = 0; i < n; i++)
            if (lab[i] >= k) {
                PyErr_SetString(PyExc_ValueError, "cluster_bounds: a label beyond the clusters");
                goto fail;
            }
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t c = 0; c < k; c++) {
            cnt[c] = 0;
            for (int d = 0; d < 3; d++) { lo[3 * c + d] = INFINITY; hi[3 * c + d] = -INFINITY; }
        }
        for (Py_ssize_t i = 0; i < n; i++) {
            int64_t c = lab[i];
            if (c < 0) continue;
            cnt[c]++;
            for (int d = 0; d < 3; d++) {
                double v = p[3 * i + d];
                if (v < lo[3 * c + d]) lo[3 * c + d] = v;
                if (v > hi[3 * c + d]) hi[3 * c + d] = v;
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

/* splitmix64's finaliser: a bijection of 64-bit words (the numpy reference's _mix) */
static inline uint64_t mix64(uint64_t x) {
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
    return x ^ (x >> 31);
}

/* stream_draws(groups, counts, seed, first, out)
 * groups (n,) int64 in 0..k-1; counts (k,) int64 (the groups' sizes); out (n,) int64: item r of
 * the random stream of (seed, counts[g]) shifted right by 11 (53 random bits), where r = first +
 * the item's rank among its group's items (in order): mix(mix(seed ^ mix(size * G)) + r * G), G the
 * golden ratio's 64 bits. One pass, no sort (the resampling's keys, delis/clusters.py). */
PyObject *py_stream_draws(PyObject *self, PyObject *args) {
    PyObject *o_g, *o_c, *o_o;
    unsigned long long seed;
    long long first;
    Py_buffer *bg, *bc, *bo;
    int64_t *next = NULL;
    args_t A = {"stream_draws", 0};
    if (!PyArg_ParseTuple(args, "OOKLO", &o_g, &o_c, &seed, &first, &o_o)) return NULL;
    if (!(bg = arg(&A, o_g, I64, 0, "groups")) || !(bc = arg(&A, o_c, I64, 0, "counts")) ||
        !(bo = arg(&A, o_o, I64, 1, "out")))
        goto fail;
    {
        Py_ssize_t n = bg->len / 8, k = bc->len / 8;
        if (bo->len != n * 8) {
            PyErr_SetString(PyExc_ValueError, "stream_draws: array sizes do not agree");
            goto fail;
        }
        const int64_t *g = (const int64_t *)bg->buf, *cnt = (const int64_t *)bc->buf;
        int64_t *out = (int64_t *)bo->buf;
        for (Py_ssize_t i = 0; i < n; i++)
            if (g[i] < 0 || g[i] >= k) {
                PyErr_SetString(PyExc_ValueError, "stream_draws: a group outside 0..k-1");
                goto fail;
            }
        next = (int64_t *)calloc((size_t)(k > 0 ? k : 1), sizeof(int64_t));
        if (!next) { PyErr_NoMemory(); goto fail; }
        const uint64_t G = 0x9E3779B97F4A7C15ULL;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < n; i++) {
            uint64_t base = mix64((uint64_t)seed ^ mix64((uint64_t)cnt[g[i]] * G));
            uint64_t r = (uint64_t)(first + next[g[i]]++);
            out[i] = (int64_t)(mix64(base + r * G) >> 11);
        }
        Py_END_ALLOW_THREADS
    }
    free(next);
    release_args(&A);
    Py_RETURN_NONE;
fail:
    free(next);
    release_args(&A);
    return NULL;
}

/* cluster_means(p, labels, counts, out)
 * p (n, 3) float64; labels (n,) int64 in 0..k-1; counts (k,) int64 each cluster's points; out
 * (k, 3) float64: each cluster's mean, numpy's np.bincount(labels, weights=p[:, d]) (the sum over
 * its points in their order, from 0.0) / max(count, 1): the centroids of delis/clusters.py. */
PyObject *py_cluster_means(PyObject *self, PyObject *args) {
    PyObject *o_p, *o_l, *o_c, *o_o;
    Py_buffer *bp, *bl, *bc, *bo;
    args_t A = {"cluster_means", 0};
    if (!PyArg_ParseTuple(args, "OOOO", &o_p, &o_l, &o_c, &o_o)) return NULL;
    if (!(bp = arg(&A, o_p, F64, 0, "p")) || !(bl = arg(&A, o_l, I64, 0, "labels")) ||
        !(bc = arg(&A, o_c, I64, 0, "counts")) || !(bo = arg(&A, o_o, F64, 1, "out")))
        goto fail;
    {
        Py_ssize_t n = bl->len / 8, k = bc->len / 8;
        if (bp->len != n * 24 || bo->len != k * 24) {
            PyErr_SetString(PyExc_ValueError, "cluster_means: array sizes do not agree");
            goto fail;
        }
        const double *p = (const double *)bp->buf;
        const int64_t *lab = (const int64_t *)bl->buf, *cnt = (const int64_t *)bc->buf;
        double *out = (double *)bo->buf;
        for (Py_ssize_t i = 0; i < n; i++)
            if (lab[i] < 0 || lab[i] >= k) {
                PyErr_SetString(PyExc_ValueError, "cluster_means: a label outside 0..k-1");
                goto fail;
            }
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t q = 0; q < 3 * k; q++) out[q] = 0.0;
        for (Py_ssize_t i = 0; i < n; i++) {
            double *o = out + 3 * lab[i];
            o[0] += p[3 * i];
            o[1] += p[3 * i + 1];
            o[2] += p[3 * i + 2];
        }
        for (Py_ssize_t c = 0; c < k; c++) {
            double m = (double)(cnt[c] > 1 ? cnt[c] : 1);
            for (int d = 0; d < 3; d++) out[3 * c + d] /= m;
        }
        Py_END_ALLOW_THREADS
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}

/* cluster_rows(points, labels, q, lv)
 * The clustered points of delis/clusters.py in one pass: of points (n, >=3) float32 the rows
 * whose label (labels (n,) int32) is 0 or more, their x y z into q (n, 3) float64 and their label
 * into lv (n,) int64, in point order; returns how many. */
PyObject *py_cluster_rows(PyObject *self, PyObject *args) {
    PyObject *o_p, *o_l, *o_q, *o_v;
    args_t A = {"cluster_rows", 0};
    if (!PyArg_ParseTuple(args, "OOOO", &o_p, &o_l, &o_q, &o_v)) return NULL;
    Py_ssize_t n, c, m = 0;
    const float *p = point_rows(&A, o_p, &n, &c);
    Py_buffer *bl, *bq, *bv;
    if (!p || !(bl = arg(&A, o_l, I32, 0, "labels")) || !(bq = arg(&A, o_q, F64, 1, "q")) ||
        !(bv = arg(&A, o_v, I64, 1, "lv")))
        goto fail;
    if (bl->len != n * 4 || bq->len != n * 24 || bv->len != n * 8) {
        PyErr_SetString(PyExc_ValueError, "cluster_rows: array sizes do not agree");
        goto fail;
    }
    {
        const int32_t *lab = (const int32_t *)bl->buf;
        double *q = (double *)bq->buf;
        int64_t *lv = (int64_t *)bv->buf;
        for (Py_ssize_t i = 0; i < n; i++) {
            if (lab[i] < 0) continue;
            const float *r = p + i * c;
            q[3 * m] = r[0], q[3 * m + 1] = r[1], q[3 * m + 2] = r[2];
            lv[m++] = lab[i];
        }
    }
    release_args(&A);
    return PyLong_FromSsize_t(m);
fail:
    release_args(&A);
    return NULL;
}
