// Directional Taubin smoothing (smooth.h). Compiled without fused multiply-adds, so that each
// operation rounds as numpy's does in smooth.taubin_reference.
#include "smooth.h"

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
