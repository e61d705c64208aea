/* libFuzzer harness for smooth.h (build and run: tests/fuzz/run.sh smooth; replayed under
 * ASan + UBSan by tests/test_sanitizers.py).
 *
 * The first bytes pick the pixel and smoothed-pixel counts and the passes; the rest fill the
 * pixels (any float: NaN and infinities included) and the indices, mostly in range, the odd
 * one past either end. The passes must return a code of smooth.h, leave the pixels as they
 * were when they refuse an index, and never read or write out of bounds; the pairs of the
 * same pixels as a square image, with offsets that may leave it, must name two distinct
 * offsets for every masked pixel and none elsewhere.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "smooth.h"

static uint8_t byte(const uint8_t *data, size_t size, size_t i) { return size ? data[i % size] : (uint8_t)i; }

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    if (size < 3) return 0;
    const size_t P = 1 + data[0] % 64, M = data[1] % 32;
    const int passes = data[2] % 7;
    data += 3, size -= 3;
    float *x = malloc(3 * P * sizeof *x), *before = malloc(3 * P * sizeof *before);
    int64_t *centre = malloc((M + 1) * sizeof *centre), *nb = malloc((4 * M + 1) * sizeof *nb);
    if (!x || !before || !centre || !nb) abort();
    for (size_t i = 0; i < 3 * P; i++) {
        uint32_t bits = 0;
        for (int k = 0; k < 4; k++) bits = bits << 8 | byte(data, size, 4 * i + (size_t)k);
        memcpy(&x[i], &bits, sizeof bits);
    }
    memcpy(before, x, 3 * P * sizeof *x);
    size_t at = 12 * P;
    for (size_t i = 0; i < 5 * M; i++) {
        const uint8_t b = byte(data, size, at++);
        const int64_t v = b == 255 ? (int64_t)P : b == 254 ? -1 : (int64_t)(b % P);
        if (i < M)
            centre[i] = v;
        else
            nb[i - M] = v;
    }
    const int rc = gv_taubin(x, P, centre, nb, M, passes, 0.6307f, -0.6347f);
    if (rc != GV_SMOOTH_OK && rc != GV_SMOOTH_INDEX && rc != GV_SMOOTH_NOMEM) abort();
    if (rc == GV_SMOOTH_INDEX && memcmp(x, before, 3 * P * sizeof *x)) abort();

    // the pairs of the largest square image the pixels fill, offsets of up to +-8 (past its edges too)
    int N = 1;
    while ((size_t)(N + 1) * (N + 1) <= P) N++;
    static const int count = 16;
    int8_t dirs[2 * 16];
    uint8_t *mask = malloc((size_t)N * N), *out = malloc(2 * (size_t)N * N);
    if (!mask || !out) abort();
    for (int i = 0; i < 2 * count; i++) dirs[i] = (int8_t)(byte(data, size, at++) % 17) - 8;
    for (int i = 0; i < N * N; i++) mask[i] = byte(data, size, at++) & 1;
    gv_choose_pairs(before, N, mask, dirs, count, 16, out);
    for (int i = 0; i < N * N; i++) {
        if (!mask[i] && (out[2 * i] != 16 || out[2 * i + 1] != 16)) abort();
        if (mask[i] && (out[2 * i] >= count || out[2 * i + 1] >= count || out[2 * i] == out[2 * i + 1]))
            abort();
    }
    free(mask), free(out);
    free(x), free(before), free(centre), free(nb);
    return 0;
}
