// Python binding of dwt.h: inverse_2d(x, h, w, levels, lod) synthesizes the float32 images of
// buffer x (count * h * w floats) in place; along_time(x, out, m, t) writes into out (which may
// be x) the float32 series of x (t frames) times the t x t matrix m. Sizes are checked here; the
// GIL is released.
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>

#include "dwt.h"

static PyObject *py_inverse_2d(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer x;
    int h, w, levels, lod;
    if (!PyArg_ParseTuple(args, "w*iiii", &x, &h, &w, &levels, &lod)) return NULL;
    const size_t image = h > 0 && w > 0 ? (size_t)h * (size_t)w * sizeof(float) : 0;
    const int sized = h > 0 && w > 0 && h <= 1 << 16 && w <= 1 << 16 && (size_t)x.len % image == 0 &&
                      0 <= lod && lod <= levels && levels <= GV_DWT_MAX_LEVELS;
    int rc = GV_DWT_OK;
    if (sized) {
        Py_BEGIN_ALLOW_THREADS
        rc = gv_cdf97_inverse_2d(x.buf, (size_t)x.len / image, h, w, levels, lod);
        Py_END_ALLOW_THREADS
    }
    PyBuffer_Release(&x);
    if (!sized || rc == GV_DWT_ARGS)
        return PyErr_Format(PyExc_ValueError,
                            "x must hold whole h x w float32 images (1 <= h, w <= 65536), "
                            "0 <= lod <= levels <= %d",
                            GV_DWT_MAX_LEVELS);
    if (rc == GV_DWT_NOMEM) return PyErr_NoMemory();
    Py_RETURN_NONE;
}

static PyObject *py_along_time(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer x, out, m;
    int t;
    if (!PyArg_ParseTuple(args, "y*w*y*i", &x, &out, &m, &t)) return NULL;
    const size_t frame = t > 0 ? (size_t)t * sizeof(float) : 0; // one sample of every frame
    const int sized = t > 0 && t <= 1 << 12 && x.len == out.len && (size_t)x.len % frame == 0 &&
                      (size_t)m.len == (size_t)t * frame;
    const uintptr_t a = (uintptr_t)x.buf, b = (uintptr_t)out.buf;
    const int apart = a == b || a + (size_t)x.len <= b || b + (size_t)out.len <= a;
    int rc = GV_DWT_OK;
    if (sized && apart) {
        Py_BEGIN_ALLOW_THREADS
        rc = gv_along_time(x.buf, out.buf, m.buf, t, (size_t)x.len / frame);
        Py_END_ALLOW_THREADS
    }
    PyBuffer_Release(&x);
    PyBuffer_Release(&out);
    PyBuffer_Release(&m);
    if (!sized || !apart || rc == GV_DWT_ARGS)
        return PyErr_Format(PyExc_ValueError, "x and out must be the same t x n float32 (1 <= t <= 4096), "
                                              "one buffer or apart, and m t x t float32");
    if (rc == GV_DWT_NOMEM) return PyErr_NoMemory();
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"inverse_2d", py_inverse_2d, METH_VARARGS,
     "The inverse spatial CDF 9/7 levels of float32 images, in place."},
    {"along_time", py_along_time, METH_VARARGS, "float32 series along time times a matrix, in order."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT,
                                    "_dwt",
                                    "the inverse of the 3D DWT: along time, then the spatial levels (dwt.h)",
                                    -1,
                                    methods,
                                    NULL,
                                    NULL,
                                    NULL,
                                    NULL};

PyMODINIT_FUNC PyInit__dwt(void) { return PyModule_Create(&module); }
