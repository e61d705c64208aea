/* Python binding of the 3D-SPECK core: encode() and decode(), nothing else.
 *
 * Inputs are any buffer; sizes are checked against the block's shape before use; output
 * sizes are bounded by the caller's max_bytes (encode) or by the shape (decode); the GIL is
 * released around the C calls.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdlib.h>

#include "speck.h"

static PyObject *CorruptStream; /* _speck.CorruptStream(ValueError): the stream itself is malformed */

/* The Python exception for a failure code of speck.h: by type, so that callers never match text. */
static PyObject *speck_error(int err) {
    switch (err) {
    case GV_ERR_NOMEM:
        return PyErr_NoMemory();
    case GV_ERR_RANGE:
        PyErr_SetString(PyExc_ValueError, "a coefficient is NaN, infinite or needs more than 31 bit-planes");
        return NULL;
    case GV_ERR_STREAM:
        PyErr_SetString(CorruptStream, "more than 31 bit-planes");
        return NULL;
    default:
        PyErr_SetString(PyExc_ValueError, "block shape out of range or bias not in (-0.5, 0]");
        return NULL;
    }
}

/* Checks the block's shape first, then that `view` holds its 3 x frames x height x width floats
 * (the product is formed only once each factor is known to be in range). */
static int expect_floats(Py_buffer *view, const gv_speck_params *p, const char *what) {
    if (p->frames < 1 || p->height < 1 || p->width < 1 || p->frames > GV_MAX_DIM || p->height > GV_MAX_DIM ||
        p->width > GV_MAX_DIM ||
        (uint64_t)3 * (uint64_t)p->frames * (uint64_t)p->height * (uint64_t)p->width > GV_MAX_COEFFS) {
        speck_error(GV_ERR_ARGS);
        return -1;
    }
    Py_ssize_t want = (Py_ssize_t)3 * p->frames * p->height * p->width * (Py_ssize_t)sizeof(float);
    if (view->len != want) { /* any buffer of the right size: its bytes are read as float32 */
        PyErr_Format(PyExc_ValueError, "%s must be %zd bytes of float32 (3 x %d x %d x %d)", what, want,
                     p->frames, p->height, p->width);
        return -1;
    }
    return 0;
}

static PyObject *speck_encode(PyObject *self, PyObject *args, PyObject *kw) {
    static char *names[] = {"coefficients", "frames", "height", "width", "max_bytes", "bias", "raw", NULL};
    Py_buffer view;
    gv_speck_params p = {0, 0, 0, -0.0625f, 0};
    Py_ssize_t max_bytes;
    (void)self;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "y*iiin|fp", names, &view, &p.frames, &p.height, &p.width,
                                     &max_bytes, &p.bias, &p.raw))
        return NULL;
    if (max_bytes < 0) {
        PyBuffer_Release(&view);
        PyErr_SetString(PyExc_ValueError, "max_bytes must be >= 0");
        return NULL;
    }
    if (expect_floats(&view, &p, "coefficients")) {
        PyBuffer_Release(&view);
        return NULL;
    }
    uint8_t *out;
    size_t len;
    gv_breakpoint bp[GV_MAX_PLANES];
    int nbp, err;
    Py_BEGIN_ALLOW_THREADS
    err = gv_speck_encode((const float *)view.buf, &p, (size_t)max_bytes, &out, &len, bp, &nbp);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&view);
    if (err) return speck_error(err);
    PyObject *data = PyBytes_FromStringAndSize((const char *)out, (Py_ssize_t)len);
    free(out);
    PyObject *points = data ? PyList_New(nbp) : NULL;
    for (int i = 0; points && i < nbp; i++) {
        PyObject *item = Py_BuildValue("(Kd(ddd))", (unsigned long long)bp[i].bytes, bp[i].sqerr,
                                       bp[i].block_sqerr[0], bp[i].block_sqerr[1], bp[i].block_sqerr[2]);
        if (!item || PyList_SetItem(points, i, item) < 0) Py_CLEAR(points); /* SetItem steals item */
    }
    if (!points) {
        Py_XDECREF(data);
        return NULL;
    }
    return Py_BuildValue("(NN)", data, points);
}

static PyObject *speck_decode(PyObject *self, PyObject *args, PyObject *kw) {
    static char *names[] = {"data", "frames", "height", "width", "out", "bias", "raw", "scratch", NULL};
    Py_buffer data, out, scratch = {0};
    PyObject *scratch_obj = Py_None;
    gv_speck_params p = {0, 0, 0, -0.0625f, 0};
    (void)self;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "y*iiiw*|fpO", names, &data, &p.frames, &p.height, &p.width,
                                     &out, &p.bias, &p.raw, &scratch_obj))
        return NULL;
    if (expect_floats(&out, &p, "out") ||
        (scratch_obj != Py_None && PyObject_GetBuffer(scratch_obj, &scratch, PyBUF_WRITABLE) < 0)) {
        PyBuffer_Release(&data);
        PyBuffer_Release(&out);
        return NULL;
    }
    gv_decode_info info;
    int err;
    uint8_t *scratch_buf = (uint8_t *)scratch.buf; /* too small a scratch is ignored */
    size_t scratch_len = scratch.buf ? (size_t)scratch.len : 0;
    Py_BEGIN_ALLOW_THREADS
    err = gv_speck_decode((const uint8_t *)data.buf, (size_t)data.len, &p, (float *)out.buf, scratch_buf,
                          scratch_len, &info);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&data);
    PyBuffer_Release(&out);
    if (scratch.buf) PyBuffer_Release(&scratch);
    if (err) return speck_error(err);
    return Py_BuildValue("(Kii)", (unsigned long long)info.bytes_used, info.planes, info.planes_complete);
}

static PyObject *speck_scratch_size(PyObject *self, PyObject *args) {
    gv_speck_params p = {0, 0, 0, -0.0625f, 0};
    (void)self;
    if (!PyArg_ParseTuple(args, "iii", &p.frames, &p.height, &p.width)) return NULL;
    return PyLong_FromSize_t(gv_speck_scratch_size(&p));
}

static PyMethodDef methods[] = {
    {"encode", (PyCFunction)(void (*)(void))speck_encode, METH_VARARGS | METH_KEYWORDS,
     "encode(coefficients, frames, height, width, max_bytes, bias=-0.0625, raw=False) -> (bytes, [(bytes, "
     "sqerr, (x, y, z block sqerr))])\n"
     "Code 3 x frames x height x width float32 coefficients (units of the quantization step)."},
    {"decode", (PyCFunction)(void (*)(void))speck_decode, METH_VARARGS | METH_KEYWORDS,
     "decode(data, frames, height, width, out, bias=-0.0625, raw=False, scratch=None) -> (bytes_used, "
     "planes, "
     "planes_complete)\n"
     "Decode any prefix of a stream into the float32 buffer out; scratch (a writable buffer of\n"
     "scratch_size(frames, height, width) bytes) spares the decoder a fresh allocation."},
    {"scratch_size", (PyCFunction)(void (*)(void))speck_scratch_size, METH_VARARGS,
     "scratch_size(frames, height, width) -> bytes of decoder scratch for that block shape"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_speck", "3D-SPECK C core.", -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__speck(void) {
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    CorruptStream = PyErr_NewException("geovideo.codec.speck._speck.CorruptStream", PyExc_ValueError, NULL);
    if (!CorruptStream || PyModule_AddObjectRef(m, "CorruptStream", CorruptStream) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
