// The connectivity block's face walk (codec/source/face_walk.py's _walk, FORMAT.md "face
// ranks") in plain C: each face's second and third corners as ranks among the candidates a
// decoder knows at that point. face_walk.py is the reference; the binding is _face_walk.c, the
// fuzzing harness tests/fuzz/fuzz_face_walk.c.
#ifndef GV_FACE_WALK_H
#define GV_FACE_WALK_H

#include <stddef.h>
#include <stdint.h>

#define GV_FW_NEAR   32  // candidates per face from the uv search (face_walk.NEAR)
#define GV_FW_ESCAPE 255 // a rank that says: the corner is in the escape stream

enum {
    GV_FW_OK = 0,
    GV_FW_NOMEM = -1,  // an allocation failed
    GV_FW_ARGS = -2,   // a first corner or a near candidate outside 0 .. V - 1 (or a near one not above it)
    GV_FW_SHORT = 1,   // decoding: the ranks end early
    GV_FW_BADESC = 2,  // decoding: an escape is missing or names no vertex
    GV_FW_BADRANK = 3, // decoding: a rank names no candidate
    GV_FW_CORNERS = 4, // decoding: a face's corners are not distinct, or not above its first
};

// The walk over F faces of a mesh of V vertices at integer places q (V x 2), given each face's
// first corner a (F) and near candidates (F x GV_FW_NEAR, each above a or -1 for none), the faces
// on the side `sign` (+1 or -1) of their first edge in the square.
// Encoding: faces (F x 3) in, ranks (2 F bytes) and escapes (at most 2 F) out, *nesc set.
// Decoding: ranks (nranks bytes) and escapes (nesc) in, faces (F x 3) out.
int gv_face_walk_encode(int64_t V, const int64_t *q, int64_t F, const int64_t *a, const int64_t *near,
                        int sign, const int64_t *faces, uint8_t *ranks, int64_t *escapes, int64_t *nesc);
int gv_face_walk_decode(int64_t V, const int64_t *q, int64_t F, const int64_t *a, const int64_t *near,
                        int sign, const uint8_t *ranks, int64_t nranks, const int64_t *escapes, int64_t nesc,
                        int64_t *faces);

#endif // GV_FACE_WALK_H
