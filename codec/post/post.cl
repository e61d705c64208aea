// Post-processing kernels: the OpenCL twins of stitch.stitch, smooth.choose_pairs and one
// pass of smooth.taubin (read those for what they compute).
//
// A GOF is three planes (x, y, z) of T frames of H x W floats, (3, T, H, W) as the inverse
// DWT leaves it, `plane` = T * H * W floats apart; the kernels run on that buffer as it is,
// one frame per global id 2, or (smoothing) on a packed copy of FP frames at a time, with
// one choice of pairs for the whole GOF.
//
// As in dwt.cl, work-groups are one work-item and each work-item handles CB pixels of a
// row side by side (taubin_sweep: a group of four frames, whole rows); PoCL then compiles
// each kernel once, whatever the grid size.

#define CB   128
#define NONE 16
#define FP   (4 * G) // frames per smoothing pass; G is set when building (post_cl.FRAMES_PER_PASS / 4)

// (row, column) offsets of smooth.DIRECTIONS; entry NONE is (0, 0).
__constant int DY[17] = {0, 1, 1, 1, 1, 2, 1, 2, 1, 3, 1, 3, 2, 3, 2, 3, 0};
__constant int DX[17] = {1, 0, 1, -1, 2, 1, -2, -1, 3, 1, -3, -1, 3, 2, -3, -2, 0};

// Global size (n, 1, T): stitch in two kernels, in place. stitch_gather: the mean of each
// perimeter pixel k of each frame (at per[k]) and its image per[map[k]], in all three
// planes, into means (3, T, n); stitch_scatter writes the means back.
__kernel void stitch_gather(__global const float *frames, __global float *means, __global const int *per,
                            __global const int *map, int n, int HW, int plane) {
    const int k = get_global_id(0), t = get_global_id(2), T = plane / HW;
    if (k >= n) return;
    const int a = t * HW + per[k], b = t * HW + per[map[k]];
    for (int c = 0; c < 3; c++)
        means[(c * T + t) * n + k] = 0.5f * (frames[c * plane + a] + frames[c * plane + b]);
}

__kernel void stitch_scatter(__global float *frames, __global const float *means, __global const int *per,
                             int n, int HW, int plane) {
    const int k = get_global_id(0), t = get_global_id(2), T = plane / HW;
    if (k >= n) return;
    for (int c = 0; c < 3; c++) frames[c * plane + t * HW + per[k]] = means[(c * T + t) * n + k];
}

// Global size (ceil(W / CB), H): frame t of the GOF as float4 (x, y, z, 0), what
// choose_pairs reads.
__kernel void xyzw(__global const float *frames, __global float4 *dst, int H, int W, int t, int plane) {
    const int y = get_global_id(1), x0 = get_global_id(0) * CB;
    __global const float *src = frames + t * H * W;
    for (int x = x0; x < min(x0 + CB, W); x++) {
        const int i = y * W + x;
        dst[i] = (float4)(src[i], src[plane + i], src[2 * plane + i], 0.0f);
    }
}

// Global size (ceil(W / CB), H): in the float4 frame p, each pixel's two best
// directions as smooth.choose_pairs picks them (ties to the lower index), written as the
// row-major offsets of the two pairs; 0, 0 for pixels with mask 0 (smoothing leaves them).
__kernel void choose_pairs(__global const float4 *p, __global const uchar *mask, __global int2 *offsets,
                           int H, int W) {
    const int y = get_global_id(1), x0 = get_global_id(0) * CB;
    for (int x = x0; x < min(x0 + CB, W); x++) {
        const int i = y * W + x;
        int k1 = NONE, k2 = NONE;
        if (mask[i]) {
            const float4 v = p[i];
            const bool inside = y >= 3 && y < H - 3 && x >= 3 && x < W - 3; // every pair in the image
            float c1 = INFINITY, c2 = INFINITY;
            for (int k = 0; k < 16; k++) {
                // |dx| as an int: abs() is unsigned in OpenCL C, and x - abs(dx) < 0 never held
                const int dy = DY[k], dx = DX[k], ax = dx < 0 ? -dx : dx;
                if (!inside && (y - dy < 0 || y + dy >= H || x - ax < 0 || x + ax >= W)) continue;
                const int o = dy * W + dx;
                const float c = length(p[i + o] - v) + length(p[i - o] - v);
                if (c < c1) {
                    c2 = c1, k2 = k1, c1 = c, k1 = k;
                } else if (c < c2) {
                    c2 = c, k2 = k;
                }
            }
        }
        offsets[i] = (int2)(DY[k1] * W + DX[k1], DY[k2] * W + DX[k2]);
    }
}

