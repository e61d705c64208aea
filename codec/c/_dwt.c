// Python binding of dwt.h: inverse_2d(x, h, w, levels, lod) synthesizes the float32 images of
// buffer x (count * h * w floats) in place. Sizes are checked here; the GIL is released.
#define PY_SSIZE_T_CLEAN
#include <Python.h>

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

static PyMethodDef methods[] = {
    {"inverse_2d", py_inverse_2d, METH_VARARGS,
     "The inverse spatial CDF 9/7 levels of float32 images, in place."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT,
                                    "_dwt",
                                    "the inverse spatial levels of the 3D DWT (dwt.h)",
                                    -1,
                                    methods,
                                    NULL,
                                    NULL,
                                    NULL,
                                    NULL};

PyMODINIT_FUNC PyInit__dwt(void) { return PyModule_Create(&module); }
