/* The glue every kernel of the delis._native extension shares: arrays in through the buffer
 * protocol, checked for dtype (the format, not only the item size), C-contiguity and
 * writability, with errors that name the kernel and the argument; and the small helpers that
 * more than one domain uses (the union-find's find, the counting sort by group).
 *
 * A plain CPython extension (no numpy headers): importing it costs nothing measurable, which
 * matters when shell loops start `delis` once per scan. The kernels live by domain:
 * segment.c (the radius-graph union-finds, splinter absorption), ground.c (the sector ground,
 * and the scan's first passes: the mounting's sample, the finite check and shift, the crop),
 * boxes.c (the min-area box fit, the L-shape criterion), trees.c (the shape model's trees),
 * groups.c (the sort by group of the resampling, the clustered points' rows), context.c (the
 * clusters' scan context), angles.c (the azimuth and elevation bins of the ground and the
 * context, the ground's polar bins), net.c (the numpy PointNet's bias, ReLU and max-pool, the
 * shape features' moments); module.c holds the method table. Their numpy references are
 * delis/native/reference.py, or a *_numpy function beside the caller. */
#ifndef DELIS_NATIVE_GLUE_H
#define DELIS_NATIVE_GLUE_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* SIMD_CLONES before a hot loop's function: with GCC on x86-64 glibc, an AVX2 copy beside the
 * baseline one, chosen when the process starts (an ifunc), so that a loop the compiler vectorises
 * runs 4 doubles or 8 floats wide where the CPU can. Only the width changes: the same IEEE
 * operations in the same order (no FMA: -ffp-contract=off, and "avx2" does not enable it), so
 * both copies give the same bits. Elsewhere, the baseline copy alone. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__GLIBC__)
#define SIMD_CLONES __attribute__((target_clones("avx2", "default"), noinline))
#else
#define SIMD_CLONES
#endif

/* the dtypes a kernel argument can have */
enum { F64 = 'd', F32 = 'f', I64 = 'q', I32 = 'i', U8 = 'B' /* uint8 or bool */ };

/* PREFETCH(p): ask for the cache line of p ahead of a random read (GCC and clang; else nothing). */
#if defined(__GNUC__)
#define PREFETCH(p) __builtin_prefetch(p)
#else
#define PREFETCH(p) ((void)0)
#endif

#define GLUE_MAX_ARGS 16

/* The buffers of one call: arg() adds one, release_args() lets them all go. */
typedef struct {
    const char *fn; /* the kernel's name, for the errors */
    int n;
    Py_buffer v[GLUE_MAX_ARGS];
} args_t;

/* The buffer of obj, checked: a C-contiguous array of dtype `type` (writable where asked).
 * NULL with a TypeError (not an array, or the wrong dtype) or ValueError (not C-contiguous,
 * read-only) that names the kernel and the argument. */
Py_buffer *arg(args_t *a, PyObject *obj, int type, int writable, const char *name);
void release_args(args_t *a);
/* The (n, c >= 3) float32 C-contiguous points argument of a call (added with arg()); its rows and
 * columns in *n *c, or NULL with the error set. */
const float *point_rows(args_t *a, PyObject *obj, Py_ssize_t *n, Py_ssize_t *c);

/* The root of i, compressing the path on the way. */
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

/* A stable counting sort by group: slot (n,) gets each item's place (-1 for an item outside
 * 0..k-1), and start (k + 2,) the groups' ranges: group c's items take slots start[c] to
 * start[c + 1] - 1. */
void group_slots(const int64_t *g, Py_ssize_t n, Py_ssize_t k, int64_t *start, int64_t *slot);

/* DEFINE_SORT(name, type, less): `static void name(type *a, type *tmp, size_t n)` sorts a[0..n)
 * by less(const type *, const type *), with tmp (n / 2 + 1 items) as scratch: a merge sort with an
 * insertion sort below 16 items, the comparison inlined (qsort's call per comparison was a third
 * of the box fit's and the resampling's time). Stable; the kernels' keys end in the index, so
 * every order is total and any correct sort gives qsort's result. */
