// Geometry at the source vertices of a decoded GOF: bilinear samples of its geometry images,
// each vertex's local frame, and a residual from local components back to x, y, z. The C
// twins of connectivity.sample, refine.local_frames and the end of refine.decode,
// to the bit: the same float32 operations in the same order (build with -ffp-contract=off),
// so that an encoder on either path and a decoder on the other agree on every frame.
#ifndef GV_VERTICES_H
#define GV_VERTICES_H

#include <stdint.h>

enum { GV_VERTICES_OK = 0, GV_VERTICES_NOMEM = 1, GV_VERTICES_RANGE = 2 };

// out (T, V, 3) = sum over the four corners k of planes[c, t][index[k, v]] * weight[k, v],
// planes (3, T, HW); GV_VERTICES_RANGE (nothing written) if an index is outside 0 .. HW - 1.
int gv_sample(const float *planes, int T, int64_t HW, const int64_t *index, const float *weight, int64_t V,
              float *out);

// out (count, V, 3, 3): per frame first .. first + count - 1 and vertex the columns (normal,
// tangent, bitangent) of the mesh positions (T, V, 3) with faces (F, 3), as refine.local_frames
// without twins (the tangents follow the middle frame of all T); GV_VERTICES_RANGE (nothing
// written) if a face names a vertex outside 0 .. V - 1 or the frames are not within 0 .. T - 1.
int gv_local_frames(const float *positions, int T, int64_t V, const int64_t *faces, int64_t F, int first,
                    int count, float *out);

// out (T, V, 3) = float32 of the local components c (3, T, V) back in x, y, z through frames
// (T, V, 3, 3), in double: ((frame column 0 * c0 + column 1 * c1) + column 2 * c2), as the
// end of refine.decode.
void gv_to_xyz(const float *frames, int T, int64_t V, const double *c, float *out);

#endif
