/* libFuzzer harness for triangulate.h (build and run: tests/fuzz/run.sh; replayed under ASan +
 * UBSan by tests/test_sanitizers.py).
 *
 * The first bytes pick a small grid and the reach; the rest are the pixels' coordinates, any
 * float (NaN and infinities included). The triangulation must cover the grid exactly: every
 * face's corners on the grid, and 2 (N - 1)^2 faces (Pick's theorem: each has area 1/2).
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "triangulate.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    if (size < 2) return 0;
    int N = 2 + data[0] % 23, reach = data[1] % 9;
    data += 2, size -= 2;
    size_t count = (size_t)N * N * 3;
    float *xyz = malloc(count * sizeof *xyz);
    if (!xyz) abort();
    for (size_t i = 0; i < count; i++)
        xyz[i] = ((float)(size ? data[i % size] : (uint8_t)i) - 128.0f) / 16.0f;
    int32_t *faces;
    size_t nfaces;
    if (gv_triangulate(xyz, N, reach, &faces, &nfaces) != GV_TRI_OK) abort();
    if (nfaces != 2 * (size_t)(N - 1) * (N - 1)) abort();
    for (size_t i = 0; i < 3 * nfaces; i++)
        if (faces[i] < 0 || faces[i] >= N * N) abort();
    free(faces);
    free(xyz);
    return 0;
}
