// The connectivity block's faces stream (FORMAT.md "faces"; codec/source/face_walk.py's _walk is
// the reference) in plain C: a walk across the mesh's edges, each new face's third corner ranked
// among the vertices the decoder knows to be likely there, range-coded (rangecoder.h). The binding
// is _face_walk.c, the fuzzing harness tests/fuzz/fuzz_face_walk.c.
#ifndef GV_FACE_WALK_H
#define GV_FACE_WALK_H

#include <stddef.h>
#include <stdint.h>

#define GV_FW_NEAR       24 // vertices nearest the predicted corner that are candidates (face_walk.NEAR)
#define GV_FW_RANKS      31 // ranks 0 .. 30 name a candidate; rank 31 is an escape (face_walk.RANKS)
#define GV_FW_GAMMA      32 // most bits a gamma-coded number may have (face_walk.GAMMA)
#define GV_FW_FRONT_SCAN 64 // a vertex's first neighbours that can be front candidates (face_walk.FRONT_SCAN)
#define GV_FW_LEAF    16  // a square of the nearest-vertex search with this many vertices or fewer is a leaf
#define GV_FW_NEW     11  // the weight of an unvisited candidate's squared distance (face_walk.NEW)
#define GV_FW_VISITED 100 // and of a visited one's, not on the front (face_walk.VISITED)

enum {
    GV_FW_OK = 0,
    GV_FW_NOMEM = -1,     // an allocation failed
    GV_FW_ARGS = -2,      // more than 2^24 vertices, a place off the grid, or (encoding) a face outside
                          // 0 .. V - 1, with equal corners, or not in canonical order
    GV_FW_SHORT = 1,      // decoding: the stream ends before its faces do
    GV_FW_SEED = 2,       // decoding: a seed face's corners lie outside the mesh or are not distinct
    GV_FW_RANK = 3,       // decoding: a rank names no candidate
    GV_FW_ESCAPE = 4,     // decoding: an escaped corner lies outside the mesh or on the edge it closes
    GV_FW_GAMMA_LONG = 5, // decoding: a number longer than GV_FW_GAMMA bits
};

// The walk over the F faces of a mesh of V vertices at integer places q (V x 2, each coordinate in
// 0 .. 2^24 - 1, V <= 2^24), most faces on the side `sign` (+1 or -1) of their first edge in the square.
// Encoding: faces (F x 3) in canonical order (each face's smallest corner first, sorted), out a
// buffer *out of *len bytes that the caller frees. Decoding: the stream in, the faces (F x 3) out,
// in the order the walk meets them.
int gv_face_walk_encode(int64_t V, const int64_t *q, int sign, int64_t F, const int64_t *faces, uint8_t **out,
                        size_t *len);
int gv_face_walk_decode(int64_t V, const int64_t *q, int sign, int64_t F, const uint8_t *data, size_t len,
                        int64_t *faces);

#endif // GV_FACE_WALK_H
