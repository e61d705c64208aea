// Directional Taubin smoothing of a geometry image (paper, Sect. 4.2.2), in plain C: the
// pairs of smooth.choose_pairs and the passes of smooth.taubin, the same float32 roundings
// (the binding is _smooth.c).
#ifndef GV_SMOOTH_H
#define GV_SMOOTH_H

#include <stddef.h>
#include <stdint.h>

enum {
    GV_SMOOTH_OK = 0,
    GV_SMOOTH_INDEX = -1, // an index lies outside the image
    GV_SMOOTH_NOMEM = -2, // the scratch allocation failed
};

// x: the image's P pixels, xyz each (P * 3 floats), smoothed in place. Pixel centre[i]
// (i < M) moves towards the mean of pixels nb[4 i .. 4 i + 3]: per pass, every mean is taken
// before any pixel moves; `passes` passes alternate the factors lambda, mu, lambda, ...
int gv_taubin(float *x, size_t P, const int64_t *centre, const int64_t *nb, size_t M, int passes,
              float lambda, float mu);

// Each pixel's two best pairs, the passes' neighbours, on the N x N image frame (N * N * 3
// floats): for pixel p where mask[p], out[2 p], out[2 p + 1] are the indices k of the `count`
// (row, column) offsets dirs[2 k], dirs[2 k + 1] whose pixel pair p + offset, p - offset lies
// closest to p (the two 3D distances summed, each the square root of ((x^2 + y^2) + z^2) in
// float32; a pair off the image, or not finite, last), the lower k on a tie; elsewhere `none`.
void gv_choose_pairs(const float *frame, int N, const uint8_t *mask, const int8_t *dirs, int count,
                     uint8_t none, uint8_t *out);

#endif // GV_SMOOTH_H
