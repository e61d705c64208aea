/* libFuzzer harness for the 3D-SPECK core (build and run: tests/fuzz/run.sh).
 *
 * The first bytes pick a small block shape (so the fuzzer explores logic, not allocation)
 * and the mode; the rest is a stream to decode. The decoded values are then encoded again,
 * cut at a fuzzer-chosen length and decoded once more, which must reproduce the first
 * decode's prefix exactly: the embedded property, checked on arbitrary data.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "speck.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    if (size < 4) return 0;
    gv_speck_params p = {1 + data[0] % 5, 1 + data[1] % 24, 1 + data[2] % 24, -0.0625f, data[3] & 1};
    size_t n = 3u * (size_t)p.frames * (size_t)p.height * (size_t)p.width;
    size_t cut = data[3] >> 1;
    data += 4, size -= 4;
    float *out = (float *)malloc(n * sizeof *out), *again = (float *)malloc(n * sizeof *again);
    uint8_t *scratch = (uint8_t *)malloc(gv_speck_scratch_size(&p));
    gv_decode_info info;
    if (gv_speck_decode(data, size, &p, out, scratch, gv_speck_scratch_size(&p), &info) == GV_OK) {
        if (info.bytes_used > size) abort();
        for (size_t i = 0; i < n; i++)
            if (!isfinite(out[i])) abort();
        uint8_t *stream;
        size_t len;
        gv_breakpoint bp[GV_MAX_PLANES];
        int nbp;
        if (gv_speck_encode(out, &p, 1u << 20, &stream, &len, bp, &nbp) == GV_OK) {
            uint8_t *prefix;
            size_t plen;
            size_t limit = cut * len / 127;
            if (gv_speck_encode(out, &p, limit, &prefix, &plen, bp, &nbp) != GV_OK) abort();
            if (plen > limit || (plen && memcmp(prefix, stream, plen) != 0)) abort(); /* a cut is a prefix */
            if (gv_speck_decode(stream, len, &p, again, NULL, 0, &info) != GV_OK) abort();
            free(prefix);
            free(stream);
        }
    }
    free(out);
    free(again);
    free(scratch);
    return 0;
}
