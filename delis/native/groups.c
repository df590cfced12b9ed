/* The sort by group of the resampling (delis/clusters.py), for delis._native. */
#include "glue.h"

typedef struct { double r; int64_t i; } rkey_t;

static inline int less_key(const rkey_t *p, const rkey_t *q) {
    return p->r != q->r ? p->r < q->r : p->i < q->i;
}
DEFINE_SORT(sort_keys, rkey_t, less_key)

/* lexsort_groups(groups, keys, k, order)
 * groups (n,) int64 in 0..k-1; keys (n,) float64 (no NaN); order (n,) int64 output: the indices
 * sorted by group, then key, then index: numpy's lexsort((keys, groups)), as a counting sort by
 * group and one small sort per group (delis/clusters.py's resampling). */
PyObject *py_lexsort_groups(PyObject *self, PyObject *args) {
    PyObject *o_g, *o_k, *o_o;
    Py_ssize_t k;
    Py_buffer *bg, *bk, *bo;
    args_t A = {"lexsort_groups", 0};
    if (!PyArg_ParseTuple(args, "OOnO", &o_g, &o_k, &k, &o_o)) return NULL;
    if (!(bg = arg(&A, o_g, I64, 0, "groups")) || !(bk = arg(&A, o_k, F64, 0, "keys")) ||
        !(bo = arg(&A, o_o, I64, 1, "order")))
        goto fail;
    {
        const int64_t *g = (const int64_t *)bg->buf;
        const double *key = (const double *)bk->buf;
        int64_t *order = (int64_t *)bo->buf;
        Py_ssize_t n = bg->len / 8;
        if (k < 0 || bk->len != n * 8 || bo->len != n * 8) {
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
        for (Py_ssize_t c = 0; c < k; c++) sort_keys(t + start[c], tmp, (size_t)(start[c + 1] - start[c]));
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
