/* The sector ground's kernels of delis._native (delis/ground.py): per-bin seed sums, the walk
 * outward and the ground mask from the planes; and the scan's first passes over its (n, >=3)
 * float32 points: the mounting's sample, the finite check with the shifted copy
 * (delis/pipeline.py), the range crop into the segmenter's rows (delis/crop.py), the columns. */
#include "glue.h"

/* ground_seed_sums(x, y, z, bins, nb, n_lowest, seed_band, sums)
 * x, y, z (n,) float32; bins (n,) int64 in 0..nb-1; sums (nb, 9) float64 output: per bin, over
 * its seeds (the points below the mean z of its n_lowest lowest points + seed_band), the count and
 * the sums of x, y, z, x*x, x*y, y*y, x*z, y*z (products in float32, sums in float64, in point
 * order), the least-squares plane's normal equations (see delis/ground.py). The arithmetic is
 * numpy's, step by step, so that the planes are the same to the last bit. */
PyObject *py_ground_sums(PyObject *self, PyObject *args) {
    PyObject *o_x, *o_y, *o_z, *o_b, *o_s;
    Py_ssize_t nb, k;
    double band;
    Py_buffer *bx, *by, *bz, *bb, *bs;
    args_t A = {"ground_seed_sums", 0};
    if (!PyArg_ParseTuple(args, "OOOOnndO", &o_x, &o_y, &o_z, &o_b, &nb, &k, &band, &o_s)) return NULL;
    if (!(bx = arg(&A, o_x, F32, 0, "x")) || !(by = arg(&A, o_y, F32, 0, "y")) || !(bz = arg(&A, o_z, F32, 0, "z")) ||
        !(bb = arg(&A, o_b, I64, 0, "bins")) || !(bs = arg(&A, o_s, F64, 1, "sums")))
        goto fail;
    {
        const float *x = (const float *)bx->buf, *y = (const float *)by->buf, *z = (const float *)bz->buf;
        const int64_t *b = (const int64_t *)bb->buf;
        double *sums = (double *)bs->buf;
        Py_ssize_t n = bz->len / 4;
        if (bx->len != n * 4 || by->len != n * 4 || bb->len != n * 8 || nb < 1 ||
            bs->len != nb * 72 || k < 1) {
            PyErr_SetString(PyExc_ValueError, "ground_seed_sums: array sizes do not agree");
            goto fail;
        }
        for (Py_ssize_t i = 0; i < n; i++)
            if (b[i] < 0 || b[i] >= nb) {
                PyErr_SetString(PyExc_ValueError, "ground_seed_sums: a bin is outside 0..nb-1");
                goto fail;
            }
        float *low = (float *)malloc(sizeof(float) * (size_t)nb * (size_t)k); /* each bin's k lowest, ascending */
        int64_t *cnt = (int64_t *)calloc((size_t)nb, sizeof(int64_t));
        double *lpr = (double *)malloc(sizeof(double) * (size_t)nb);
        if (!low || !cnt || !lpr) { free(low); free(cnt); free(lpr); PyErr_NoMemory(); goto fail; }
        Py_BEGIN_ALLOW_THREADS
        int finite = 1;
        for (Py_ssize_t i = 0; i < n; i++) finite &= isfinite(z[i]) != 0;
        if (finite) {
            /* Each bin's k lowest, ascending, padded with inf: v goes in by min and max alone
             * (l[j] becomes min(l[j], max(l[j - 1], v)), l[0] min(l[0], v)), with no branch on
             * where it lands. The same k lowest as the insertion below, in the same order. */
            for (Py_ssize_t q = 0; q < nb * k; q++) low[q] = INFINITY;
            for (Py_ssize_t i = 0; i < n; i++) {
                int64_t c = b[i];
                float v = z[i], *l = low + c * k;
                cnt[c]++;
                if (!(v < l[k - 1])) continue;
                for (int64_t j = k - 1; j > 0; j--) {
                    float a = l[j - 1] > v ? l[j - 1] : v;
                    l[j] = l[j] < a ? l[j] : a;
                }
                l[0] = l[0] < v ? l[0] : v;
            }
        } else {
            for (Py_ssize_t i = 0; i < n; i++) {
                int64_t c = b[i];
                float v = z[i], *l = low + c * k;
                int64_t m = cnt[c] < k ? cnt[c] : k;
                cnt[c]++;
                if (m == k && !(v < l[k - 1])) continue;
                int64_t j = m == k ? k - 1 : m; /* insertion into the sorted run */
                while (j > 0 && l[j - 1] > v) { l[j] = l[j - 1]; j--; }
                l[j] = v;
            }
        }
        for (Py_ssize_t c = 0; c < nb; c++) {
            int64_t m = cnt[c] < k ? cnt[c] : k;
            double s = 0.0;
            for (int64_t j = 0; j < m; j++) s += (double)low[c * k + j];
            lpr[c] = s / (double)(m > 1 ? m : 1);
        }
        for (Py_ssize_t q = 0; q < nb * 9; q++) sums[q] = 0.0;
        for (Py_ssize_t i = 0; i < n; i++) {
            int64_t c = b[i];
            if (!((double)z[i] < lpr[c] + band)) continue;
            float xi = x[i], yi = y[i], zi = z[i];
            float xx = xi * xi, xy = xi * yi, yy = yi * yi, xz = xi * zi, yz = yi * zi;
            double *o = sums + 9 * c;
            o[0] += 1.0; o[1] += (double)xi; o[2] += (double)yi; o[3] += (double)zi;
            o[4] += (double)xx; o[5] += (double)xy; o[6] += (double)yy; o[7] += (double)xz; o[8] += (double)yz;
        }
        Py_END_ALLOW_THREADS
        free(low); free(cnt); free(lpr);
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}

/* ground_heights(x, y, z, bins, coef, use_plane, flat, distance, out)
 * out (n,) uint8: 1 where the point lies less than `distance` above its bin's ground: the plane
 * coef (nb, 3) float64 (z = a x + b y + c) where use_plane (nb,) uint8, else the flat height
 * flat (nb,) float64. numpy's arithmetic (float64, left to right). */
PyObject *py_ground_heights(PyObject *self, PyObject *args) {
    PyObject *o_x, *o_y, *o_z, *o_b, *o_c, *o_u, *o_f, *o_out;
    double dist;
    Py_buffer *bx, *by, *bz, *bb, *bc, *bu, *bf, *bo;
    args_t A = {"ground_heights", 0};
    if (!PyArg_ParseTuple(args, "OOOOOOOdO", &o_x, &o_y, &o_z, &o_b, &o_c, &o_u, &o_f, &dist, &o_out)) return NULL;
    if (!(bx = arg(&A, o_x, F32, 0, "x")) || !(by = arg(&A, o_y, F32, 0, "y")) || !(bz = arg(&A, o_z, F32, 0, "z")) ||
        !(bb = arg(&A, o_b, I64, 0, "bins")) || !(bc = arg(&A, o_c, F64, 0, "coef")) ||
        !(bu = arg(&A, o_u, U8, 0, "use_plane")) ||
        !(bf = arg(&A, o_f, F64, 0, "flat")) || !(bo = arg(&A, o_out, U8, 1, "out")))
        goto fail;
    {
        const float *x = (const float *)bx->buf, *y = (const float *)by->buf, *z = (const float *)bz->buf;
        const int64_t *b = (const int64_t *)bb->buf;
        const double *coef = (const double *)bc->buf, *flat = (const double *)bf->buf;
        const uint8_t *use = (const uint8_t *)bu->buf;
        uint8_t *out = (uint8_t *)bo->buf;
        Py_ssize_t n = bz->len / 4, nb = bf->len / 8;
        if (bx->len != n * 4 || by->len != n * 4 || bb->len != n * 8 || bo->len != n ||
            bc->len != nb * 24 || bu->len != nb) {
            PyErr_SetString(PyExc_ValueError, "ground_heights: array sizes do not agree");
            goto fail;
        }
        for (Py_ssize_t i = 0; i < n; i++)
            if (b[i] < 0 || b[i] >= nb) {
                PyErr_SetString(PyExc_ValueError, "ground_heights: a bin is outside 0..nb-1");
                goto fail;
            }
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < n; i++) {
            int64_t c = b[i];
            double h;
            if (use[c]) {
                const double *cf = coef + 3 * c;
                volatile double ax = cf[0] * (double)x[i], by_ = cf[1] * (double)y[i]; /* no fused multiply-add */
                h = (double)z[i] - ((ax + by_) + cf[2]);
            } else {
                h = (double)z[i] - flat[c];
            }
            out[i] = h < dist;
        }
        Py_END_ALLOW_THREADS
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}

/* ground_walk(plane_h, good, thr, ref0, use_plane, flat)
 * The walk outward of delis/ground.py's sector planes, every sector at once: plane_h (nb,) float64
 * the height of each bin's plane at its middle, good (nb,) uint8 (enough seeds and a slope within
 * bounds), thr (n_rings,) float64 the step each ring allows; nb = n_rings * n_sectors, ring-major.
 * ref starts at ref0 in every sector; per ring, a good bin whose plane lies within thr of ref is
 * used (use_plane 1) and becomes the next ring's ref; flat (nb,) float64 gets the ref each bin saw.
 * numpy's comparisons: abs(plane_h - ref) <= thr, False for NaN. */
PyObject *py_ground_walk(PyObject *self, PyObject *args) {
    PyObject *o_h, *o_g, *o_t, *o_u, *o_f;
    double ref0;
    Py_buffer *bh, *bg, *bt, *bu, *bf;
    args_t A = {"ground_walk", 0};
    if (!PyArg_ParseTuple(args, "OOOdOO", &o_h, &o_g, &o_t, &ref0, &o_u, &o_f)) return NULL;
    if (!(bh = arg(&A, o_h, F64, 0, "plane_h")) || !(bg = arg(&A, o_g, U8, 0, "good")) ||
        !(bt = arg(&A, o_t, F64, 0, "thr")) || !(bu = arg(&A, o_u, U8, 1, "use_plane")) ||
        !(bf = arg(&A, o_f, F64, 1, "flat")))
        goto fail;
    {
        const double *h = (const double *)bh->buf, *thr = (const double *)bt->buf;
        const uint8_t *good = (const uint8_t *)bg->buf;
        uint8_t *use = (uint8_t *)bu->buf;
        double *flat = (double *)bf->buf;
        Py_ssize_t nb = bh->len / 8, nr = bt->len / 8;
        if (nr <= 0 || nb % nr || bg->len != nb || bu->len != nb || bf->len != nb * 8) {
            PyErr_SetString(PyExc_ValueError, "ground_walk: array sizes do not agree");
            goto fail;
        }
        Py_ssize_t ns = nb / nr;
        double *ref = (double *)malloc(sizeof(double) * (size_t)(ns > 0 ? ns : 1));
        if (!ref) { PyErr_NoMemory(); goto fail; }
        for (Py_ssize_t s = 0; s < ns; s++) ref[s] = ref0;
        for (Py_ssize_t k = 0; k < nr; k++)
            for (Py_ssize_t s = 0; s < ns; s++) {
                Py_ssize_t i = k * ns + s;
                int ok = good[i] && fabs(h[i] - ref[s]) <= thr[k];
                use[i] = (uint8_t)ok;
                flat[i] = ref[s];
                if (ok) ref[s] = h[i];
            }
        free(ref);
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}

/* mount_sample(points, step, max_range, lo, hi, zz)
 * The counts and heights delis/ground.py's mounting takes from every step-th point of points
 * (n, >=3) float32, in float32 as numpy computes them: r2 = x x + y y, d2 = r2 + z z; returns
 * (the finite d2, r2 > max_range^2, d2 < 1, the kept) and writes into zz (>= n / step + 1,)
 * float32, in point order, the z of those kept: lo^2 <= r2 <= hi^2 and |z| <= 50 (the bounds
 * rounded to float32, as numpy compares a float32 array with a Python float). */
PyObject *py_mount_sample(PyObject *self, PyObject *args) {
    PyObject *o_p, *o_z;
    Py_ssize_t step;
    double max_range, lo, hi;
    args_t A = {"mount_sample", 0};
    if (!PyArg_ParseTuple(args, "OndddO", &o_p, &step, &max_range, &lo, &hi, &o_z)) return NULL;
    Py_ssize_t n, c, nf = 0, far = 0, near = 0, m = 0;
    const float *p = point_rows(&A, o_p, &n, &c);
    Py_buffer *bz;
    if (!p || !(bz = arg(&A, o_z, F32, 1, "zz"))) goto fail;
    if (step <= 0 || bz->len / 4 < (n + step - 1) / step) {
        PyErr_SetString(PyExc_ValueError, "mount_sample: step must be positive and zz hold a point in step");
        goto fail;
    }
    {
        float *zz = (float *)bz->buf;
        const float mr2 = (float)(max_range * max_range), lo2 = (float)(lo * lo), hi2 = (float)(hi * hi);
        for (Py_ssize_t i = 0; i < n; i += step) {
            const float *q = p + i * c;
            float x = q[0], y = q[1], z = q[2];
            float r2 = x * x + y * y, d2 = r2 + z * z;
            nf += isfinite(d2) ? 1 : 0;
            far += r2 > mr2;
            near += d2 < 1.0f;
            if (r2 >= lo2 && r2 <= hi2 && fabsf(z) <= 50.0f) zz[m++] = z;
        }
    }
    release_args(&A);
    return Py_BuildValue("nnnn", nf, far, near, m);
fail:
    release_args(&A);
    return NULL;
}

/* finite_shift(points, reach, dz, finite, shifted)
 * One pass over points (n, >=3) float32: finite (n,) uint8 1 where |x|, |y| and |z| are at most
 * reach (rounded to float32; NaN fails), and, where shifted is not None, shifted (n, c) float32
 * the points with z + dz in float32 (numpy's shifted[:, 2] += dz for a Python float dz). Returns
 * the count of the others. */
PyObject *py_finite_shift(PyObject *self, PyObject *args) {
    PyObject *o_p, *o_f, *o_s;
    double reach, dz;
    args_t A = {"finite_shift", 0};
    if (!PyArg_ParseTuple(args, "OddOO", &o_p, &reach, &dz, &o_f, &o_s)) return NULL;
    Py_ssize_t n, c, bad = 0;
    const float *p = point_rows(&A, o_p, &n, &c);
    Py_buffer *bf, *bs = NULL;
    if (!p || !(bf = arg(&A, o_f, U8, 1, "finite")) || (o_s != Py_None && !(bs = arg(&A, o_s, F32, 1, "shifted"))))
        goto fail;
    if (bf->len != n || (bs && bs->len != n * c * 4)) {
        PyErr_SetString(PyExc_ValueError, "finite_shift: array sizes do not agree");
        goto fail;
    }
    {
        uint8_t *fin = (uint8_t *)bf->buf;
        const float r = (float)reach, d = (float)dz;
        if (bs) {
            float *s = (float *)bs->buf;
            memcpy(s, p, (size_t)(n * c) * sizeof(float));
            for (Py_ssize_t i = 0; i < n; i++) s[i * c + 2] += d;
        }
        for (Py_ssize_t i = 0; i < n; i++) {
            const float *q = p + i * c;
            int ok = (fabsf(q[0]) <= r) & (fabsf(q[1]) <= r) & (fabsf(q[2]) <= r);
            fin[i] = (uint8_t)ok;
            bad += !ok;
        }
    }
    release_args(&A);
    return PyLong_FromSsize_t(bad);
fail:
    release_args(&A);
    return NULL;
}

/* crop_rows(points, drop, min_r2, max_r2, min_z, max_z, kept, xyz)
 * delis/crop.py's range crop and the segmenter's input in one pass over points (n, >=3) float32:
 * a point is kept where drop (n,) uint8 is 0 and min_r2 <= x x + y y <= max_r2, min_z <= z <=
 * max_z, in float32 as numpy compares a float32 array with Python floats (the bounds rounded to
 * float32). Writes the kept points' indices into kept (n,) int64 and their x y z into xyz (n, 3)
 * float64, in point order; returns how many. */
PyObject *py_crop_rows(PyObject *self, PyObject *args) {
    PyObject *o_p, *o_d, *o_k, *o_x;
    double r0, r1, z0, z1;
    args_t A = {"crop_rows", 0};
    if (!PyArg_ParseTuple(args, "OOddddOO", &o_p, &o_d, &r0, &r1, &z0, &z1, &o_k, &o_x)) return NULL;
    Py_ssize_t n, c, m = 0;
    const float *p = point_rows(&A, o_p, &n, &c);
    Py_buffer *bd, *bk, *bx;
    if (!p || !(bd = arg(&A, o_d, U8, 0, "drop")) || !(bk = arg(&A, o_k, I64, 1, "kept")) ||
        !(bx = arg(&A, o_x, F64, 1, "xyz")))
        goto fail;
    if (bd->len != n || bk->len != n * 8 || bx->len != n * 24) {
        PyErr_SetString(PyExc_ValueError, "crop_rows: array sizes do not agree");
        goto fail;
    }
    {
        const uint8_t *drop = (const uint8_t *)bd->buf;
        int64_t *kept = (int64_t *)bk->buf;
        double *xyz = (double *)bx->buf;
        const float lo = (float)r0, hi = (float)r1, zl = (float)z0, zh = (float)z1;
        for (Py_ssize_t i = 0; i < n; i++) {
            const float *q = p + i * c;
            float r2 = q[0] * q[0] + q[1] * q[1];
            if (drop[i] || !(r2 >= lo && r2 <= hi && q[2] >= zl && q[2] <= zh)) continue;
            kept[m] = i;
            xyz[3 * m] = q[0], xyz[3 * m + 1] = q[1], xyz[3 * m + 2] = q[2];
            m++;
        }
    }
    release_args(&A);
    return PyLong_FromSsize_t(m);
fail:
    release_args(&A);
    return NULL;
}

/* xyz_columns(points, x, y, z): the columns 0, 1, 2 of points (n, >=3) float32 into x y z (n,)
 * float32, in one pass (numpy's three ascontiguousarray copies of the strided columns). */
PyObject *py_xyz_columns(PyObject *self, PyObject *args) {
    PyObject *o_p, *o_x, *o_y, *o_z;
    args_t A = {"xyz_columns", 0};
    if (!PyArg_ParseTuple(args, "OOOO", &o_p, &o_x, &o_y, &o_z)) return NULL;
    Py_ssize_t n, c;
    const float *p = point_rows(&A, o_p, &n, &c);
    Py_buffer *bx, *by, *bz;
    if (!p || !(bx = arg(&A, o_x, F32, 1, "x")) || !(by = arg(&A, o_y, F32, 1, "y")) ||
        !(bz = arg(&A, o_z, F32, 1, "z")))
        goto fail;
    if (bx->len != n * 4 || by->len != n * 4 || bz->len != n * 4) {
        PyErr_SetString(PyExc_ValueError, "xyz_columns: array sizes do not agree");
        goto fail;
    }
    {
        float *x = (float *)bx->buf, *y = (float *)by->buf, *z = (float *)bz->buf;
        for (Py_ssize_t i = 0; i < n; i++) {
            const float *q = p + i * c;
            x[i] = q[0], y[i] = q[1], z[i] = q[2];
        }
    }
    release_args(&A);
    Py_RETURN_NONE;
fail:
    release_args(&A);
    return NULL;
}