#define DEFINE_SORT(name, type, less)                                                                 \
    static void name##_rec(type *a, type *tmp, size_t n) {                                            \
        if (n <= 16) {                                                                                \
            for (size_t i = 1; i < n; i++) {                                                          \
                type v = a[i];                                                                        \
                size_t j = i;                                                                         \
                while (j > 0 && less(&v, &a[j - 1])) { a[j] = a[j - 1]; j--; }                         \
                a[j] = v;                                                                             \
            }                                                                                         \
            return;                                                                                   \
        }                                                                                             \
        size_t h = n / 2;                                                                             \
        name##_rec(a, tmp, h);                                                                        \
        name##_rec(a + h, tmp, n - h);                                                                \
        if (!less(&a[h], &a[h - 1])) return; /* already in order */                                   \
        memcpy(tmp, a, h * sizeof(type));                                                             \
        size_t i = 0, j = h, o = 0;                                                                   \
        while (i < h && j < n) a[o++] = less(&a[j], &tmp[i]) ? a[j++] : tmp[i++];                     \
        while (i < h) a[o++] = tmp[i++];                                                              \
    }                                                                                                 \
    static void name(type *a, type *tmp, size_t n) { name##_rec(a, tmp, n); }

/* the kernels (METH_VARARGS), by file */
PyObject *py_union_find(PyObject *self, PyObject *args);         /* segment.c */
PyObject *py_union_find_scaled(PyObject *self, PyObject *args);  /* segment.c */
PyObject *py_absorb(PyObject *self, PyObject *args);             /* segment.c */
PyObject *py_component_labels(PyObject *self, PyObject *args);   /* segment.c */
PyObject *py_cell_sort(PyObject *self, PyObject *args);          /* segment.c */
PyObject *py_adaptive_cells(PyObject *self, PyObject *args);     /* segment.c */
PyObject *py_ground_sums(PyObject *self, PyObject *args);        /* ground.c */
PyObject *py_ground_heights(PyObject *self, PyObject *args);     /* ground.c */
PyObject *py_ground_walk(PyObject *self, PyObject *args);        /* ground.c */
PyObject *py_mount_sample(PyObject *self, PyObject *args);       /* ground.c */
PyObject *py_finite_shift(PyObject *self, PyObject *args);       /* ground.c */
PyObject *py_crop_rows(PyObject *self, PyObject *args);         /* ground.c */
PyObject *py_xyz_columns(PyObject *self, PyObject *args);       /* ground.c */
PyObject *py_fit_boxes_labels(PyObject *self, PyObject *args);   /* boxes.c */
PyObject *py_lshape_scores(PyObject *self, PyObject *args);      /* boxes.c */
PyObject *py_tree_raw(PyObject *self, PyObject *args);           /* trees.c */
PyObject *py_lexsort_groups(PyObject *self, PyObject *args);     /* groups.c */
PyObject *py_cluster_bounds(PyObject *self, PyObject *args);     /* groups.c */
PyObject *py_cluster_means(PyObject *self, PyObject *args);      /* groups.c */
PyObject *py_cluster_rows(PyObject *self, PyObject *args);       /* groups.c */
PyObject *py_stream_draws(PyObject *self, PyObject *args);       /* groups.c */
PyObject *py_context_sums(PyObject *self, PyObject *args);       /* context.c */
PyObject *py_context_rings(PyObject *self, PyObject *args);      /* context.c */
PyObject *py_window_sums(PyObject *self, PyObject *args);        /* context.c */
PyObject *py_context_points(PyObject *self, PyObject *args);     /* context.c */
PyObject *py_ground_sample(PyObject *self, PyObject *args);      /* context.c */
PyObject *py_azimuth_bins(PyObject *self, PyObject *args);       /* angles.c */
PyObject *py_elevation_rows(PyObject *self, PyObject *args);     /* angles.c */
PyObject *py_polar_bins(PyObject *self, PyObject *args);         /* angles.c */
PyObject *py_bias_relu(PyObject *self, PyObject *args);          /* net.c */
PyObject *py_max_pool(PyObject *self, PyObject *args);           /* net.c */
PyObject *py_shape_moments(PyObject *self, PyObject *args);      /* net.c */
PyObject *py_centre_points(PyObject *self, PyObject *args);      /* net.c */
PyObject *py_bev_extents(PyObject *self, PyObject *args);        /* net.c */

#endif
