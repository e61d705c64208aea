// Stretch-adaptive triangulation of a geometry image (paper, Sect. 4.3, Algorithm 2), in plain C
// (the binding is _triangulate.c, the fuzzing harness tests/fuzz/fuzz_triangulate.c).
#ifndef GV_TRIANGULATE_H
#define GV_TRIANGULATE_H

#include <stddef.h>
#include <stdint.h>

#define GV_TRI_MAX_N 2048

enum {
    GV_TRI_OK = 0,
    GV_TRI_ARGS = -1,  // N outside 2..GV_TRI_MAX_N
    GV_TRI_NOMEM = -2, // an allocation failed
};

// Triangles over the pixels (v = y * N + x) of the N x N geometry image xyz (N * N * 3 floats,
// any values: a NaN or infinite cost ranks last), each edge at most `reach` pixels along a row or column:
// *faces (malloc'd, the caller frees it) holds *nfaces counter-clockwise triples.
int gv_triangulate(const float *xyz, int N, int reach, int32_t **faces, size_t *nfaces);

#endif // GV_TRIANGULATE_H
