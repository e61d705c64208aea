/* libFuzzer harness for face_walk.h (build and run: tests/fuzz/run.sh face_walk; replayed under
 * ASan + UBSan by tests/test_sanitizers.py).
 *
 * The first bytes pick a small mesh's vertex and face counts and the orientation, then its places;
 * the bytes after them are the faces stream, any bytes (every byte string is some sequence of
 * decisions to the range decoder). Decoding must end with a code, never a crash; the faces it
 * gives must lie in the mesh with distinct corners, and encoding them again (in canonical order)
 * must decode to them.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "face_walk.h"

static int by_face(const void *pa, const void *pb) {
    const int64_t *a = pa, *b = pb;
    for (int k = 0; k < 3; k++)
        if (a[k] != b[k]) return a[k] < b[k] ? -1 : 1;
    return 0;
}

// Each face turned so that its smallest corner comes first (orientation kept), then sorted.
static void canonical(int64_t *faces, int64_t F) {
    for (int64_t i = 0; i < F; i++) {
        int64_t *t = faces + 3 * i;
        while (t[0] > t[1] || t[0] > t[2]) {
            const int64_t a = t[0];
            t[0] = t[1], t[1] = t[2], t[2] = a;
        }
    }
    qsort(faces, (size_t)F, 3 * sizeof(int64_t), by_face);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    if (size < 3) return 0;
    const int64_t V = 3 + data[0] % 40, F = 1 + data[1] % 16;
    const int sign = data[2] & 1 ? 1 : -1;
    data += 3, size -= 3;
    int64_t *q = malloc(2 * V * sizeof *q), *faces = malloc(3 * F * sizeof *faces),
            *again = malloc(3 * F * sizeof *again);
    if (!q || !faces || !again) abort();
    for (int64_t v = 0; v < 2 * V; v++) q[v] = size ? data[v % size] % 16 : v;
    const size_t skip = size < (size_t)(2 * V) ? size : (size_t)(2 * V); // short inputs reuse place bytes
    int rc = gv_face_walk_decode(V, q, sign, F, data + skip, size - skip, faces);
    if (rc == GV_FW_NOMEM || rc == GV_FW_ARGS) abort();
    if (rc == GV_FW_OK) {
        for (int64_t i = 0; i < 3 * F; i++)
            if (faces[i] < 0 || faces[i] >= V) abort();
        for (int64_t i = 0; i < F; i++) {
            const int64_t *t = faces + 3 * i;
            if (t[0] == t[1] || t[1] == t[2] || t[2] == t[0]) abort();
        }
        canonical(faces, F);
        uint8_t *code = NULL;
        size_t len = 0;
        if (gv_face_walk_encode(V, q, sign, F, faces, &code, &len) != GV_FW_OK) abort();
        if (gv_face_walk_decode(V, q, sign, F, code, len, again) != GV_FW_OK) abort();
        canonical(again, F);
        if (memcmp(faces, again, 3 * F * sizeof *faces)) abort();
        free(code);
    }
    free(q), free(faces), free(again);
    return 0;
}
