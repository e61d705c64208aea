/* The inner loops of mesh processing that numpy runs too slowly; each has a numpy twin.
 *
 * triangle_sqdist(points, triangles, candidates, k) -> bytes of n float64: for point i, the
 *   least squared distance to the k triangles candidates[i*k .. i*k+k-1]. points is n x 3,
 *   triangles F x 3 x 3 (float64), candidates n x k (int64), all C order; every candidate is
 *   checked against F before it indexes. Twin: metrics.point_triangle_sqdist.
 * stretch_energy(uv, faces, metric) -> (energy, gradient bytes of V x 2 float64): the L2
 *   stretch energy sum_T A_T N_T / (2 det_T^2) and its gradient; metric is F x 4 float64
 *   (m11, m12, m22, area); every face index is checked against V. energy is +inf when a face
 *   has det <= 0. Twin: parametrize.stretch_energy.
 * max_step(uv, step, faces) -> the least t > 0 at which a face of uv + t * step has det = 0
 *   (inf if none). Twin: parametrize.max_step.
 */
#include <math.h>
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>

static double dot3(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static double seg_sqdist(const double *p, const double *a, const double *b) {
    double ab[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, ap[3] = {p[0] - a[0], p[1] - a[1], p[2] - a[2]};
    double len = dot3(ab, ab), t = len > 1e-300 ? dot3(ap, ab) / len : 0.0;
    t = t < 0 ? 0 : (t > 1 ? 1 : t);
    double d[3] = {ap[0] - t * ab[0], ap[1] - t * ab[1], ap[2] - t * ab[2]};
    return dot3(d, d);
}

/* Ericson, Real-Time Collision Detection, 5.1.5; degenerate triangles fall back to edges. */
static double tri_sqdist(const double *p, const double *t) {
    const double *a = t, *b = t + 3, *c = t + 6;
    double ab[3], ac[3], ap[3], bp[3], cp[3], q[3];
    for (int i = 0; i < 3; i++) {
        ab[i] = b[i] - a[i];
        ac[i] = c[i] - a[i];
        ap[i] = p[i] - a[i];
        bp[i] = p[i] - b[i];
        cp[i] = p[i] - c[i];
    }
    double n[3] = {ab[1] * ac[2] - ab[2] * ac[1], ab[2] * ac[0] - ab[0] * ac[2], ab[0] * ac[1] - ab[1] * ac[0]};
    if (dot3(n, n) <= 1e-24 * dot3(ab, ab) * dot3(ac, ac) || dot3(n, n) == 0.0) {
        double d = seg_sqdist(p, a, b), e = seg_sqdist(p, b, c), f = seg_sqdist(p, c, a);
        return d < e ? (d < f ? d : f) : (e < f ? e : f);
    }
    double d1 = dot3(ab, ap), d2 = dot3(ac, ap);
    if (d1 <= 0 && d2 <= 0) return dot3(ap, ap);
    double d3 = dot3(ab, bp), d4 = dot3(ac, bp);
    if (d3 >= 0 && d4 <= d3) return dot3(bp, bp);
    double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) {
        double v = d1 / (d1 - d3);
        for (int i = 0; i < 3; i++) q[i] = ap[i] - v * ab[i];
        return dot3(q, q);
    }
    double d5 = dot3(ab, cp), d6 = dot3(ac, cp);
    if (d6 >= 0 && d5 <= d6) return dot3(cp, cp);
    double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) {
        double w = d2 / (d2 - d6);
        for (int i = 0; i < 3; i++) q[i] = ap[i] - w * ac[i];
        return dot3(q, q);
    }
    double va = d3 * d6 - d5 * d4;
    if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
        double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        for (int i = 0; i < 3; i++) q[i] = bp[i] - w * (c[i] - b[i]);
        return dot3(q, q);
    }
    double s = 1.0 / (va + vb + vc), v = vb * s, w = vc * s;
    for (int i = 0; i < 3; i++) q[i] = ap[i] - v * ab[i] - w * ac[i];
    return dot3(q, q);
}

