/* What speck.c, speck_encode.c and speck_decode.c share: the coder's state (sets, lists,
 * models, the significance map) and its helpers. Private to the SPECK core. */
#ifndef GV_SPECK_INTERNAL_H
#define GV_SPECK_INTERNAL_H

#include <assert.h>
#include <math.h>

#include "rangecoder.h"
#include "speck.h"

#define GV_MAX_DEPTH      20  /* a dimension <= 65535 splits at most 16 times */
#define GV_PATTERN_COUNTS 508 /* cumulative counts of the models for k = 2..8: sum of 2^k */

/* A box of one coordinate block: where its first coefficient is, in the coefficients and in
 * the padded significance map, and its extent. */
typedef struct {
    uint32_t idx, map;
    uint16_t nt, ny, nx;
    uint8_t bits; /* encoder: bit length of the largest magnitude in the set */
    uint8_t pad;
} gv_set;

typedef struct {
    gv_set *v;
    size_t n, cap;
} gv_setlist;

typedef struct {
    uint32_t idx; /* into the coefficients */
    uint32_t map; /* into the padded significance map */
} gv_pixel;

typedef struct {
    gv_pixel *v;
    size_t n, cap;
} gv_pixellist;

typedef struct {
    uint32_t idx;
    float value; /* decoder: the coefficient's reconstruction, kept here until the end */
} gv_significant;

typedef struct {
    size_t T, H, W, block; /* block = T * H * W coefficients per coordinate */
    size_t mrow, mplane;   /* strides of the significance map, padded by 1 on every side */
    double bias;
    gv_prob sig[GV_MAX_DEPTH], sigpx[4], sign[3][9], refine[3][2];
    gv_symmodel pat[GV_MAX_DEPTH][7];                  /* k = 2..8 offspring */
    uint32_t counts[GV_MAX_DEPTH * GV_PATTERN_COUNTS]; /* the pattern models' frequencies */
    gv_setlist lis[GV_MAX_DEPTH];
    gv_pixellist lip;
    struct {
        gv_significant *v;
        size_t n, cap;
    } lsp;
    uint8_t *sigmap; /* 1 (positive) or 3 (negative) where significant; 0 elsewhere and on the padding */
    int own_sigmap;  /* allocated here, not the caller's scratch */
    int oom;
    /* encoder */
    gv_enc enc;
    const float *coef;
    uint32_t *mag;
    double sqerr, block_sqerr[3]; /* the error left, of all the blocks and of each */
    /* decoder */
    gv_dec dec;
} gv_speck;

/* Clears `s` and sizes it for a block of shape `p`; the significance map in `scratch` when
 * it holds gv_speck_scratch_size(p) bytes, else allocated. */
int gv_speck_setup(gv_speck *s, const gv_speck_params *p, uint8_t *scratch, size_t scratch_len);
void gv_speck_free(gv_speck *s);
int gv_grow(gv_speck *s, void **v, size_t *cap, size_t item);
uint8_t gv_region_bits(const gv_speck *s, const gv_set *r);
void gv_add_roots(gv_speck *s);

/* Room for one more entry in a list, doubling it when full; 0 (and oom) if it cannot grow. */
#define GV_RESERVE(s, list)                                                                                  \
    ((list)->n < (list)->cap || gv_grow((s), (void **)&(list)->v, &(list)->cap, sizeof *(list)->v))

/* In this header, not speck.c, so that the coders' inner loops inline them. */
static inline void gv_lip_push(gv_speck *s, gv_pixel p) {
    if (GV_RESERVE(s, &s->lip)) s->lip.v[s->lip.n++] = p;
}

static inline void gv_lis_push(gv_speck *s, int depth, const gv_set *r) {
    assert(0 <= depth && depth < GV_MAX_DEPTH); /* each split halves a dimension <= GV_MAX_DIM */
    if (GV_RESERVE(s, &s->lis[depth])) s->lis[depth].v[s->lis[depth].n++] = *r;
}

/* A coefficient becomes significant: it joins the LSP and the significance map. */
static inline void gv_lsp_push(gv_speck *s, gv_pixel p, int negative, float value) {
    s->sigmap[p.map] = negative ? 3 : 1;
    if (GV_RESERVE(s, &s->lsp)) s->lsp.v[s->lsp.n++] = (gv_significant){p.idx, value};
}

static inline size_t set_size(const gv_set *r) { return (size_t)r->nt * r->ny * r->nx; }

static inline gv_pixel pixel_of(const gv_set *r) { return (gv_pixel){r->idx, r->map}; }

