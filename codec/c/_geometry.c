/* Python binding of geometry.h: buffers in, sizes checked before anything is multiplied or
 * allocated, the GIL released around each algorithm, error codes mapped to exception types.
 *
 * triangle_sqdist(points, triangles, candidates, k) -> bytes of n float64 (the metric's kernel,
 *   exposed to the tests); stretch_energy(uv, faces, metric) -> (energy, gradient bytes);
 *   bvh(triangles) -> a capsule owning a tree; bvh_sqdist(tree, points) -> bytes of n float64;
 *   max_step(uv, step, faces) -> t.
 * See geometry.h for what each computes.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "geometry.h"

/* The Python exception for a failure code of geometry.h; `what` says which input was wrong. */
static PyObject *geometry_error(int err, const char *what) {
    switch (err) {
    case GV_GEO_NOMEM:
        return PyErr_NoMemory();
    case GV_GEO_INDEX:
        PyErr_Format(PyExc_IndexError, "%s", what);
        return NULL;
    default:
        PyErr_Format(PyExc_ValueError, "%s", what);
        return NULL;
    }
}

/* Rows of `width` items of `item` bytes in `view`, or -1 when its length is not a whole number of rows. */
static Py_ssize_t rows(const Py_buffer *view, Py_ssize_t width, Py_ssize_t item) {
    return view->len % (width * item) ? -1 : view->len / (width * item);
}

