/* The delis._native extension: its method table (the kernels are in segment.c, ground.c,
 * boxes.c, trees.c, groups.c, context.c, angles.c and net.c; the glue in glue.c). */
#include "glue.h"

#if defined(__GLIBC__)
#include <malloc.h>
#endif

/* keep_heap(mmap_threshold, trim_threshold) -> bool
 * glibc's malloc gives a block of over 128 KiB (at first; the bound grows) its own mapping and
 * returns it to the system when freed, so every array of a scan faults its pages in anew, and
 * frees the heap's top beyond 128 KiB. With the bounds raised, freed memory stays in the process
 * for the next scan. False (nothing done) without glibc. */
static PyObject *py_keep_heap(PyObject *self, PyObject *args) {
    Py_ssize_t mmap_threshold, trim_threshold;
    if (!PyArg_ParseTuple(args, "nn", &mmap_threshold, &trim_threshold)) return NULL;
#if defined(__GLIBC__)
    if (mmap_threshold <= 0 || trim_threshold <= 0 || mmap_threshold > INT32_MAX || trim_threshold > INT32_MAX) {
        PyErr_SetString(PyExc_ValueError, "keep_heap: the bounds must be positive ints");
        return NULL;
    }
    if (mallopt(M_MMAP_THRESHOLD, (int)mmap_threshold) && mallopt(M_TRIM_THRESHOLD, (int)trim_threshold))
        Py_RETURN_TRUE;
#endif
    Py_RETURN_FALSE;
}

static PyMethodDef methods[] = {
    {"keep_heap", py_keep_heap, METH_VARARGS, "Keep freed memory in the process (glibc's malloc; see delis/heap.py)."},
    {"union_find", py_union_find, METH_VARARGS, "Radius-graph union-find over clique cells (see radius_graph.py)."},
    {"union_find_scaled", py_union_find_scaled, METH_VARARGS,
     "Radius-graph union-find with a reach per point (see delis/segment/adaptive.py)."},
    {"component_labels", py_component_labels, METH_VARARGS,
     "The adaptive graph's components from its bands and strips, numbered (see delis/segment/adaptive.py)."},
    {"absorb_fragments", py_absorb, METH_VARARGS,
     "Join clusters of few points to their nearest cluster (see delis/segment/adaptive.py)."},
    {"cell_sort", py_cell_sort, METH_VARARGS, "Grid cells of points, and the points sorted by cell (see adaptive.py)."},
    {"adaptive_cells", py_adaptive_cells, METH_VARARGS,
     "The adaptive graph's scaled points, reaches and cells, in cell order (see adaptive.py)."},
    {"ground_seed_sums", py_ground_sums, METH_VARARGS,
     "Per-bin sums over the ground seeds of delis/ground.py's sector planes."},
    {"ground_heights", py_ground_heights, METH_VARARGS, "Ground mask from per-bin planes (delis/ground.py)."},
    {"ground_walk", py_ground_walk, METH_VARARGS, "The sector planes' walk outward, ring by ring (delis/ground.py)."},
    {"mount_sample", py_mount_sample, METH_VARARGS, "The counts and road heights of the mounting's sample (delis/ground.py)."},
    {"finite_shift", py_finite_shift, METH_VARARGS, "The finite points of a scan, and the scan shifted in z (delis/pipeline.py)."},
    {"xyz_columns", py_xyz_columns, METH_VARARGS, "The x, y and z columns of points, in one pass (delis/ground.py)."},
    {"crop_rows", py_crop_rows, METH_VARARGS, "The range crop's kept points, as the segmenter's float64 rows (delis/crop.py)."},
    {"lexsort_groups", py_lexsort_groups, METH_VARARGS, "Indices sorted by group, then key (numpy's lexsort)."},
    {"cluster_means", py_cluster_means, METH_VARARGS, "Per-cluster means, numpy's bincount sums (see delis/clusters.py)."},
    {"cluster_rows", py_cluster_rows, METH_VARARGS, "The clustered points of a scan as float64 rows (delis/clusters.py)."},
    {"cluster_bounds", py_cluster_bounds, METH_VARARGS, "Points and coordinate bounds per cluster (see delis/segment)."},
    {"stream_draws", py_stream_draws, METH_VARARGS, "Per-group random streams of the resampling (see delis/clusters.py)."},
    {"tree_raw", py_tree_raw, METH_VARARGS, "Raw scores of gradient-boosted trees (see delis/classify/shape.py)."},
    {"fit_boxes", py_fit_boxes_labels, METH_VARARGS, "Min-area BEV boxes of labelled clusters (see delis/geometry.py)."},
    {"lshape_scores", py_lshape_scores, METH_VARARGS, "The L-shape search's criterion per heading (see delis/boxes.py)."},
    {"context_sums", py_context_sums, METH_VARARGS, "Range image and per-cluster sums of the scan context (delis/context.py)."},
    {"window_sums", py_window_sums, METH_VARARGS, "Summed-area window sums of the local ground (delis/context.py)."},
    {"context_points", py_context_points, METH_VARARGS, "The range image's points of a scan (delis/context.py)."},
    {"ground_sample", py_ground_sample, METH_VARARGS, "Every k-th finite ground point of a scan (delis/context.py)."},
    {"context_rings", py_context_rings, METH_VARARGS, "Rings and their occlusion of the scan context (delis/context.py)."},
    {"azimuth_bins", py_azimuth_bins, METH_VARARGS, "Azimuth bins of points, edge cases flagged (see delis/angles.py)."},
    {"elevation_rows", py_elevation_rows, METH_VARARGS, "Elevation rows of points, edge cases flagged (see delis/angles.py)."},
    {"polar_bins", py_polar_bins, METH_VARARGS, "The ground's polar bins of points, edge cases flagged (delis/ground.py)."},
    {"bias_relu", py_bias_relu, METH_VARARGS, "x = np.maximum(x + b, 0) in place (see delis/classify/numpy_net.py)."},
    {"max_pool", py_max_pool, METH_VARARGS, "The max over each group of rows (see delis/classify/numpy_net.py)."},
    {"centre_points", py_centre_points, METH_VARARGS,
     "Resampled clusters centred and scaled, with their radius and BEV moment sums (see delis/sample.py)."},
    {"bev_extents", py_bev_extents, METH_VARARGS, "Extents of centred clusters along and across an axis (see delis/sample.py)."},
    {"shape_moments", py_shape_moments, METH_VARARGS,
     "Centred points and their moment sums per cluster (see delis/classify/shape.py)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_native", "delis compiled kernels", -1, methods};

PyMODINIT_FUNC PyInit__native(void) { return PyModule_Create(&module); }
