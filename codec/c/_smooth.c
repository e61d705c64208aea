// Python binding of smooth.h: taubin(x, centre, nb, passes, lambda, mu) smooths the float32
// buffer x in place; choose_pairs(frame, N, mask, dirs, out, none) writes each pixel's pairs.
// Buffer sizes are checked here, every index in C before any pixel moves; the GIL is released.
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "smooth.h"

static PyObject *py_taubin(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer x, centre, nb;
    int passes;
    float lambda, mu;
    if (!PyArg_ParseTuple(args, "w*y*y*iff", &x, &centre, &nb, &passes, &lambda, &mu)) return NULL;
    size_t P = (size_t)x.len / (3 * sizeof(float)), M = (size_t)centre.len / sizeof(int64_t);
    int sized = x.len % (3 * sizeof(float)) == 0 && centre.len % sizeof(int64_t) == 0 &&
                (size_t)nb.len == 4 * M * sizeof(int64_t) && passes >= 0;
    int rc = GV_SMOOTH_OK;
    if (sized) {
        Py_BEGIN_ALLOW_THREADS
        rc = gv_taubin(x.buf, P, centre.buf, nb.buf, M, passes, lambda, mu);
        Py_END_ALLOW_THREADS
    }
    PyBuffer_Release(&x);
    PyBuffer_Release(&centre);
    PyBuffer_Release(&nb);
    if (!sized)
        return PyErr_Format(PyExc_ValueError,
                            "x must be (P, 3) float32, centre (M,) and nb (M, 4) int64, passes >= 0");
    if (rc == GV_SMOOTH_NOMEM) return PyErr_NoMemory();
    if (rc == GV_SMOOTH_INDEX) return PyErr_Format(PyExc_ValueError, "a pixel index lies outside the image");
    Py_RETURN_NONE;
}

static PyObject *py_choose_pairs(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer frame, mask, dirs, out;
    int N, none;
    if (!PyArg_ParseTuple(args, "y*iy*y*w*i", &frame, &N, &mask, &dirs, &out, &none)) return NULL;
    const size_t P = N > 0 ? (size_t)N * (size_t)N : 0;
    const int count = (int)(dirs.len / 2);
    const int sized = N > 0 && N <= 1 << 15 && (size_t)frame.len == 3 * P * sizeof(float) &&
                      (size_t)mask.len == P && (size_t)out.len == 2 * P && dirs.len % 2 == 0 && count >= 1 &&
                      count <= 255 && none >= 0 && none <= 255;
    if (sized) {
        Py_BEGIN_ALLOW_THREADS
        gv_choose_pairs(frame.buf, N, mask.buf, dirs.buf, count, (uint8_t)none, out.buf);
        Py_END_ALLOW_THREADS
    }
    PyBuffer_Release(&frame);
    PyBuffer_Release(&mask);
    PyBuffer_Release(&dirs);
    PyBuffer_Release(&out);
    if (!sized)
        return PyErr_Format(PyExc_ValueError,
                            "frame must be (N, N, 3) float32, mask (N, N) and out (N, N, 2) "
                            "uint8, dirs (K, 2) int8 with 1 <= K <= 255");
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"taubin", py_taubin, METH_VARARGS, "Directional Taubin passes over a geometry image, in place."},
    {"choose_pairs", py_choose_pairs, METH_VARARGS, "Each pixel's two best pairs for the passes."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT,
                                    "_smooth",
                                    "directional Taubin smoothing (smooth.h)",
                                    -1,
                                    methods,
                                    NULL,
                                    NULL,
                                    NULL,
                                    NULL};

PyMODINIT_FUNC PyInit__smooth(void) { return PyModule_Create(&module); }
