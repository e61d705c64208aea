/* 3D-SPECK (paper, Sect. 3.3, Algorithm 1) over one GOF's coefficients.
 *
 * The block is 3 x frames x height x width float32 coefficients in units of the
 * quantization step (the x, y and z blocks one after the other), coded with one threshold
 * schedule. A stream is one byte (the number of bit-planes, 0..31; 0 for an all-zero block)
 * followed by the range coder's bytes. Any prefix of a stream decodes: the decoder stops
 * at the first decision its bytes do not determine.
 */
#ifndef GV_SPECK_H
#define GV_SPECK_H

#include <stddef.h>
#include <stdint.h>

#define GV_MAX_PLANES 31
#define GV_MAX_DIM    65535
#define GV_MAX_COEFFS 0x7FFFFFFFu

enum {
    GV_OK = 0,
    GV_ERR_ARGS = -1,   /* sizes out of range */
    GV_ERR_NOMEM = -2,  /* an allocation failed */
    GV_ERR_RANGE = -3,  /* a coefficient is NaN or too large for 31 bit-planes */
    GV_ERR_STREAM = -4, /* the stream's first byte names more than GV_MAX_PLANES planes */
};

typedef struct {
    int frames, height, width;
    float bias; /* b of Eqs. (2)-(3), in (-0.5, 0] */
    int raw;    /* write decisions as raw bits instead of range coding them */
} gv_speck_params;

typedef struct {
    uint64_t bytes;        /* stream bytes up to the end of this bit-plane's refinement pass */
    double sqerr;          /* squared error left then, in squared quantization steps */
    double block_sqerr[3]; /* the same of the x, y and z blocks, each on its own */
} gv_breakpoint;

typedef struct {
    uint64_t bytes_used; /* bytes the decoded decisions rest on */
    int planes;          /* bit-planes in the stream */
    int planes_complete; /* bit-planes decoded to the end of their refinement pass */
} gv_decode_info;

/* Encodes until the stream is complete or `max_bytes` bytes are final; the output (malloc'd,
 * the caller frees it) is then cut to at most `max_bytes` and is a prefix of the full stream.
 * `bp` receives one breakpoint per completed bit-plane inside the output (at most
 * GV_MAX_PLANES). */
int gv_speck_encode(const float *coef, const gv_speck_params *p, size_t max_bytes, uint8_t **out,
                    size_t *out_len, gv_breakpoint *bp, int *nbp);

/* Decodes any prefix into `out` (3 x frames x height x width floats, overwritten). `scratch`
 * (may be NULL) is memory for the significance map, at least gv_speck_scratch_size() bytes:
 * a caller that decodes many GOFs of one shape saves the page faults of a fresh map. */
int gv_speck_decode(const uint8_t *data, size_t len, const gv_speck_params *p, float *out, uint8_t *scratch,
                    size_t scratch_len, gv_decode_info *info);

/* Bytes of decoder scratch for a block of this shape (0 if the shape is invalid). */
size_t gv_speck_scratch_size(const gv_speck_params *p);

#endif /* GV_SPECK_H */
