// Python binding of face_walk.h: encode(q, a, near, sign, faces) -> (ranks, escapes) and
// decode(q, a, near, sign, ranks, escapes) -> faces or an error code (face_walk.h's). Every
// buffer's size is checked against the others before the C code reads it; the GIL is released.
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdlib.h>

#include "face_walk.h"

// V and F from the sizes of q (V x 2 int64), a (F int64) and near (F x GV_FW_NEAR int64).
static int sizes(const Py_buffer *q, const Py_buffer *a, const Py_buffer *near, int sign, int64_t *V,
                 int64_t *F) {
    const Py_ssize_t w = (Py_ssize_t)sizeof(int64_t);
    if (q->len % (2 * w) || a->len % w || near->len != a->len * GV_FW_NEAR || (sign != 1 && sign != -1)) {
        PyErr_SetString(PyExc_ValueError, "q must be (V, 2), a (F,) and near (F, 32) int64, sign +1 or -1");
        return -1;
    }
    *V = q->len / (2 * w), *F = a->len / w;
    return 0;
}

static PyObject *fail(int rc) {
    if (rc == GV_FW_NOMEM) return PyErr_NoMemory();
    PyErr_SetString(PyExc_ValueError, "a first corner, a near candidate or a face is outside the mesh");
    return NULL;
}

static PyObject *py_encode(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer q, a, near, faces;
    int sign;
    if (!PyArg_ParseTuple(args, "y*y*y*iy*", &q, &a, &near, &sign, &faces)) return NULL;
    int64_t V, F, nesc = 0;
    PyObject *out = NULL;
    uint8_t *ranks = NULL;
    int64_t *escapes = NULL;
    if (sizes(&q, &a, &near, sign, &V, &F) == 0) {
        if (faces.len != 3 * a.len) {
            PyErr_SetString(PyExc_ValueError, "faces must be (F, 3) int64");
        } else if (!(ranks = malloc((size_t)(2 * F + 1))) || !(escapes = malloc((size_t)(2 * F + 1) * 8))) {
            PyErr_NoMemory();
        } else {
            int rc;
            Py_BEGIN_ALLOW_THREADS
            rc = gv_face_walk_encode(V, q.buf, F, a.buf, near.buf, sign, faces.buf, ranks, escapes, &nesc);
            Py_END_ALLOW_THREADS
            if (rc != GV_FW_OK)
                fail(rc);
            else
                out = Py_BuildValue("y#y#", (const char *)ranks, (Py_ssize_t)(2 * F), (const char *)escapes,
                                    (Py_ssize_t)(nesc * 8));
        }
    }
    free(ranks);
    free(escapes);
    PyBuffer_Release(&q), PyBuffer_Release(&a), PyBuffer_Release(&near), PyBuffer_Release(&faces);
    return out;
}

static PyObject *py_decode(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer q, a, near, ranks, escapes;
    int sign;
    if (!PyArg_ParseTuple(args, "y*y*y*iy*y*", &q, &a, &near, &sign, &ranks, &escapes)) return NULL;
    int64_t V, F;
    PyObject *out = NULL;
    if (sizes(&q, &a, &near, sign, &V, &F) == 0) {
        int64_t *faces = NULL;
        if (escapes.len % 8) {
            PyErr_SetString(PyExc_ValueError, "escapes must be int64");
        } else if (!(faces = malloc((size_t)(3 * F + 1) * 8))) {
            PyErr_NoMemory();
        } else {
            int rc;
            Py_BEGIN_ALLOW_THREADS
            rc = gv_face_walk_decode(V, q.buf, F, a.buf, near.buf, sign, ranks.buf, ranks.len, escapes.buf,
                                     escapes.len / 8, faces);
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
    PyBuffer_Release(&q), PyBuffer_Release(&a), PyBuffer_Release(&near);
    PyBuffer_Release(&ranks), PyBuffer_Release(&escapes);
    return out;
}

static PyMethodDef methods[] = {
    {"encode", py_encode, METH_VARARGS, "The face walk's ranks and escapes of canonical faces."},
    {"decode", py_decode, METH_VARARGS, "The faces from their ranks and escapes, or an error code."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT,
                                    "_face_walk",
                                    "the connectivity block's face walk (face_walk.h)",
                                    -1,
                                    methods,
                                    NULL,
                                    NULL,
                                    NULL,
                                    NULL};

PyMODINIT_FUNC PyInit__face_walk(void) { return PyModule_Create(&module); }
