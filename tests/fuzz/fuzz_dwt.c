/* libFuzzer harness for dwt.h (build and run: tests/fuzz/run.sh dwt; replayed under ASan +
 * UBSan by tests/test_sanitizers.py).
 *
 * The first bytes pick the image count and size (1 to 40 each side), the levels (0 to 9, one
 * past GV_DWT_MAX_LEVELS) and the level of detail (up to one past the levels); the rest fill
 * the pixels (any float: NaN and infinities included). The inverse must refuse exactly the
 * levels out of range, leaving the pixels as they were, and never read or write out of bounds.
 * The same pixels, as t series (t of 1 to 5, from the pixel count), then go along time through a
 * matrix made of the last pixels: into a buffer of their own and in place, each the sums of a
 * plain loop.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "dwt.h"

// Whether a and b hold the same floats, any NaN matching any NaN.
static int same(const float *a, const float *b, size_t n) {
    for (size_t i = 0; i < n; i++)
        if (!(isnan(a[i]) && isnan(b[i])) && memcmp(&a[i], &b[i], sizeof a[i])) return 0;
    return 1;
}

static void along_time(const float *x, size_t n) {
    const int t = 1 + (int)(n % 5);
    const size_t len = n / (size_t)t;
    if ((size_t)t * (size_t)t > n) return;
    const float *m = x + n - (size_t)t * (size_t)t;
    float *out = malloc((size_t)t * len * sizeof *out), *plain = malloc((size_t)t * len * sizeof *plain),
          *inplace = malloc((size_t)t * len * sizeof *inplace);
    if (!out || !plain || !inplace) abort();
    for (int i = 0; i < t; i++)
        for (size_t p = 0; p < len; p++) {
            float a = 0.0f;
            for (int j = 0; j < t; j++) a = a + m[i * t + j] * x[(size_t)j * len + p];
            plain[(size_t)i * len + p] = a;
        }
    memcpy(inplace, x, (size_t)t * len * sizeof *x);
    if (gv_along_time(x, out, m, t, len) != GV_DWT_OK ||
        gv_along_time(inplace, inplace, m, t, len) != GV_DWT_OK)
        abort();
    if (!same(out, plain, (size_t)t * len) || !same(inplace, plain, (size_t)t * len)) abort();
    if (gv_along_time(x, out, m, 0, len) != GV_DWT_ARGS) abort();
    free(out);
    free(plain);
    free(inplace);
}

static uint8_t byte(const uint8_t *data, size_t size, size_t i) { return size ? data[i % size] : (uint8_t)i; }

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    if (size < 5) return 0;
    const size_t count = 1 + data[0] % 3;
    const int h = 1 + data[1] % 40, w = 1 + data[2] % 40, levels = data[3] % 10, lod = data[4] % (levels + 2);
    data += 5, size -= 5;
    const size_t n = count * (size_t)h * (size_t)w;
    float *x = malloc(n * sizeof *x), *before = malloc(n * sizeof *before);
    if (!x || !before) abort();
    for (size_t i = 0; i < n; i++) {
        uint32_t bits = 0;
        for (int k = 0; k < 4; k++) bits = bits << 8 | byte(data, size, 4 * i + (size_t)k);
        memcpy(&x[i], &bits, sizeof bits);
    }
    memcpy(before, x, n * sizeof *x);
    along_time(x, n);
    const int rc = gv_cdf97_inverse_2d(x, count, h, w, levels, lod);
    const int refused = levels > GV_DWT_MAX_LEVELS || lod > levels;
    if (refused != (rc == GV_DWT_ARGS) || (rc != GV_DWT_OK && rc != GV_DWT_ARGS && rc != GV_DWT_NOMEM))
        abort();
    if (rc != GV_DWT_OK && memcmp(x, before, n * sizeof *x)) abort();
    free(x);
    free(before);
    return 0;
}
