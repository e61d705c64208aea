// Directional Taubin smoothing (smooth.h). Compiled without fused multiply-adds, so that each
// operation rounds as numpy does in smooth.taubin_reference and smooth.choose_pairs_reference.
#include "smooth.h"

#include <math.h>
#include <stdlib.h>

int gv_taubin(float *x, size_t P, const int64_t *centre, const int64_t *nb, size_t M, int passes,
              float lambda, float mu) {
    for (size_t i = 0; i < M; i++) {
        if (centre[i] < 0 || (size_t)centre[i] >= P) return GV_SMOOTH_INDEX;
        for (int k = 0; k < 4; k++)
            if (nb[4 * i + k] < 0 || (size_t)nb[4 * i + k] >= P) return GV_SMOOTH_INDEX;
    }
    float *mean = malloc((M ? M : 1) * 3 * sizeof(float));
    if (!mean) return GV_SMOOTH_NOMEM;
    for (int pass = 0; pass < passes; pass++) {
        const float c = pass % 2 ? mu : lambda;
        for (size_t i = 0; i < M; i++) {
            const float *a = x + 3 * nb[4 * i], *b = x + 3 * nb[4 * i + 1];
            const float *d = x + 3 * nb[4 * i + 2], *e = x + 3 * nb[4 * i + 3];
            for (int k = 0; k < 3; k++) mean[3 * i + k] = ((a[k] + b[k]) + (d[k] + e[k])) * 0.25f;
        }
        for (size_t i = 0; i < M; i++) {
            float *p = x + 3 * centre[i];
            for (int k = 0; k < 3; k++) p[k] = p[k] + c * (mean[3 * i + k] - p[k]);
        }
    }
    free(mean);
    return GV_SMOOTH_OK;
}

static float distance(const float *a, const float *b) {
    const float x = a[0] - b[0], y = a[1] - b[1], z = a[2] - b[2];
    return sqrtf((x * x + y * y) + z * z);
}

void gv_choose_pairs(const float *frame, int N, const uint8_t *mask, const int8_t *dirs, int count,
                     uint8_t none, uint8_t *out) {
    for (int y = 0; y < N; y++)
        for (int x = 0; x < N; x++) {
            const size_t p = (size_t)y * N + x;
            out[2 * p] = out[2 * p + 1] = none;
            if (!mask[p]) continue;
            float best[2] = {INFINITY, INFINITY};
            int which[2] = {-1, -1};
            for (int k = 0; k < count; k++) {
                const int dy = dirs[2 * k], dx = dirs[2 * k + 1];
                float cost = INFINITY;
                if (y + dy >= 0 && y + dy < N && x + dx >= 0 && x + dx < N && y - dy >= 0 && y - dy < N &&
                    x - dx >= 0 && x - dx < N) {
                    const float *c = frame + 3 * p;
                    cost = distance(frame + 3 * (p + (ptrdiff_t)dy * N + dx), c) +
                           distance(frame + 3 * (p - (ptrdiff_t)dy * N - dx), c);
                    if (isnan(cost)) cost = INFINITY;
                }
                if (which[0] < 0 || cost < best[0]) { // a stable order: the earlier k stays ahead on a tie
                    best[1] = best[0], which[1] = which[0];
                    best[0] = cost, which[0] = k;
                } else if (which[1] < 0 || cost < best[1]) {
                    best[1] = cost, which[1] = k;
                }
            }
            out[2 * p] = (uint8_t)which[0];
            out[2 * p + 1] = (uint8_t)(which[1] < 0 ? which[0] : which[1]);
        }
}
