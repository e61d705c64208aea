// Python binding of triangulate.h: triangulate(xyz, N, reach) -> bytes of (F, 3) int32 faces.
// The buffer's size is checked against N before the C code reads it; the GIL is released.
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdlib.h>

#include "triangulate.h"

static PyObject *py_triangulate(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer buf;
    int N, reach;
    if (!PyArg_ParseTuple(args, "y*ii", &buf, &N, &reach)) return NULL;
    if (N < 2 || N > GV_TRI_MAX_N || buf.len != (Py_ssize_t)N * N * 3 * (Py_ssize_t)sizeof(float)) {
        PyBuffer_Release(&buf);
        PyErr_Format(PyExc_ValueError, "xyz must be N x N x 3 float32 with 2 <= N <= %d", GV_TRI_MAX_N);
        return NULL;
    }
    int32_t *faces;
    size_t nfaces;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = gv_triangulate(buf.buf, N, reach, &faces, &nfaces);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&buf);
    if (rc != GV_TRI_OK) return PyErr_NoMemory(); // the arguments were checked above
    PyObject *out =
        PyBytes_FromStringAndSize((const char *)faces, (Py_ssize_t)(3 * nfaces * sizeof(int32_t)));
    free(faces);
    return out;
}

static PyMethodDef methods[] = {
    {"triangulate", py_triangulate, METH_VARARGS,
     "Stretch-adaptive triangulation of an N x N geometry image."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT,
                                    "_triangulate",
                                    "stretch-adaptive triangulation (triangulate.h)",
                                    -1,
                                    methods,
                                    NULL,
                                    NULL,
                                    NULL,
                                    NULL};

PyMODINIT_FUNC PyInit__triangulate(void) { return PyModule_Create(&module); }
