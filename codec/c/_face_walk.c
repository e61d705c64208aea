// Python binding of face_walk.h: encode(q, sign, faces) -> bytes and decode(q, sign, F, data) ->
// faces or an error code (face_walk.h's). Every buffer's size is checked against the others before
// the C code reads it; the GIL is released.
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdlib.h>

#include "face_walk.h"

// V from the size of q (V x 2 int64).
static int sizes(const Py_buffer *q, int sign, int64_t *V) {
    if (q->len % (2 * (Py_ssize_t)sizeof(int64_t)) || (sign != 1 && sign != -1)) {
        PyErr_SetString(PyExc_ValueError, "q must be (V, 2) int64, sign +1 or -1");
        return -1;
    }
    *V = q->len / (2 * (Py_ssize_t)sizeof(int64_t));
    return 0;
}

static PyObject *fail(int rc) {
    if (rc == GV_FW_NOMEM) return PyErr_NoMemory();
    PyErr_SetString(PyExc_ValueError,
                    "more than 2^24 vertices, a place off the 24-bit grid, or a face outside the "
                    "mesh, with equal corners or not in canonical order");
    return NULL;
}

static PyObject *py_encode(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer q, faces;
    int sign;
    if (!PyArg_ParseTuple(args, "y*iy*", &q, &sign, &faces)) return NULL;
    int64_t V;
    PyObject *out = NULL;
    if (sizes(&q, sign, &V) == 0) {
        if (faces.len % (3 * (Py_ssize_t)sizeof(int64_t))) {
            PyErr_SetString(PyExc_ValueError, "faces must be (F, 3) int64");
        } else {
            const int64_t F = faces.len / (3 * (Py_ssize_t)sizeof(int64_t));
            uint8_t *data = NULL;
            size_t len = 0;
            int rc;
            Py_BEGIN_ALLOW_THREADS
            rc = gv_face_walk_encode(V, q.buf, sign, F, faces.buf, &data, &len);
            Py_END_ALLOW_THREADS
            if (rc != GV_FW_OK)
                fail(rc);
            else
                out = PyBytes_FromStringAndSize((const char *)data, (Py_ssize_t)len);
            free(data);
        }
    }
    PyBuffer_Release(&q), PyBuffer_Release(&faces);
    return out;
}

static PyObject *py_decode(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer q, data;
    int sign;
    long long F;
    if (!PyArg_ParseTuple(args, "y*iLy*", &q, &sign, &F, &data)) return NULL;
    int64_t V;
    PyObject *out = NULL;
    if (sizes(&q, sign, &V) == 0) {
        int64_t *faces = NULL;
        if (F < 0 || F > ((int64_t)1 << 40)) {
            PyErr_SetString(PyExc_ValueError, "F out of range");
        } else if (!(faces = malloc((size_t)(3 * F + 1) * 8))) {
            PyErr_NoMemory();
        } else {
            int rc;
            Py_BEGIN_ALLOW_THREADS
            rc = gv_face_walk_decode(V, q.buf, sign, F, data.buf, (size_t)data.len, faces);
            Py_END_ALLOW_THREADS
            if (rc > 0)
                out = PyLong_FromLong(rc); // a malformed stream: the caller names it
            else if (rc < 0)
                fail(rc);
            else
                out = PyBytes_FromStringAndSize((const char *)faces, (Py_ssize_t)(3 * F * 8));
        }
        free(faces);
    }
    PyBuffer_Release(&q), PyBuffer_Release(&data);
    return out;
}

static PyMethodDef methods[] = {
    {"encode", py_encode, METH_VARARGS, "The faces stream of canonical faces."},
    {"decode", py_decode, METH_VARARGS, "The faces from their stream, or an error code."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT,
                                    "_face_walk",
                                    "the connectivity block's faces stream (face_walk.h)",
                                    -1,
                                    methods,
                                    NULL,
                                    NULL,
                                    NULL,
                                    NULL};

PyMODINIT_FUNC PyInit__face_walk(void) { return PyModule_Create(&module); }
