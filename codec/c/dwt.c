// See dwt.h. Compiled with -ffp-contract=off: every product and sum is rounded to float32 on
// its own, as numpy rounds each operation of the reference.
#include "dwt.h"

#include <stdlib.h>
#include <string.h>

// The lifting constants of dwt.py, as numpy rounds them against a float32 array.
static const float ALPHA = (float)-1.586134342059924;
static const float BETA = (float)-0.052980118572961;
static const float GAMMA = (float)0.882911075530934;
static const float DELTA = (float)0.443506852043971;
static const float KAPPA = (float)1.230174104914001;

// o -= c (l + r) on m floats.
static inline void update(float *o, const float *l, const float *r, float c, size_t m) {
    for (size_t j = 0; j < m; j++) o[j] = o[j] - c * (l[j] + r[j]);
}

// The four lifting steps on the ns even lines s and the nd odd lines d (ns - nd is 0 or 1, nd
// >= 1), m floats each, contiguous, by whole-sample symmetric extension: d[-1] mirrors to d[0],
// d[nd] to d[nd - 1] and s[ns] to s[ns - 1] (dwt._left_sums and dwt._right_sums).
static inline void lift(float *s, float *d, int ns, int nd, size_t m) {
    const float steps[4] = {DELTA, GAMMA, BETA, ALPHA};
    for (int k = 0; k < 4; k += 2) {
        update(s, d, d, steps[k], m); // s[i] -= c (d[i - 1] + d[i])
        for (int i = 1; i < nd; i++) update(s + i * m, d + (i - 1) * m, d + i * m, steps[k], m);
        if (ns > nd) update(s + nd * m, d + (nd - 1) * m, d + (nd - 1) * m, steps[k], m);
        for (int i = 0; i < ns - 1; i++)
            update(d + i * m, s + i * m, s + (i + 1) * m, steps[k + 1], m); // d[i] -= ...
        if (nd == ns) update(d + (nd - 1) * m, s + (ns - 1) * m, s + (ns - 1) * m, steps[k + 1], m);
    }
}

// One inverse level of the n x m block at x (rows `stride` floats apart) along its columns:
// rows [low | high] -> interleaved, whole rows at a time. tmp holds n * m floats.
static void inverse_columns(float *x, size_t stride, int n, size_t m, float *tmp) {
    const int ns = (n + 1) / 2, nd = n / 2;
    const float k = KAPPA, ik = 1.0f / KAPPA;
    float *s = tmp, *d = tmp + ns * m;
    for (int i = 0; i < n; i++) {
        const float f = i < ns ? k : ik;
        for (size_t j = 0; j < m; j++) tmp[i * m + j] = x[i * stride + j] * f;
    }
    lift(s, d, ns, nd, m);
    for (int i = 0; i < ns; i++) memcpy(x + 2 * i * stride, s + i * m, m * sizeof(float));
    for (int i = 0; i < nd; i++) memcpy(x + (2 * i + 1) * stride, d + i * m, m * sizeof(float));
}

// One inverse level of the n floats at x along the row: [low | high] -> interleaved.
static void inverse_row(float *x, int n, float *tmp) {
    const int ns = (n + 1) / 2, nd = n / 2;
    const float k = KAPPA, ik = 1.0f / KAPPA;
    float *s = tmp, *d = tmp + ns;
    for (int i = 0; i < ns; i++) s[i] = x[i] * k;
    for (int i = 0; i < nd; i++) d[i] = x[ns + i] * ik;
    lift(s, d, ns, nd, 1);
    for (int i = 0; i < nd; i++) {
        x[2 * i] = s[i];
        x[2 * i + 1] = d[i];
    }
    if (ns > nd) x[n - 1] = s[ns - 1];
}

int gv_cdf97_inverse_2d(float *x, size_t count, int h, int w, int levels, int lod) {
    int hl[GV_DWT_MAX_LEVELS + 1], wl[GV_DWT_MAX_LEVELS + 1];
    if (h < 1 || w < 1 || levels < 0 || levels > GV_DWT_MAX_LEVELS || lod < 0 || lod > levels)
        return GV_DWT_ARGS;
    hl[0] = h;
    wl[0] = w;
    for (int l = 0; l < levels; l++) {
        hl[l + 1] = (hl[l] + 1) / 2;
        wl[l + 1] = (wl[l] + 1) / 2;
    }
    float *tmp = malloc((size_t)h * (size_t)w * sizeof(float));
    if (tmp == NULL) return GV_DWT_NOMEM;
    for (size_t c = 0; c < count; c++) {
        float *image = x + c * (size_t)h * (size_t)w;
        for (int l = levels - 1; l >= lod; l--) { // dwt._spatial: columns, then rows, of the level's block
            const int a = hl[l], b = wl[l];
            if (a >= 2) inverse_columns(image, (size_t)w, a, (size_t)b, tmp);
            if (b >= 2)
                for (int r = 0; r < a; r++) inverse_row(image + (size_t)r * w, b, tmp);
        }
    }
    free(tmp);
    return GV_DWT_OK;
}

enum { TIME_CHUNK = 256 }; // samples whose t sums gv_along_time holds at once (in L1)

int gv_along_time(const float *x, float *out, const float *m, int t, size_t n) {
    if (t < 1) return GV_DWT_ARGS;
    float *acc = malloc((size_t)t * TIME_CHUNK * sizeof(float));
    if (acc == NULL) return GV_DWT_NOMEM;
    for (size_t p0 = 0; p0 < n; p0 += TIME_CHUNK) {
        const size_t q = n - p0 < TIME_CHUNK ? n - p0 : TIME_CHUNK;
        memset(acc, 0, (size_t)t * TIME_CHUNK * sizeof(float));
        for (int j = 0; j < t; j++) { // term j of every sum, in turn: m[i][j] x[j], rounded, then added
            const float *restrict xj = x + (size_t)j * n + p0;
            for (int i = 0; i < t; i++) {
                const float mij = m[(size_t)i * t + j];
                float *restrict a = acc + (size_t)i * TIME_CHUNK;
                for (size_t p = 0; p < q; p++) a[p] = a[p] + mij * xj[p];
            }
        }
        for (int i = 0; i < t; i++)
            memcpy(out + (size_t)i * n + p0, acc + (size_t)i * TIME_CHUNK, q * sizeof(float));
    }
    free(acc);
    return GV_DWT_OK;
}
