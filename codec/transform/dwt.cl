// 3D DWT kernels: the OpenCL twin of dwt.py (read that file for the transform itself).
//
// A GOF is `slices` = 3 * T planes of H x W floats, plane after plane. One level of the
// 2D transform works on the top-left h x w region of every plane: rows, then columns
// (the inverse: columns, then rows). Each pass goes between the GOF's buffer and a scratch
// buffer of the planes one launch covers: the GOF's planes first, first + 1, ... are the
// scratch's planes 0, 1, ... (one launch may cover some of the planes, to keep the scratch
// small). Outside the region they touch nothing.
//
// Every kernel is launched with work-groups of one work-item: each work-item's inner loops
// run over CB contiguous floats (or a whole row), which the compiler vectorizes, and PoCL
// then compiles one variant per kernel instead of one per grid size (each costs seconds).
//
// Lifting uses whole-sample symmetric extension: sample -1 is sample 1 and sample n is
// sample n - 2, so a boundary sample's two neighbours are the same one.
//
// The inverse is dwt.inverse's float32 arithmetic operation for operation (the same sums in
// the same order, no product and sum contracted into one fma): every decoder gets the same
// floats, which the refinement's local frames need.
#pragma OPENCL FP_CONTRACT OFF

#define ALPHA (-1.586134342059924f)
#define BETA (-0.052980118572961f)
#define GAMMA (0.882911075530934f)
#define DELTA (0.443506852043971f)
#define KAPPA (1.230174104914001f)
#define RSQRT2 (0.70710678118654752f)
#define MAX_T 64

#define CB 16 // columns (or samples) one work-item handles side by side: the vector width (float16)

// One lifting step on a contiguous line r[0..n): odd samples (odd = 1) or even samples
// (odd = 0) get c times the sum of their two neighbours, mirrored at the ends.
static inline void lift_line(__global float *r, int n, float c, int odd) {
    if (odd) {
        const int last = (n & 1) ? n : n - 1; // r[i + 1] exists for odd i < last
        for (int i = 1; i < last; i += 2) r[i] += c * (r[i - 1] + r[i + 1]);
        if (!(n & 1)) r[n - 1] += 2.0f * c * r[n - 2];
    } else {
        r[0] += 2.0f * c * r[1];
        const int last = (n & 1) ? n - 1 : n;
        for (int i = 2; i < last; i += 2) r[i] += c * (r[i - 1] + r[i + 1]);
        if (n & 1) r[n - 1] += 2.0f * c * r[n - 2];
    }
}

// The same step on a column block: row i of the block is p + i * W, cw <= CB columns wide.
static inline void lift_block(__global float *p, int W, int n, int cw, float c, int odd) {
    for (int i = odd; i < n; i += 2) {
        __global float *row = p + (size_t)i * W;
        __global const float *up = p + (size_t)(i > 0 ? i - 1 : 1) * W;
        __global const float *down = p + (size_t)(i + 1 < n ? i + 1 : n - 2) * W;
        for (int k = 0; k < cw; k++) row[k] += c * (up[k] + down[k]);
    }
}

// ---------------------------------------------------------------------------- rows
// One work-item per row (global size: h x slices): lifting in place in `src`, then the
// row is written to `dst` split into low and high halves (the inverse: the reverse).
__kernel void rows_forward(__global float *src, __global float *dst, int H, int W, int w, int first) {
    const size_t s = get_global_id(1), y = get_global_id(0);
    __global float *r = src + ((first + s) * H + y) * W, *o = dst + (s * H + y) * W; // GOF -> scratch
    const int ns = (w + 1) / 2, nd = w / 2;
    if (w >= 2) {
        lift_line(r, w, ALPHA, 1);
        lift_line(r, w, BETA, 0);
        lift_line(r, w, GAMMA, 1);
        lift_line(r, w, DELTA, 0);
    }
    if (w < 2) {
        for (int j = 0; j < w; j++) o[j] = r[j];
        return;
    }
    for (int j = 0; j < ns; j++) o[j] = r[2 * j] * (1.0f / KAPPA);
    for (int j = 0; j < nd; j++) o[ns + j] = r[2 * j + 1] * KAPPA;
}

__kernel void rows_inverse(__global const float *src, __global float *dst, int H, int W, int w, int first) {
    const size_t s = get_global_id(1), y = get_global_id(0);
    __global const float *r = src + (s * H + y) * W; // scratch -> GOF
    __global float *o = dst + ((first + s) * H + y) * W;
    const int ns = (w + 1) / 2, nd = w / 2;
    if (w < 2) {
        for (int j = 0; j < w; j++) o[j] = r[j];
        return;
    }
    for (int j = 0; j < ns; j++) o[2 * j] = r[j] * KAPPA;
    for (int j = 0; j < nd; j++) o[2 * j + 1] = r[ns + j] * (1.0f / KAPPA);
    lift_line(o, w, -DELTA, 0);
    lift_line(o, w, -GAMMA, 1);
    lift_line(o, w, -BETA, 0);
    lift_line(o, w, -ALPHA, 1);
}

