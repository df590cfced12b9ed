/* The buffer and argument glue of delis._native (see glue.h). */
#include "glue.h"

#include <string.h>

static const char *type_name(int type) {
    switch (type) {
    case F64: return "float64";
    case F32: return "float32";
    case I64: return "int64";
    case I32: return "int32";
    default: return "uint8 (or bool)";
    }
}

static Py_ssize_t type_size(int type) { return type == F32 || type == I32 ? 4 : type == U8 ? 1 : 8; }

/* Whether a buffer format (struct module syntax, one item) is `type` on this machine. */
static int format_is(const char *f, int type) {
    int native = 1;
    if (f == NULL) f = "B"; /* the buffer protocol's default: unsigned bytes */
    if (*f == '@') {
        f++;
    } else if (*f == '=' || *f == '<') {
#if PY_LITTLE_ENDIAN
        native = 0; /* standard sizes: 'l' is 4 bytes there */
        f++;
#else
        if (*f == '<') return 0;
        native = 0;
        f++;
#endif
    }
    if (f[0] == '\0' || f[1] != '\0') return 0;
    switch (type) {
    case F64: return f[0] == 'd';
    case F32: return f[0] == 'f';
    case I64: return f[0] == 'q' || (native && f[0] == 'l' && sizeof(long) == 8);
    case I32: return f[0] == 'i' || (!native && f[0] == 'l') || (native && f[0] == 'l' && sizeof(long) == 4);
    default: return f[0] == 'B' || f[0] == '?';
    }
}

Py_buffer *arg(args_t *a, PyObject *obj, int type, int writable, const char *name) {
    if (a->n >= GLUE_MAX_ARGS) {
        PyErr_Format(PyExc_SystemError, "%s: too many array arguments", a->fn);
        return NULL;
    }
    Py_buffer *v = &a->v[a->n];
    if (PyObject_GetBuffer(obj, v, PyBUF_STRIDES | PyBUF_FORMAT) < 0) {
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "%s: %s must be a %s array, not %.100s", a->fn, name, type_name(type),
                     Py_TYPE(obj)->tp_name);
        return NULL;
    }
    a->n++;
    if (v->itemsize != type_size(type) || !format_is(v->format, type)) {
        PyErr_Format(PyExc_TypeError, "%s: %s must be a %s array, got format '%s' (%zd-byte items)", a->fn, name,
                     type_name(type), v->format ? v->format : "B", v->itemsize);
        return NULL;
    }
    if (!PyBuffer_IsContiguous(v, 'C')) {
        PyErr_Format(PyExc_ValueError, "%s: %s must be C-contiguous (np.ascontiguousarray)", a->fn, name);
        return NULL;
    }
    if (writable && v->readonly) {
        PyErr_Format(PyExc_ValueError, "%s: %s must be writable (it is the output)", a->fn, name);
        return NULL;
    }
    return v;
}

/* The (n, c >= 3) float32 C-contiguous points of a call, their row count and columns in *n *c;
 * NULL with the error set (named after the kernel) otherwise. */
const float *point_rows(args_t *A, PyObject *o, Py_ssize_t *n, Py_ssize_t *c) {
    Py_buffer *b = arg(A, o, F32, 0, "points");
    if (!b) return NULL;
    if (b->ndim != 2 || b->shape[1] < 3) {
        PyErr_Format(PyExc_ValueError, "%s: points must be (n, >=3)", A->fn);
        return NULL;
    }
    *n = b->shape[0];
    *c = b->shape[1];
    return (const float *)b->buf;
}

void release_args(args_t *a) {
    for (int q = 0; q < a->n; q++) PyBuffer_Release(&a->v[q]);
    a->n = 0;
}

void group_slots(const int64_t *g, Py_ssize_t n, Py_ssize_t k, int64_t *start, int64_t *slot) {
    for (Py_ssize_t c = 0; c < k + 2; c++) start[c] = 0;
    for (Py_ssize_t i = 0; i < n; i++)
        if (g[i] >= 0 && g[i] < k) start[g[i] + 2]++;
    for (Py_ssize_t c = 0; c < k; c++) start[c + 2] += start[c + 1];
    for (Py_ssize_t i = 0; i < n; i++) slot[i] = (g[i] >= 0 && g[i] < k) ? start[g[i] + 1]++ : -1;
}
