/* libFuzzer harness for vertices.h (build and run: tests/fuzz/run.sh vertices; replayed under
 * ASan + UBSan by tests/test_sanitizers.py).
 *
 * The first bytes pick one of the three functions, small counts, and whether the floats are
 * moderate or of any bits (NaN and infinities included); the rest fill the arrays, indices
 * mostly in range, with the odd one past either end. A call must return a code of vertices.h, never read out
 * of bounds, and give finite results where it succeeds on finite input of moderate size.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "vertices.h"

static uint8_t byte(const uint8_t *data, size_t size, size_t i) { return size ? data[i % size] : (uint8_t)i; }

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    if (size < 4) return 0;
    const int op = data[0] % 3, T = 1 + data[1] % 4;
    const int64_t V = data[2] % 40, F = data[3] % 60, HW = 1 + data[1] % 50;
    data += 4, size -= 4;
    const size_t nf = (size_t)(9 * T * (V + HW) + 1), ni = (size_t)(4 * V + 3 * F + 1);
    float *a = malloc(nf * sizeof *a), *out = malloc((size_t)(9 * T * V + 1) * sizeof *out);
    double *c = malloc((size_t)(3 * T * V + 1) * sizeof *c);
    int64_t *idx = malloc(ni * sizeof *idx);
    if (!a || !out || !c || !idx) abort();
    const int wild = data[-4] / 3 % 2; // else every float moderate: exponent -3 .. 4
    int moderate = 1;
    for (size_t i = 0; i < nf; i++) {
        uint32_t bits = 0;
        for (int k = 0; k < 4; k++) bits |= (uint32_t)byte(data, size, 4 * i + k) << (8 * k);
        if (!wild) bits = (bits & 0x807fffffu) | ((((bits >> 23) & 7u) + 124u) << 23);
        memcpy(a + i, &bits, sizeof bits);
        moderate &= isfinite(a[i]) && fabsf(a[i]) < 1e6f;
    }
    for (size_t i = 0; i < (size_t)(3 * T * V); i++) c[i] = a[i % nf];
    const int64_t range = op == 0 ? HW : V;
    for (size_t i = 0; i < ni; i++) {
        const uint8_t b = byte(data, size, i + 7);
        idx[i] = b == 255 ? -1 : b % (range + 1); // = range: one past the end
    }
    int rc = GV_VERTICES_OK;
    size_t produced = 0;
    switch (op) {
    case 0:
        rc = gv_sample(a, T, HW, idx, a + 3 * T * HW, V, out);
        produced = (size_t)(3 * T * V);
        break;
    case 1:
        rc = gv_local_frames(a, T, V, idx, F, T / 3, T - T / 3, out); // the last frames
        produced = (size_t)(9 * (T - T / 3) * V);
        break;
    default:
        gv_to_xyz(a, T, V, c, out);
        produced = (size_t)(3 * T * V);
        break;
    }
    if (rc != GV_VERTICES_OK && rc != GV_VERTICES_RANGE && rc != GV_VERTICES_NOMEM) abort();
    if (rc == GV_VERTICES_OK && moderate)
        for (size_t i = 0; i < produced; i++)
            if (!isfinite(out[i])) abort();
    free(a), free(out), free(c), free(idx);
    return 0;
}