// ---------------------------------------------------------------------------- columns
// One work-item per block of CB columns (global size: ceil(w / CB) x slices), so that the
// inner loops run along rows, contiguous and vectorizable.
__kernel void columns_forward(__global float *src, __global float *dst, int H, int W, int h, int w, int first) {
    const int x0 = get_global_id(0) * CB, cw = min(CB, w - x0);
    const size_t s = get_global_id(1);
    __global float *p = src + s * H * W + x0, *o = dst + (first + s) * H * W + x0; // scratch -> GOF
    const int ns = (h + 1) / 2, nd = h / 2;
    if (h < 2) {
        for (int k = 0; k < cw; k++) o[k] = p[k];
        return;
    }
    lift_block(p, W, h, cw, ALPHA, 1);
    lift_block(p, W, h, cw, BETA, 0);
    lift_block(p, W, h, cw, GAMMA, 1);
    lift_block(p, W, h, cw, DELTA, 0);
    for (int j = 0; j < ns; j++)
        for (int k = 0; k < cw; k++) o[(size_t)j * W + k] = p[(size_t)2 * j * W + k] * (1.0f / KAPPA);
    for (int j = 0; j < nd; j++)
        for (int k = 0; k < cw; k++) o[(size_t)(ns + j) * W + k] = p[(size_t)(2 * j + 1) * W + k] * KAPPA;
}

__kernel void columns_inverse(__global const float *src, __global float *dst, int H, int W, int h, int w,
                              int first) {
    const int x0 = get_global_id(0) * CB, cw = min(CB, w - x0);
    const size_t s = get_global_id(1);
    __global const float *p = src + (first + s) * H * W + x0; // GOF -> scratch
    __global float *o = dst + s * H * W + x0;
    const int ns = (h + 1) / 2, nd = h / 2;
    if (h < 2) {
        for (int k = 0; k < cw; k++) o[k] = p[k];
        return;
    }
    for (int j = 0; j < ns; j++)
        for (int k = 0; k < cw; k++) o[(size_t)2 * j * W + k] = p[(size_t)j * W + k] * KAPPA;
    for (int j = 0; j < nd; j++)
        for (int k = 0; k < cw; k++) o[(size_t)(2 * j + 1) * W + k] = p[(size_t)(ns + j) * W + k] * (1.0f / KAPPA);
    lift_block(o, W, h, cw, -DELTA, 0);
    lift_block(o, W, h, cw, -GAMMA, 1);
    lift_block(o, W, h, cw, -BETA, 0);
    lift_block(o, W, h, cw, -ALPHA, 1);
}

// ---------------------------------------------------------------------------- time
// Along time, all levels at once: one work-item per block of CB pixels of one coordinate
// (global size: ceil(H * W / CB) x 3), its T samples in private memory. `filter` 0 is
// orthonormal Haar (an odd last sample stays at the end of the low band), 1 is CDF 9/7,
// 2 multiplies every time series by the T x T matrix `m` (row-major; the KLT's analysis
// matrix forward, its synthesis matrix inverse), which the other two do not read.

// Each sum from 0, over j = 0, 1, ... in turn: written on float16 vectors, which an optimizer
// does not split into partial sums (Intel's CPU compiler does that to the scalar loop over j).
static inline void matrix_time(float (*v)[CB], float (*t)[CB], int T, __global const float *m) {
    for (int i = 0; i < T; i++) {
        float16 sum = (float16)(0.0f);
        for (int j = 0; j < T; j++) sum += m[i * T + j] * vload16(0, v[j]);
        vstore16(sum, 0, t[i]);
    }
    for (int i = 0; i < T; i++)
        for (int k = 0; k < CB; k++) v[i][k] = t[i][k];
}

// One lifting step along time on samples v[0..n) of CB pixels, mirrored as lift_line.
static inline void lift_time(float (*v)[CB], int n, float c, int odd) {
    for (int i = odd; i < n; i += 2) {
        const int a = i > 0 ? i - 1 : 1, b = i + 1 < n ? i + 1 : n - 2;
        for (int k = 0; k < CB; k++) v[i][k] += c * (v[a][k] + v[b][k]);
    }
}

