/* libFuzzer harness for face_walk.h (build and run: tests/fuzz/run.sh face_walk; replayed under
 * ASan + UBSan by tests/test_sanitizers.py).
 *
 * The first bytes pick a small mesh's vertex and face counts and the orientation; places, first
 * corners and near candidates come from the bytes after them (as valid as the Python side makes
 * them), then the ranks and escapes, any bytes. Decoding must end with a code, never a crash; the
 * faces it gives must lie above their first corners, and encoding them again must decode to them.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "face_walk.h"

static uint8_t byte(const uint8_t *data, size_t size, size_t i) { return size ? data[i % size] : (uint8_t)i; }

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    if (size < 3) return 0;
    const int64_t V = 3 + data[0] % 40, F = 1 + data[1] % 12;
    const int sign = data[2] & 1 ? 1 : -1, cut = data[2] & 2;
    data += 3, size -= 3;
    int64_t *q = malloc(2 * V * sizeof *q), *a = malloc(F * sizeof *a),
            *near = malloc(F * GV_FW_NEAR * sizeof *near);
    int64_t *faces = malloc(3 * F * sizeof *faces), *again = malloc(3 * F * sizeof *again);
    int64_t *escapes = malloc((2 * F + 8) * sizeof *escapes);
    uint8_t *ranks = malloc(2 * F), *again_ranks = malloc(2 * F);
    if (!q || !a || !near || !faces || !again || !escapes || !ranks || !again_ranks) abort();
    size_t at = 0;
    for (int64_t v = 0; v < 2 * V; v++) q[v] = byte(data, size, at++) % 16;
    for (int64_t i = 0, first = 0; i < F; i++) {
        first = (first + byte(data, size, at++) % 2) % (V - 2);
        a[i] = first;
        for (int k = 0; k < GV_FW_NEAR; k++) {
            const uint8_t b = byte(data, size, at++);
            near[i * GV_FW_NEAR + k] = (b & 0xC0) == 0xC0 ? -1 : first + 1 + b % (V - first - 1);
        }
    }
    // mostly small ranks (most decode), sometimes any byte, sometimes cut short
    const int64_t nranks = cut ? (int64_t)(byte(data, size, at) % (2 * F)) : 2 * F;
    for (int64_t i = 0; i < nranks; i++) {
        const uint8_t b = byte(data, size, at++);
        ranks[i] = b < 240 ? b % 2 : b < 252 ? b - 236 : 255;
    }
    int64_t nesc = byte(data, size, at++) % 8;
    for (int64_t i = 0; i < nesc; i++) escapes[i] = byte(data, size, at++) % (V + 2);
    int rc = gv_face_walk_decode(V, q, F, a, near, sign, ranks, nranks, escapes, nesc, faces);
    if (rc == GV_FW_NOMEM || rc == GV_FW_ARGS) abort();
    if (rc == GV_FW_OK) {
        for (int64_t i = 0; i < F; i++)
            if (faces[3 * i] != a[i] || faces[3 * i + 1] <= a[i] || faces[3 * i + 2] <= a[i] ||
                faces[3 * i + 1] >= V || faces[3 * i + 2] >= V || faces[3 * i + 1] == faces[3 * i + 2])
                abort();
        if (gv_face_walk_encode(V, q, F, a, near, sign, faces, ranks, escapes, &nesc) != GV_FW_OK) abort();
        if (gv_face_walk_decode(V, q, F, a, near, sign, ranks, 2 * F, escapes, nesc, again) != GV_FW_OK)
            abort();
        if (memcmp(faces, again, 3 * F * sizeof *faces)) abort();
    }
    free(q), free(a), free(near), free(faces), free(again), free(escapes), free(ranks), free(again_ranks);
    return 0;
}
