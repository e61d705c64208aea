// Post-processing kernels: the OpenCL twins of stitch.stitch, smooth.choose_pairs and one
// pass of smooth.taubin (read those for what they compute).
//
// A GOF is three planes (x, y, z) of T frames of H x W floats, (3, T, H, W) as the inverse
// DWT leaves it, `plane` = T * H * W floats apart; the kernels run on that buffer as it is,
// one frame per global id 2, or (smoothing) on a packed copy of some frames at a time, with
// one choice of pairs for the whole GOF.
//
// As in dwt.cl, work-groups are one work-item and each work-item handles CB pixels of a
// row side by side (taubin_sweep: one coordinate of eight frames, whole rows); PoCL then
// compiles each kernel once, whatever the grid size.

#define CB   128
#define NONE 16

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

// Smoothing works on up to post_cl.FRAMES_PER_PASS frames at once, packed by coordinate,
// three groups (x, y, z) per eight frames or fewer: group g is a frame-sized array of
// float8s, pixel i's coordinate g % 3 in frames 8 (g / 3) .. 8 (g / 3) + 7, so one load
// brings a neighbour's eight frames (the operator is the same for every frame and coordinate
// of a GOF: one choice of pairs per GOF, and the mean of a pixel's pairs is taken coordinate
// by coordinate).

// Global size (ceil(W / CB), H): frames t0 .. t0 + n - 1 of the GOF, packed into a's first
// 3 ceil(n / 8) groups (slots past n are zeros).
__kernel void pack(__global const float *frames, __global float8 *a, int H, int W, int t0, int n, int plane) {
    const int y = get_global_id(1), x0 = get_global_id(0) * CB, x1 = min(x0 + CB, W), HW = H * W;
    for (int g = 0; g < 3 * ((n + 7) / 8); g++) {
        const int t = 8 * (g / 3); // the group's first frame
        __global const float *src = frames + (g % 3) * plane + (t0 + t) * HW + y * W;
        __global float8 *da = a + g * HW + y * W;
        for (int x = x0; x < x1; x++) { // eight rows of the plane read side by side
            float v[8];
            for (int f = 0; f < 8; f++) v[f] = t + f < n ? src[f * HW + x] : 0.0f;
            da[x] = vload8(0, v);
        }
    }
}

// One Taubin pass over pixels i0 .. i1 - 1 of a packed group, dst = src + c * (mean of the
// two pairs - src). Pixels smoothing leaves alone (offsets 0) take the same path, with no
// branch: their mean is exactly src, so they are copied unchanged.
static void taubin_pixels(__global const float8 *src, __global float8 *dst, __global const int2 *offsets,
                          int i0, int i1, float c) {
    for (int i = i0; i < i1; i++) {
        const int2 o = offsets[i];
        const float8 v = src[i];
        const float8 mean = 0.25f * ((src[i + o.x] + src[i - o.x]) + (src[i + o.y] + src[i - o.y]));
        dst[i] = v + c * (mean - v);
    }
}

// Global size (ceil(W / CB), H, groups): one pass over every group, a into b.
__kernel void taubin_pass(__global const float8 *a, __global float8 *b, __global const int2 *offsets,
                          float c, int H, int W) {
    const int y = get_global_id(1), x0 = get_global_id(0) * CB, g = get_global_id(2) * H * W;
    taubin_pixels(a + g, b + g, offsets, y * W + x0, y * W + min(x0 + CB, W), c);
}

// Global size (groups): work-item g runs `passes` passes on group g, c = lambda, mu, lambda, ...,
// alternating between buffers a and b (a first; `passes` even leaves the result in a).
//
// The passes sweep down the rows together, pass p on row y - REACH * p while pass 0 is on
// row y: pass p then reads only rows that pass p - 1 has finished, and overwrites only rows
// of pass p - 1's input that pass p - 1 is done with. The rows in use at once stay in the
// cache, where taubin_pass streams every group through memory every pass; but only one
// work-item a group runs, so post_cl sweeps on devices with no more compute units than that.
#define REACH 3 // the farthest row offset of DIRECTIONS
__kernel void taubin_sweep(__global float8 *a, __global float8 *b, __global const int2 *offsets, int passes,
                           float lambda, float mu, int H, int W) {
    const int HW = H * W;
    __global float8 *const even = a + get_global_id(0) * HW, *const odd = b + get_global_id(0) * HW;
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
__kernel void unpack(__global const float8 *src, __global float *frames, int H, int W, int t0, int n,
                     int plane) {
    const int y = get_global_id(1), x0 = get_global_id(0) * CB, x1 = min(x0 + CB, W), HW = H * W;
    for (int g = 0; g < 3 * ((n + 7) / 8); g++) {
        const int t = 8 * (g / 3), m = min(8, n - t); // the group's first frame, and its frames to write
        __global const float8 *s = src + g * HW + y * W;
        __global float *dst = frames + (g % 3) * plane + (t0 + t) * HW + y * W;
        for (int x = x0; x < x1; x++) { // as pack
            float v[8];
            vstore8(s[x], 0, v);
            for (int f = 0; f < m; f++) dst[f * HW + x] = v[f];
        }
    }
}