__kernel void time_forward(__global float *x, int T, int levels, int plane, int filter, __global const float *m) {
    const int i0 = get_global_id(0) * CB, cw = min(CB, plane - i0);
    __global float *p = x + (size_t)get_global_id(1) * T * plane + i0;
    float v[MAX_T][CB], t[MAX_T][CB];
    for (int i = 0; i < T; i++)
        for (int k = 0; k < cw; k++) v[i][k] = p[(size_t)i * plane + k];
    if (filter == 2) matrix_time(v, t, T, m);
    for (int l = 0, n = T; filter != 2 && l < levels && n >= 2; l++, n = (n + 1) / 2) {
        const int nd = n / 2, ns = (n + 1) / 2;
        if (filter) {
            lift_time(v, n, ALPHA, 1);
            lift_time(v, n, BETA, 0);
            lift_time(v, n, GAMMA, 1);
            lift_time(v, n, DELTA, 0);
            for (int i = 0; i < ns; i++)
                for (int k = 0; k < CB; k++) t[i][k] = v[2 * i][k] * (1.0f / KAPPA);
            for (int i = 0; i < nd; i++)
                for (int k = 0; k < CB; k++) t[ns + i][k] = v[2 * i + 1][k] * KAPPA;
        } else {
            for (int i = 0; i < nd; i++)
                for (int k = 0; k < CB; k++) {
                    t[i][k] = (v[2 * i][k] + v[2 * i + 1][k]) * RSQRT2;
                    t[ns + i][k] = (v[2 * i][k] - v[2 * i + 1][k]) * RSQRT2;
                }
            if (n & 1)
                for (int k = 0; k < CB; k++) t[ns - 1][k] = v[n - 1][k];
        }
        for (int i = 0; i < n; i++)
            for (int k = 0; k < CB; k++) v[i][k] = t[i][k];
    }
    for (int i = 0; i < T; i++)
        for (int k = 0; k < cw; k++) p[(size_t)i * plane + k] = v[i][k];
}

// The inverse reads the coefficients times `scale`'s weights (factor * tweight[i] * weight[pixel]),
// which saves `scale` its own pass: along time first, then the spatial levels (the two
// commute: one acts along time at each pixel, the other within each plane).
__kernel void time_inverse(__global float *x, int T, int levels, int plane, int filter, __global const float *m,
                           __global const float *weight, __global const float *tweight, float factor) {
    const int i0 = get_global_id(0) * CB, cw = min(CB, plane - i0);
    __global float *p = x + (size_t)get_global_id(1) * T * plane + i0;
    float v[MAX_T][CB], t[MAX_T][CB];
    int len[9];
    len[0] = T;
    for (int l = 0; l < levels; l++) len[l + 1] = (len[l] + 1) / 2;
    for (int i = 0; i < T; i++) {
        const float f = factor * tweight[i];
        for (int k = 0; k < cw; k++) v[i][k] = p[(size_t)i * plane + k] * (f * weight[i0 + k]);
    }
    if (filter == 2) matrix_time(v, t, T, m);
    for (int l = filter == 2 ? -1 : levels - 1; l >= 0; l--) {
        const int n = len[l], nd = n / 2, ns = (n + 1) / 2;
        if (n < 2) continue;
        if (filter) {
            for (int i = 0; i < ns; i++)
                for (int k = 0; k < CB; k++) t[2 * i][k] = v[i][k] * KAPPA;
            for (int i = 0; i < nd; i++)
                for (int k = 0; k < CB; k++) t[2 * i + 1][k] = v[ns + i][k] * (1.0f / KAPPA);
            lift_time(t, n, -DELTA, 0);
            lift_time(t, n, -GAMMA, 1);
            lift_time(t, n, -BETA, 0);
            lift_time(t, n, -ALPHA, 1);
        } else {
            for (int i = 0; i < nd; i++)
                for (int k = 0; k < CB; k++) {
                    t[2 * i][k] = (v[i][k] + v[ns + i][k]) * RSQRT2;
                    t[2 * i + 1][k] = (v[i][k] - v[ns + i][k]) * RSQRT2;
                }
            if (n & 1)
                for (int k = 0; k < CB; k++) t[n - 1][k] = v[ns - 1][k];
        }
        for (int i = 0; i < n; i++)
            for (int k = 0; k < CB; k++) v[i][k] = t[i][k];
    }
    for (int i = 0; i < T; i++)
        for (int k = 0; k < cw; k++) p[(size_t)i * plane + k] = v[i][k];
}

// ---------------------------------------------------------------------------- weights
// x[s, y, x] *= factor * tweight[s % T] * weight[y, x] over all slices s (T frames per
// coordinate); global size: ceil(H * W / CB) x slices. The inverse does this in time_inverse,
// where it runs along time.
__kernel void scale(__global float *x, __global const float *weight, __global const float *tweight, float factor,
                    int plane, int T) {
    const int i0 = get_global_id(0) * CB, cw = min(CB, plane - i0);
    const size_t s = get_global_id(1);
    __global float *p = x + s * plane + i0;
    const float f = factor * tweight[s % T];
    for (int k = 0; k < cw; k++) p[k] *= f * weight[i0 + k];
}
