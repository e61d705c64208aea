// The inverse spatial levels of the 3D DWT (dwt.inverse, paper Sect. 3.2) in plain C: CDF 9/7
// lifting with whole-sample symmetric extension, the same float32 roundings, operation for
// operation, as the numpy reference (dwt._spatial) and dwt.cl (the binding is _dwt.c).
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

#endif // GV_DWT_H
