// Post-processing kernels: the OpenCL twins of stitch.stitch, smooth.choose_pairs and one
// pass of smooth.taubin (read those for what they compute).
//
// A GOF is three planes (x, y, z) of T frames of H x W floats, (3, T, H, W) as the inverse
// DWT leaves it, `plane` = T * H * W floats apart; the kernels run on that buffer as it is,
// one frame per global id 2 or a frame at a time. Smoothing works on a float4 copy
// (x, y, z, 0) of one frame at a time, with one choice of pairs for the whole GOF.
//
// As in dwt.cl, work-groups are one work-item and each work-item handles CB pixels of a
// row side by side (CB = 128: the fastest of 32, 128 and 512 for the Taubin pass); PoCL
// then compiles each kernel once, whatever the grid size.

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

// Global size (ceil(W / CB), H): frame t of the GOF as float4 (x, y, z, 0), the layout of
// the smoothing (one load per neighbour instead of three).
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
                const int dy = DY[k], dx = DX[k];
                if (!inside && (y - dy < 0 || y + dy >= H || x - abs(dx) < 0 || x + abs(dx) >= W)) continue;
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

// Global size (ceil(W / CB), H): one Taubin pass over a float4 frame, dst = src + c *
// (mean of the two pairs - src), copying the pixels smoothing leaves alone. Measured on the
// horse's 512^2 frame (2 cores, 50 passes): 86-108 ms with three planes and a direction
// table, 31-42 ms with float4, 26.5 ms skipping the pixels left alone; and a frame at a time, which
// keeps the two float4 frames (8 MB) in cache: a whole 16-frame GOF per launch took 117 ms
// per frame.
__kernel void taubin(__global const float4 *src, __global float4 *dst, __global const int2 *offsets, float c,
                     int W) {
    const int y = get_global_id(1), x0 = get_global_id(0) * CB;
    for (int x = x0; x < min(x0 + CB, W); x++) {
        const int i = y * W + x;
        const int2 o = offsets[i];
        const float4 v = src[i];
        if (o.x == 0) {
            dst[i] = v;
            continue;
        }
        const float4 mean = 0.25f * ((src[i + o.x] + src[i - o.x]) + (src[i + o.y] + src[i - o.y]));
        dst[i] = v + c * (mean - v);
    }
}

// Global size (ceil(W / CB), H): a float4 frame back into frame t of the GOF's planes.
__kernel void planes(__global const float4 *src, __global float *frames, int H, int W, int t, int plane) {
    const int y = get_global_id(1), x0 = get_global_id(0) * CB;
    __global float *dst = frames + t * H * W;
    for (int x = x0; x < min(x0 + CB, W); x++) {
        const int i = y * W + x;
        const float4 v = src[i];
        dst[i] = v.x, dst[plane + i] = v.y, dst[2 * plane + i] = v.z;
    }
}