static PyObject *triangle_sqdist(PyObject *self, PyObject *args) {
    Py_buffer pts, tris, cand;
    Py_ssize_t k;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*n", &pts, &tris, &cand, &k)) return NULL;
    PyObject *out = NULL;
    Py_ssize_t n = pts.len / (Py_ssize_t)(3 * sizeof(double)), F = tris.len / (Py_ssize_t)(9 * sizeof(double));
    if (k < 1 || pts.len % (3 * sizeof(double)) || tris.len % (9 * sizeof(double)) ||
        cand.len != n * k * (Py_ssize_t)sizeof(int64_t)) {
        PyErr_SetString(PyExc_ValueError, "points must be n x 3 float64, triangles F x 9 float64, candidates n x k int64");
        goto done;
    }
    out = PyBytes_FromStringAndSize(NULL, n * (Py_ssize_t)sizeof(double));
    if (!out) goto done;
    const double *p = pts.buf, *t = tris.buf;
    const int64_t *c = cand.buf;
    double *d = (double *)PyBytes_AS_STRING(out);
    int bad = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n && !bad; i++) {
        double best = INFINITY;
        for (Py_ssize_t j = 0; j < k; j++) {
            int64_t f = c[i * k + j];
            if (f < 0 || f >= F) {
                bad = 1;
                break;
            }
            double e = tri_sqdist(p + 3 * i, t + 9 * f);
            if (e < best) best = e;
        }
        d[i] = best;
    }
    Py_END_ALLOW_THREADS
    if (bad) {
        Py_CLEAR(out);
        PyErr_SetString(PyExc_IndexError, "a candidate triangle index is out of range");
    }
done:
    PyBuffer_Release(&pts);
    PyBuffer_Release(&tris);
    PyBuffer_Release(&cand);
    return out;
}

static PyObject *stretch_energy(PyObject *self, PyObject *args) {
    Py_buffer uvb, fb, mb;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*", &uvb, &fb, &mb)) return NULL;
    PyObject *grad = NULL, *result = NULL;
    Py_ssize_t V = uvb.len / (Py_ssize_t)(2 * sizeof(double)), F = fb.len / (Py_ssize_t)(3 * sizeof(int64_t));
    if (uvb.len % (2 * sizeof(double)) || fb.len % (3 * sizeof(int64_t)) || mb.len != F * 4 * (Py_ssize_t)sizeof(double)) {
        PyErr_SetString(PyExc_ValueError, "uv must be V x 2 float64, faces F x 3 int64, metric F x 4 float64");
        goto done;
    }
    grad = PyBytes_FromStringAndSize(NULL, V * 2 * (Py_ssize_t)sizeof(double));
    if (!grad) goto done;
    const double *uv = uvb.buf, *m = mb.buf;
    const int64_t *f = fb.buf;
    double *g = (double *)PyBytes_AS_STRING(grad), energy = 0.0;
    int bad = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < 2 * V; i++) g[i] = 0.0;
    for (Py_ssize_t t = 0; t < F && bad == 0; t++) {
        int64_t i0 = f[3 * t], i1 = f[3 * t + 1], i2 = f[3 * t + 2];
        if (i0 < 0 || i1 < 0 || i2 < 0 || i0 >= V || i1 >= V || i2 >= V) {
            bad = 1;
            break;
        }
        double a0 = uv[2 * i1] - uv[2 * i0], a1 = uv[2 * i1 + 1] - uv[2 * i0 + 1];
        double b0 = uv[2 * i2] - uv[2 * i0], b1 = uv[2 * i2 + 1] - uv[2 * i0 + 1];
        double det = a0 * b1 - b0 * a1;
        if (!(det > 0)) {
            bad = 2;
            break;
        }
        const double m11 = m[4 * t], m12 = m[4 * t + 1], m22 = m[4 * t + 2], w = m[4 * t + 3];
        double num = m11 * (b0 * b0 + b1 * b1) - 2 * m12 * (a0 * b0 + a1 * b1) + m22 * (a0 * a0 + a1 * a1);
        double k1 = 0.5 * w / (det * det), k2 = w * num / (det * det * det);
        energy += k1 * num;
        double ga0 = k1 * 2 * (m22 * a0 - m12 * b0) - k2 * b1, ga1 = k1 * 2 * (m22 * a1 - m12 * b1) + k2 * b0;
        double gb0 = k1 * 2 * (m11 * b0 - m12 * a0) + k2 * a1, gb1 = k1 * 2 * (m11 * b1 - m12 * a1) - k2 * a0;
        g[2 * i1] += ga0;
        g[2 * i1 + 1] += ga1;
        g[2 * i2] += gb0;
        g[2 * i2 + 1] += gb1;
        g[2 * i0] -= ga0 + gb0;
        g[2 * i0 + 1] -= ga1 + gb1;
    }
    Py_END_ALLOW_THREADS
    if (bad == 1) {
        PyErr_SetString(PyExc_IndexError, "a face refers to a vertex out of range");
        goto done;
    }
    result = Py_BuildValue("(dO)", bad == 2 ? INFINITY : energy, grad);
