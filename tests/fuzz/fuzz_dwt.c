/* libFuzzer harness for dwt.h (build and run: tests/fuzz/run.sh dwt; replayed under ASan +
 * UBSan by tests/test_sanitizers.py).
 *
 * The first bytes pick the image count and size (1 to 40 each side), the levels (0 to 9, one
 * past GV_DWT_MAX_LEVELS) and the level of detail (up to one past the levels); the rest fill
 * the pixels (any float: NaN and infinities included). The inverse must refuse exactly the
 * levels out of range, leaving the pixels as they were, and never read or write out of bounds.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "dwt.h"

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
    const int rc = gv_cdf97_inverse_2d(x, count, h, w, levels, lod);
    const int refused = levels > GV_DWT_MAX_LEVELS || lod > levels;
    if (refused != (rc == GV_DWT_ARGS) || (rc != GV_DWT_OK && rc != GV_DWT_ARGS && rc != GV_DWT_NOMEM))
        abort();
    if (rc != GV_DWT_OK && memcmp(x, before, n * sizeof *x)) abort();
    free(x);
    free(before);
    return 0;
}
