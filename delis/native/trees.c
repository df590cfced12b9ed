/* The shape model's gradient-boosted trees (delis/classify/shape.py), for delis._native. */
#include "glue.h"

/* tree_raw(X, feature, threshold, left, right, missing_left, is_leaf, value, roots, tree_class, out)
 * Gradient-boosted trees (scikit-learn's HistGradientBoosting layout, exported by
 * delis/classify/shape.py): X (k, f) float64; per node (all trees' nodes in one table): feature
 * int64, threshold float64 (x <= threshold goes left; NaN goes left where missing_left), left,
 * right int64 (node indices into the table), is_leaf uint8, value float64; roots (t,) int64 the
 * root node of each tree, tree_class (t,) int64 the output column it adds to; out (k, c) float64
 * (holding the baseline) gets every tree's leaf value added. */
typedef struct {
    double thr;
    int32_t feat, left, right;
    uint16_t flags; /* 1: leaf, 2: NaN goes left */
} tnode_t;

#define ROWS 8

PyObject *py_tree_raw(PyObject *self, PyObject *args) {
    PyObject *o[11];
    Py_buffer *b[11];
    args_t A = {"tree_raw", 0};
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6], &o[7], &o[8], &o[9],
                          &o[10]))
        return NULL;
    static const int type[11] = {F64, I64, F64, I64, I64, U8, U8, F64, I64, I64, F64};
    static const char *name[11] = {"X", "feature", "threshold", "left", "right", "missing_left", "is_leaf", "value",
                                   "roots", "tree_class", "out"};
    for (int q = 0; q < 11; q++)
        if (!(b[q] = arg(&A, o[q], type[q], q == 10, name[q]))) goto fail;
    {
        const double *X = (const double *)b[0]->buf;
        const int64_t *feat = (const int64_t *)b[1]->buf;
        const double *thr = (const double *)b[2]->buf;
        const int64_t *left = (const int64_t *)b[3]->buf, *right = (const int64_t *)b[4]->buf;
        const uint8_t *mleft = (const uint8_t *)b[5]->buf, *leaf = (const uint8_t *)b[6]->buf;
        const double *val = (const double *)b[7]->buf;
        const int64_t *roots = (const int64_t *)b[8]->buf, *tcls = (const int64_t *)b[9]->buf;
        double *out = (double *)b[10]->buf;
        Py_ssize_t nn = b[1]->len / 8, nt = b[8]->len / 8;
        if (b[2]->len != nn * 8 || b[3]->len != nn * 8 || b[4]->len != nn * 8 || b[5]->len != nn ||
            b[6]->len != nn || b[7]->len != nn * 8 || b[9]->len != nt * 8 || b[0]->ndim != 2 ||
            b[10]->ndim != 2 || b[0]->shape[0] != b[10]->shape[0]) {
            PyErr_SetString(PyExc_ValueError, "tree_raw: array sizes do not agree");
            goto fail;
        }
        Py_ssize_t k = b[0]->shape[0], nf = b[0]->shape[1], nc = b[10]->shape[1];
        if (nn >= ((Py_ssize_t)1 << 31)) {
            PyErr_SetString(PyExc_ValueError, "tree_raw: more than 2^31 nodes");
            goto fail;
        }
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
        /* One node in one place (24 bytes, where seven arrays cost seven loads a step): a leaf's
         * children are itself, so a row that reached its leaf stays there. */
        tnode_t *nodes = (tnode_t *)malloc(sizeof(tnode_t) * (size_t)(nn > 0 ? nn : 1));
        if (!nodes) { PyErr_NoMemory(); goto fail; }
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t j = 0; j < nn; j++) {
            tnode_t *d = nodes + j;
            d->thr = thr[j];
            d->feat = leaf[j] ? 0 : (int32_t)feat[j];
            d->left = leaf[j] ? (int32_t)j : (int32_t)left[j];
            d->right = leaf[j] ? (int32_t)j : (int32_t)right[j];
            d->flags = (uint16_t)((leaf[j] ? 1 : 0) | (mleft[j] ? 2 : 0));
        }
        /* Tree by tree (one tree's nodes stay in the cache while every row walks it), ROWS rows at a
         * time: their walks are independent, so their loads overlap instead of waiting on each other.
         * Every row still adds the trees' leaf values in tree order: the same sums to the bit. */
        for (Py_ssize_t t = 0; t < nt; t++) {
            int32_t root = (int32_t)roots[t];
            int64_t c = tcls[t];
            for (Py_ssize_t r0 = 0; r0 < k; r0 += ROWS) {
                int nr = k - r0 < ROWS ? (int)(k - r0) : ROWS;
                int32_t j[ROWS];
                const double *x[ROWS];
                static const double none = 0.0; /* a leaf reads feature 0: there is none without features */
                for (int q = 0; q < ROWS; q++) {
                    j[q] = root;
                    x[q] = nf ? X + (r0 + (q < nr ? q : 0)) * nf : &none;
                }
                for (;;) {
                    int walking = 0;
                    for (int q = 0; q < ROWS; q++) {
                        const tnode_t *d = nodes + j[q];
                        double v = x[q][d->feat];
                        int go_left = (v != v) ? (d->flags >> 1) & 1 : v <= d->thr;
                        walking |= !(d->flags & 1);
                        j[q] = go_left ? d->left : d->right;
                    }
                    if (!walking) break;
                }
                for (int q = 0; q < nr; q++) out[(r0 + q) * nc + c] += val[j[q]];
            }
        }
        Py_END_ALLOW_THREADS
        free(nodes);
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}
