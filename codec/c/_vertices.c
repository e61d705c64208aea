// Python binding of vertices.h: sample(planes, T, index, weight, out),
// local_frames(positions, T, faces, first, out) and to_xyz(frames, T, c, out), each writing into `out`. The
// sizes come from the buffers' lengths and are checked against one another before the C code reads them; the
// GIL is released.
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "vertices.h"

#define MAX_T (1 << 20) // frames: far more than a GOF holds, few enough that no size below overflows

static PyObject *fail(int rc) {
    if (rc == GV_VERTICES_NOMEM) return PyErr_NoMemory();
    PyErr_SetString(PyExc_ValueError, "an index names a pixel or a vertex outside the array");
    return NULL;
}

static PyObject *py_sample(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer planes, index, weight, out;
    int T;
    if (!PyArg_ParseTuple(args, "y*iy*y*w*", &planes, &T, &index, &weight, &out)) return NULL;
    const Py_ssize_t V = index.len / 32, HW = T > 0 ? planes.len / (12 * (Py_ssize_t)T) : 0;
    PyObject *result = NULL;
    if (T < 1 || T > MAX_T || index.len % 32 || weight.len != 16 * V || planes.len != 12 * T * HW ||
        out.len != 12 * T * V) {
        PyErr_SetString(PyExc_ValueError,
                        "planes must be (3, T, H * W) float32, index (4, V) int64, weight (4, V) float32 "
                        "and out (T, V, 3) float32, T >= 1");
    } else {
        int rc;
        Py_BEGIN_ALLOW_THREADS
        rc = gv_sample(planes.buf, T, HW, index.buf, weight.buf, V, out.buf);
        Py_END_ALLOW_THREADS
        result = rc == GV_VERTICES_OK ? Py_NewRef(Py_None) : fail(rc);
    }
    PyBuffer_Release(&planes), PyBuffer_Release(&index), PyBuffer_Release(&weight), PyBuffer_Release(&out);
    return result;
}

static PyObject *py_local_frames(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer positions, faces, out;
    int T, first;
    if (!PyArg_ParseTuple(args, "y*iy*iw*", &positions, &T, &faces, &first, &out)) return NULL;
    const Py_ssize_t V = T > 0 ? positions.len / (12 * (Py_ssize_t)T) : 0, F = faces.len / 24;
    const Py_ssize_t count = V > 0 ? out.len / (36 * V) : 0;
    PyObject *result = NULL;
    if (T < 1 || T > MAX_T || V < 1 || positions.len != 12 * T * V || faces.len % 24 ||
        out.len != 36 * count * V || first < 0 || count > T - first) {
        PyErr_SetString(PyExc_ValueError,
                        "positions must be (T, V, 3) float32, faces (F, 3) int64 and out (count, V, 3, 3) "
                        "float32 for frames first .. first + count - 1 of the T >= 1");
    } else {
        int rc;
        Py_BEGIN_ALLOW_THREADS
        rc = gv_local_frames(positions.buf, T, V, faces.buf, F, first, (int)count, out.buf);
        Py_END_ALLOW_THREADS
        result = rc == GV_VERTICES_OK ? Py_NewRef(Py_None) : fail(rc);
    }
    PyBuffer_Release(&positions), PyBuffer_Release(&faces), PyBuffer_Release(&out);
    return result;
}

static PyObject *py_to_xyz(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer frames, c, out;
    int T;
    if (!PyArg_ParseTuple(args, "y*iy*w*", &frames, &T, &c, &out)) return NULL;
    const Py_ssize_t V = T > 0 ? frames.len / (36 * (Py_ssize_t)T) : 0;
    PyObject *result = NULL;
    if (T < 1 || T > MAX_T || frames.len != 36 * T * V || c.len != 24 * T * V || out.len != 12 * T * V) {
        PyErr_SetString(PyExc_ValueError,
                        "frames must be (T, V, 3, 3) float32, c (3, T, V) float64 and out (T, V, 3) float32, "
                        "T >= 1");
    } else {
        Py_BEGIN_ALLOW_THREADS
        gv_to_xyz(frames.buf, T, V, c.buf, out.buf);
        Py_END_ALLOW_THREADS
        result = Py_NewRef(Py_None);
    }
    PyBuffer_Release(&frames), PyBuffer_Release(&c), PyBuffer_Release(&out);
    return result;
}

static PyMethodDef methods[] = {
    {"sample", py_sample, METH_VARARGS, "Bilinear samples of geometry images at the source vertices."},
    {"local_frames", py_local_frames, METH_VARARGS, "Each vertex's (normal, tangent, bitangent) per frame."},
    {"to_xyz", py_to_xyz, METH_VARARGS, "Local components back in x, y, z through the local frames."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT,
                                    "_vertices",
                                    "geometry at the source vertices (vertices.h)",
                                    -1,
                                    methods,
                                    NULL,
                                    NULL,
                                    NULL,
                                    NULL};

PyMODINIT_FUNC PyInit__vertices(void) { return PyModule_Create(&module); }