// Smoothing works on FP frames at once (FP = 4 * G), packed in G groups of four: group g
// is a frame-sized array of float16s, pixel i's frames 4g .. 4g + 3 as (x, y, z, 0) each,
// so one load brings a neighbour's four frames (the operator is the same for every frame
// of a GOF: one choice of pairs per GOF).

// Global size (ceil(W / CB), H): frames t0 .. t0 + n - 1 of the GOF, packed, into both
// buffers (slots past n are zeros), so that pixels the passes skip hold their value in both.
__kernel void pack(__global const float *frames, __global float4 *a, __global float4 *b, int H, int W, int t0,
                   int n, int plane) {
    const int y = get_global_id(1), x0 = get_global_id(0) * CB, x1 = min(x0 + CB, W), HW = H * W;
    for (int f = 0; f < FP; f++) { // frame by frame: each plane of the GOF read along a row
        __global const float *src = frames + (t0 + f) * HW + y * W;
        __global float4 *da = a + ((f / 4) * HW + y * W) * 4 + f % 4, *db = b + (da - a);
        for (int x = x0; x < x1; x++) {
            const float4 v = f < n ? (float4)(src[x], src[plane + x], src[2 * plane + x], 0.0f) : 0.0f;
            da[4 * x] = v, db[4 * x] = v;
        }
    }
}

// One Taubin pass over pixels i0 .. i1 - 1 of a packed group, dst = src + c * (mean of the
// two pairs - src); pixels smoothing leaves alone (offsets 0) are skipped: pack made them
// equal in both buffers.
static void taubin_pixels(__global const float16 *src, __global float16 *dst, __global const int2 *offsets,
                          int i0, int i1, float c) {
    for (int i = i0; i < i1; i++) {
        const int2 o = offsets[i];
        if (o.x == 0) continue;
        const float16 v = src[i];
        const float16 mean = 0.25f * ((src[i + o.x] + src[i - o.x]) + (src[i + o.y] + src[i - o.y]));
        dst[i] = v + c * (mean - v);
    }
}

// Global size (ceil(W / CB), H, G): one pass over every group, a into b.
__kernel void taubin_pass(__global const float16 *a, __global float16 *b, __global const int2 *offsets,
                          float c, int H, int W) {
    const int y = get_global_id(1), x0 = get_global_id(0) * CB, g = get_global_id(2) * H * W;
    taubin_pixels(a + g, b + g, offsets, y * W + x0, y * W + min(x0 + CB, W), c);
}

// Global size (G): work-item g runs `passes` passes on group g, c = lambda, mu, lambda, ...,
// alternating between buffers a and b (a first; `passes` even leaves the result in a).
//
// The passes sweep down the rows together, pass p on row y - REACH * p while pass 0 is on
// row y: pass p then reads only rows that pass p - 1 has finished, and overwrites only rows
// of pass p - 1's input that pass p - 1 is done with. The rows in use at once stay in the
// cache, where taubin_pass streams every group through memory every pass; but only G
// work-items run, so post_cl sweeps on devices with no more compute units than that.
#define REACH 3 // the farthest row offset of DIRECTIONS
__kernel void taubin_sweep(__global float16 *a, __global float16 *b, __global const int2 *offsets, int passes,
                           float lambda, float mu, int H, int W) {
    const int HW = H * W;
    __global float16 *const even = a + get_global_id(0) * HW, *const odd = b + get_global_id(0) * HW;
    for (int step = 0; step < H + REACH * (passes - 1); step++) {
        for (int p = max(0, (step - H) / REACH); p < passes && step - REACH * p >= 0; p++) {
            const int y = step - REACH * p;
            if (y < H)
                taubin_pixels(p & 1 ? odd : even, p & 1 ? even : odd, offsets, y * W, (y + 1) * W,
                              p & 1 ? mu : lambda);
        }
    }
}

// Global size (ceil(W / CB), H): the first n packed frames back into frames t0 .. of the GOF.
__kernel void unpack(__global const float4 *src, __global float *frames, int H, int W, int t0, int n,
                     int plane) {
    const int y = get_global_id(1), x0 = get_global_id(0) * CB, x1 = min(x0 + CB, W), HW = H * W;
    for (int f = 0; f < n; f++) { // frame by frame, as pack
        __global const float4 *s = src + ((f / 4) * HW + y * W) * 4 + f % 4;
        __global float *dst = frames + (t0 + f) * HW + y * W;
        for (int x = x0; x < x1; x++) {
            const float4 v = s[4 * x];
            dst[x] = v.x, dst[plane + x] = v.y, dst[2 * plane + x] = v.z;
        }
    }
}