static PyObject *triangle_sqdist(PyObject *self, PyObject *args) {
    Py_buffer pts, tris, cand;
    Py_ssize_t k;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*n", &pts, &tris, &cand, &k)) return NULL;
    PyObject *out = NULL;
    Py_ssize_t n = rows(&pts, 3, sizeof(double)), F = rows(&tris, 9, sizeof(double));
    if (k < 1 || n < 0 || F < 0 || n > PY_SSIZE_T_MAX / k / (Py_ssize_t)sizeof(int64_t) ||
        cand.len != n * k * (Py_ssize_t)sizeof(int64_t)) {
        geometry_error(GV_GEO_ARGS,
                       "points must be n x 3 float64, triangles F x 9 float64, candidates n x k int64");
        goto done;
    }
    out = PyBytes_FromStringAndSize(NULL, n * (Py_ssize_t)sizeof(double));
    if (!out) goto done;
    double *d = (double *)PyBytes_AsString(out);
    int err;
    Py_BEGIN_ALLOW_THREADS
    err = gv_triangle_sqdist(pts.buf, n, tris.buf, F, cand.buf, k, d);
    Py_END_ALLOW_THREADS
    if (err) {
        Py_CLEAR(out);
        geometry_error(err, "a candidate triangle index is out of range");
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
    Py_ssize_t V = rows(&uvb, 2, sizeof(double)), F = rows(&fb, 3, sizeof(int64_t));
    if (V < 0 || F < 0 || rows(&mb, 4, sizeof(double)) != F) {
        geometry_error(GV_GEO_ARGS, "uv must be V x 2 float64, faces F x 3 int64, metric F x 4 float64");
        goto done;
    }
    grad = PyBytes_FromStringAndSize(NULL, uvb.len);
    if (!grad) goto done;
    double energy = 0.0;
    int err;
    Py_BEGIN_ALLOW_THREADS
    err = gv_stretch_energy(uvb.buf, V, fb.buf, F, mb.buf, (double *)PyBytes_AsString(grad), &energy);
    Py_END_ALLOW_THREADS
    if (err)
        geometry_error(err, "a face refers to a vertex out of range");
    else
        result = Py_BuildValue("(dO)", energy, grad);
done:
    Py_XDECREF(grad);
    PyBuffer_Release(&uvb);
    PyBuffer_Release(&fb);
    PyBuffer_Release(&mb);
    return result;
}

static const char *BVH = "geovideo.bvh";

static void bvh_release(PyObject *capsule) { gv_bvh_free(PyCapsule_GetPointer(capsule, BVH)); }

static PyObject *bvh(PyObject *self, PyObject *args) {
    Py_buffer tb;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*", &tb)) return NULL;
    PyObject *out = NULL;
    Py_ssize_t F = rows(&tb, 9, sizeof(double));
    if (F < 1) {
        geometry_error(GV_GEO_ARGS, "triangles must be F >= 1 x 9 float64");
        goto done;
    }
    int err;
    gv_bvh *h;
    Py_BEGIN_ALLOW_THREADS
    h = gv_bvh_build(tb.buf, F, &err);
    Py_END_ALLOW_THREADS
    if (!h) {
        geometry_error(err, "a triangle has a NaN or infinite coordinate");
        goto done;
    }
    out = PyCapsule_New(h, BVH, bvh_release);
    if (!out) gv_bvh_free(h);
done:
    PyBuffer_Release(&tb);
    return out;
}

static PyObject *bvh_sqdist(PyObject *self, PyObject *args) {
    PyObject *tree;
    Py_buffer pb;
    (void)self;
    if (!PyArg_ParseTuple(args, "Oy*", &tree, &pb)) return NULL;
    PyObject *out = NULL;
    const gv_bvh *h = PyCapsule_GetPointer(tree, BVH); /* NULL unless bvh() made it */
    Py_ssize_t n = rows(&pb, 3, sizeof(double));
    if (!h || n < 0) {
        if (!h) PyErr_Clear();
        geometry_error(GV_GEO_ARGS, "bvh_sqdist(tree from bvh(), points n x 3 float64)");
        goto done;
    }
    out = PyBytes_FromStringAndSize(NULL, n * (Py_ssize_t)sizeof(double));
    if (!out) goto done;
    int err;
    Py_BEGIN_ALLOW_THREADS
    err = gv_bvh_sqdist(h, pb.buf, n, (double *)PyBytes_AsString(out));
    Py_END_ALLOW_THREADS
    if (err) {
        Py_CLEAR(out);
        geometry_error(err, "bvh_sqdist");
    }
done:
    PyBuffer_Release(&pb);
    return out;
}

static PyObject *max_step(PyObject *self, PyObject *args) {
    Py_buffer uvb, sb, fb;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*", &uvb, &sb, &fb)) return NULL;
    PyObject *result = NULL;
    Py_ssize_t V = rows(&uvb, 2, sizeof(double)), F = rows(&fb, 3, sizeof(int64_t));
    if (V < 0 || F < 0 || sb.len != uvb.len) {
        geometry_error(GV_GEO_ARGS, "uv and step must be V x 2 float64, faces F x 3 int64");
        goto done;
    }
    double t = 0.0;
    int err;
    Py_BEGIN_ALLOW_THREADS
    err = gv_max_step(uvb.buf, sb.buf, V, fb.buf, F, &t);
    Py_END_ALLOW_THREADS
    if (err)
        geometry_error(err, "a face refers to a vertex out of range");
    else
        result = PyFloat_FromDouble(t);
done:
    PyBuffer_Release(&uvb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&fb);
    return result;
}

static PyMethodDef methods[] = {
    {"triangle_sqdist", triangle_sqdist, METH_VARARGS,
     "least squared distance from each point to its candidate triangles"},
    {"stretch_energy", stretch_energy, METH_VARARGS, "L2 stretch energy of a uv map and its gradient"},
    {"bvh", bvh, METH_VARARGS, "a bounding-volume hierarchy over triangles, for bvh_sqdist"},
    {"bvh_sqdist", bvh_sqdist, METH_VARARGS,
     "squared distance from each point to the closest triangle of a tree"},
    {"max_step", max_step, METH_VARARGS, "the step length at which the first face of a uv map flips"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT,
                                    "_geometry",
                                    "inner loops of mesh processing (geometry.h)",
                                    -1,
                                    methods,
                                    NULL,
                                    NULL,
                                    NULL,
                                    NULL};

PyMODINIT_FUNC PyInit__geometry(void) { return PyModule_Create(&module); }