/* The coordinate block of coefficient idx, without a division. */
static inline unsigned coord_of(const gv_speck *s, size_t idx) {
    return (unsigned)(idx >= s->block) + (unsigned)(idx >= 2 * s->block);
}

/* How many offspring a set has: every axis longer than 1 is split in two. */
static inline int offspring(const gv_set *r) {
    return (r->nt > 1 ? 2 : 1) * (r->ny > 1 ? 2 : 1) * (r->nx > 1 ? 2 : 1);
}

/* Offspring i of r, in t, y, x order (x fastest); an axis of n > 1 splits at ceil(n / 2). */
static inline void child_of(const gv_speck *s, const gv_set *r, int i, gv_set *o) {
    int sx = r->nx > 1, sy = r->ny > 1; /* whether x, y are split: the low bits of i */
    int cx = i & sx, cy = (i >> sx) & sy, ct = i >> (sx + sy);
    uint32_t ax = (r->nx + 1u) / 2, ay = (r->ny + 1u) / 2, at = (r->nt + 1u) / 2;
    uint32_t dx = cx ? ax : 0, dy = cy ? ay : 0, dt = ct ? at : 0;
    o->idx = r->idx + (uint32_t)((dt * s->H + dy) * s->W + dx);
    o->map = r->map + (uint32_t)(dt * s->mplane + dy * s->mrow + dx);
    o->nx = (uint16_t)(!sx ? r->nx : cx ? r->nx - ax : ax);
    o->ny = (uint16_t)(!sy ? r->ny : cy ? r->ny - ay : ay);
    o->nt = (uint16_t)(r->nt == 1 ? 1 : ct ? r->nt - at : at);
    o->bits = 0;
    o->pad = 0;
}

/* How far ahead in a list the coders ask for what they will read (__builtin_prefetch never
 * faults): the significance map and the coefficients are read all over, and each read would
 * otherwise wait on a cache miss. */
#define GV_PREFETCH 16

/* The significance map around a coefficient: what its pixel_model and sign_model read. */
static inline void gv_prefetch_neighbours(const gv_speck *s, uint32_t map) {
    const uint8_t *m = s->sigmap + map;
    __builtin_prefetch(m);
    __builtin_prefetch(m - s->mrow);
    __builtin_prefetch(m + s->mrow);
    __builtin_prefetch(m - s->mplane);
    __builtin_prefetch(m + s->mplane);
}

/* ProcessS model of a single coefficient: its number of significant neighbours, 0..3+. */
static inline gv_prob *pixel_model(gv_speck *s, uint32_t map) {
    const uint8_t *m = s->sigmap + map;
    unsigned n = (m[-1] & 1u) + (m[1] & 1u) + (m[-(ptrdiff_t)s->mrow] & 1u) + (m[s->mrow] & 1u) +
                 (m[-(ptrdiff_t)s->mplane] & 1u) + (m[s->mplane] & 1u);
    return &s->sigpx[n < 3 ? n : 3];
}

/* Sign model: by coordinate and the signs (none, +, -) of the neighbours at x - 1 and y - 1,
 * which agree with it far more often than not on geometry; this context is ours, not the
 * paper's. */
static inline gv_prob *sign_model(gv_speck *s, gv_pixel p) {
    const uint8_t *m = s->sigmap + p.map;
    unsigned left = (m[-1] + 1u) >> 1, up = (m[-(ptrdiff_t)s->mrow] + 1u) >> 1; /* 0, 1, 3 -> 0, 1, 2 */
    return &s->sign[coord_of(s, p.idx)][3 * left + up];
}

/* Larger sets are modelled by depth alone. A context from the significance of the
 * neighbours of a set's first coefficient was tried: a little fewer bytes at equal error, but
 * markedly slower decoding (its map reads miss the cache), so not kept. */
static inline gv_prob *set_model(gv_speck *s, int depth) {
    assert(0 <= depth && depth < GV_MAX_DEPTH);
    return &s->sig[depth];
}

static inline gv_symmodel *pattern_model(gv_speck *s, int depth, int k) {
    assert(0 <= depth && depth < GV_MAX_DEPTH && 2 <= k && k <= 8);
    return &s->pat[depth][k - 2];
}

static inline unsigned bit_length(uint32_t v) {
    unsigned n = 0;
    while (v) n++, v >>= 1;
    return n;
}

static inline double midpoint(uint32_t mag, int n, double bias) {
    uint32_t m = mag & ~((1u << n) - 1u); /* n <= 30 */
    return (double)m + (0.5 + bias) * (double)(1u << n);
}

#endif /* GV_SPECK_INTERNAL_H */
