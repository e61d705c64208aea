/* libFuzzer harness for geometry.h (build and run: tests/fuzz/run.sh; replayed under ASan +
 * UBSan by tests/test_sanitizers.py).
 *
 * The first bytes pick one of the four kernels and small counts (so the fuzzer explores
 * logic, not allocation); the rest fills the arrays, doubles and indices alike, out-of-range
 * indices and NaNs included. Every call must return a code of geometry.h, never read out of
 * bounds, and give finite, non-negative distances where it succeeds on finite input.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "geometry.h"

/* Fills `count` items of `item` bytes from the input, cycling through it (zeros when empty). */
static void fill(void *dst, size_t count, size_t item, const uint8_t *data, size_t size) {
    uint8_t *d = dst;
    for (size_t i = 0; i < count * item; i++) d[i] = size ? data[i % size] : 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    if (size < 4) return 0;
    int op = data[0] % 4;
    int64_t n = data[1] % 48, F = 1 + data[2] % 24, k = 1 + data[3] % 4, V = 3 + data[1] % 29;
    data += 4, size -= 4;
    double *a = malloc((size_t)(9 * (n + F + V) + 8) * sizeof(double));
    double *b = malloc((size_t)(9 * (n + F + V) + 8) * sizeof(double));
    int64_t *idx = malloc((size_t)(3 * F + n * k + 1) * sizeof(int64_t));
    double *out = malloc((size_t)(2 * V + n + 1) * sizeof(double));
    if (!a || !b || !idx || !out) abort();
    fill(a, (size_t)(9 * (n + F + V)), sizeof(double), data, size);
    fill(b, (size_t)(9 * (n + F + V)), sizeof(double), data + size / 2, size - size / 2);
    fill(idx, (size_t)(3 * F + n * k), sizeof(int64_t), data, size);
    int finite = 1;
    for (int64_t i = 0; i < 9 * (n + F); i++) finite &= isfinite(a[i]) && fabs(a[i]) < 1e150;
    double t = 0.0, energy = 0.0;
    int err = GV_GEO_OK;
    switch (op) {
    case 0:
        for (int64_t i = 0; i < n * k; i++)
            idx[i] = (uint64_t)idx[i] % (uint64_t)(F + 2); /* some out of range */
        err = gv_triangle_sqdist(a, n, a + 3 * n, F, idx, k, out);
        break;
    case 1:
        for (int64_t i = 0; i < 3 * F; i++) idx[i] = (uint64_t)idx[i] % (uint64_t)(V + 1);
        err = gv_stretch_energy(a, V, idx, F, b, out, &energy);
        break;
    case 2: {
        gv_bvh *tree = gv_bvh_build(a + 3 * n, F, &err);
        if (tree) {
            err = gv_bvh_sqdist(tree, a, n, out);
            gv_bvh_free(tree);
        }
        if (err == GV_GEO_OK && finite)
            for (int64_t i = 0; i < n; i++)
                if (!(out[i] >= 0)) abort();
        break;
    }
    default:
        for (int64_t i = 0; i < 3 * F; i++) idx[i] = (uint64_t)idx[i] % (uint64_t)(V + 1);
        err = gv_max_step(a, b, V, idx, F, &t);
        if (err == GV_GEO_OK && !(t > 0)) abort(); /* the least positive root, or inf */
    }
    if (err != GV_GEO_OK && err != GV_GEO_INDEX && err != GV_GEO_ARGS) abort();
    free(a);
    free(b);
    free(idx);
    free(out);
    return 0;
}
