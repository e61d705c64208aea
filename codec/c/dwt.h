// The inverse of the 3D DWT (dwt.inverse, paper Sect. 3.2) in plain C: the KLT's synthesis
// along time and the spatial levels, CDF 9/7 lifting with whole-sample symmetric extension,
// with the same float32 roundings, operation for operation, as the numpy reference
// (dwt._along_time_in_order, dwt._spatial) and dwt.cl (the binding is _dwt.c).
#ifndef GV_DWT_H
#define GV_DWT_H

#include <stddef.h>

enum {
    GV_DWT_OK = 0,
    GV_DWT_NOMEM = -1, // the scratch allocation failed
    GV_DWT_ARGS = -2,  // a size or level out of range
};

#define GV_DWT_MAX_LEVELS 8 // dwt.MAX_LEVELS

// The `count` images of h x w floats at x, one after another, each synthesized in place from
// its `levels`-level Mallat layout, coarse level first, the `lod` finest levels left out
// (h, w >= 1; 0 <= lod <= levels <= GV_DWT_MAX_LEVELS).
int gv_cdf97_inverse_2d(float *x, size_t count, int h, int w, int levels, int lod);

// out = m x along time: each of the n series of the t x n floats at x (frame after frame) times
// the t x t matrix m (row-major), each sum from 0 over j = 0, 1, ... in turn (t >= 1). out may
// be x; otherwise the two do not overlap.
int gv_along_time(const float *x, float *out, const float *m, int t, size_t n);

#endif // GV_DWT_H
