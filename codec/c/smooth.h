// Directional Taubin smoothing of a geometry image (paper, Sect. 4.2.2), in plain C: the
// passes of smooth.taubin, the same float32 roundings (the binding is _smooth.c).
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

#endif // GV_SMOOTH_H