done:
    Py_XDECREF(grad);
    PyBuffer_Release(&uvb);
    PyBuffer_Release(&fb);
    PyBuffer_Release(&mb);
    return result;
}

/* The least positive root of c0 + c1 t + c2 t^2 (inf if none). */
static double first_root(double c0, double c1, double c2) {
    double best = INFINITY;
    if (fabs(c2) < 1e-30) {
        if (c1 != 0.0 && -c0 / c1 > 0) best = -c0 / c1;
        return best;
    }
    double disc = c1 * c1 - 4 * c2 * c0;
    if (disc < 0) return best;
    double sq = sqrt(disc), r1 = (-c1 - sq) / (2 * c2), r2 = (-c1 + sq) / (2 * c2);
    if (r1 > 0 && r1 < best) best = r1;
    if (r2 > 0 && r2 < best) best = r2;
    return best;
}

static PyObject *max_step(PyObject *self, PyObject *args) {
    Py_buffer uvb, sb, fb;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*", &uvb, &sb, &fb)) return NULL;
    PyObject *result = NULL;
    Py_ssize_t V = uvb.len / (Py_ssize_t)(2 * sizeof(double)), F = fb.len / (Py_ssize_t)(3 * sizeof(int64_t));
    if (uvb.len % (2 * sizeof(double)) || sb.len != uvb.len || fb.len % (3 * sizeof(int64_t))) {
        PyErr_SetString(PyExc_ValueError, "uv and step must be V x 2 float64, faces F x 3 int64");
        goto done;
    }
    const double *uv = uvb.buf, *st = sb.buf;
    const int64_t *f = fb.buf;
    double best = INFINITY;
    int bad = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t t = 0; t < F; t++) {
        int64_t i0 = f[3 * t], i1 = f[3 * t + 1], i2 = f[3 * t + 2];
        if (i0 < 0 || i1 < 0 || i2 < 0 || i0 >= V || i1 >= V || i2 >= V) {
            bad = 1;
            break;
        }
        double a0 = uv[2 * i1] - uv[2 * i0], a1 = uv[2 * i1 + 1] - uv[2 * i0 + 1];
        double b0 = uv[2 * i2] - uv[2 * i0], b1 = uv[2 * i2 + 1] - uv[2 * i0 + 1];
        double da0 = st[2 * i1] - st[2 * i0], da1 = st[2 * i1 + 1] - st[2 * i0 + 1];
        double db0 = st[2 * i2] - st[2 * i0], db1 = st[2 * i2 + 1] - st[2 * i0 + 1];
        double r = first_root(a0 * b1 - b0 * a1, a0 * db1 + da0 * b1 - b0 * da1 - db0 * a1, da0 * db1 - db0 * da1);
        if (r < best) best = r;
    }
    Py_END_ALLOW_THREADS
    if (bad)
        PyErr_SetString(PyExc_IndexError, "a face refers to a vertex out of range");
    else
        result = PyFloat_FromDouble(best);
done:
    PyBuffer_Release(&uvb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&fb);
    return result;
}

static PyMethodDef methods[] = {
    {"triangle_sqdist", triangle_sqdist, METH_VARARGS, "least squared distance from each point to its candidate triangles"},
    {"stretch_energy", stretch_energy, METH_VARARGS, "L2 stretch energy of a uv map and its gradient"},
    {"max_step", max_step, METH_VARARGS, "the step length at which the first face of a uv map flips"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_geometry", "inner loops of mesh processing", -1, methods};

PyMODINIT_FUNC PyInit__geometry(void) { return PyModule_Create(&module); }
