/* 3D-SPECK encoder and decoder (paper, Sect. 3.3). See speck.h for the stream.
 *
 * Sets are boxes of one coordinate block. A set splits every axis longer than 1 at
 * ceil(n / 2) (the low band's length, so splits follow the subbands): 8 offspring while it
 * spans several frames, 4 after, fewer on thin boxes.
 *
 * The LIS is kept as one list of single coefficients (the LIP) and one list of larger sets
 * per split depth. A sorting pass visits the sets in increasing size (Sect. 3.3.3): the LIP
 * first, then the deepest sets up to the three roots, each list in the order its entries
 * were added. Offspring of a set split at depth d go to depth d + 1 or to the LIP, which
 * the pass has already visited, so they wait for the next pass as Algorithm 1 says.
 *
 * Models (Sect. 3.3.4): the significance pattern of the k offspring of a set split at depth
 * d is one symbol (pattern - 1; a split set has a significant offspring) of an adaptive
 * frequency model per (d, k); ProcessS significance has a binary model per depth, and for
 * single coefficients one per count of significant neighbours (x, y, t +- 1; 0..3+); signs
 * have a model per coordinate and signs of the x - 1 and y - 1 neighbours, refinement bits
 * per coordinate and whether it is the coefficient's first refinement. The neighbour and first-refinement
 * contexts are ours, not the paper's (see tests/bench/codec.py for what the coder gains over raw bits).
 *
 * Reconstruction (Eqs. 2-3): a magnitude known to lie in [m, m + 2^n) is m + (0.5 + b) 2^n.
 */
#include "speck_internal.h"

size_t gv_speck_scratch_size(const gv_speck_params *p) {
    if (p->frames < 1 || p->height < 1 || p->width < 1) return 0;
    return (size_t)(3ull * (p->frames + 2ull) * (p->height + 2ull) * (p->width + 2ull)); /* 1-cell border */
}

int gv_speck_setup(gv_speck *s, const gv_speck_params *p, uint8_t *scratch, size_t scratch_len) {
    memset(s, 0, sizeof *s);
    if (p->frames < 1 || p->height < 1 || p->width < 1 || p->frames > GV_MAX_DIM || p->height > GV_MAX_DIM ||
        p->width > GV_MAX_DIM)
        return GV_ERR_ARGS;
    uint64_t block = (uint64_t)p->frames * (uint64_t)p->height * (uint64_t)p->width;
    uint64_t padded = gv_speck_scratch_size(p);
    if (3 * block > GV_MAX_COEFFS || padded > 0xFFFFFFFFull) return GV_ERR_ARGS;
    if (!(p->bias > -0.5f && p->bias <= 0.0f)) return GV_ERR_ARGS;
    s->T = (size_t)p->frames;
    s->H = (size_t)p->height;
    s->W = (size_t)p->width;
    s->block = (size_t)block;
    s->mrow = s->W + 2;
    s->mplane = (s->H + 2) * s->mrow;
    s->bias = p->bias;
    for (int d = 0; d < GV_MAX_DEPTH; d++) {
        s->sig[d] = GV_PROB_INIT;
        uint32_t *counts = s->counts + d * GV_PATTERN_COUNTS;
        for (unsigned k = 2; k <= 8; counts += 1u << k, k++)
            gv_symmodel_init(&s->pat[d][k - 2], counts, (1u << k) - 1, k);
    }
    for (int i = 0; i < 4; i++) s->sigpx[i] = GV_PROB_INIT;
    for (int c = 0; c < 3; c++) {
        for (int i = 0; i < 9; i++) s->sign[c][i] = GV_PROB_INIT;
        s->refine[c][0] = s->refine[c][1] = GV_PROB_INIT;
    }
    if (scratch && scratch_len >= padded) { /* the caller's memory: no fresh pages to fault in */
        s->sigmap = scratch;
        memset(scratch, 0, (size_t)padded);
        return GV_OK;
    }
    s->sigmap = (uint8_t *)calloc((size_t)padded, 1);
    s->own_sigmap = 1;
    return s->sigmap ? GV_OK : GV_ERR_NOMEM;
}

void gv_speck_free(gv_speck *s) {
    for (int d = 0; d < GV_MAX_DEPTH; d++) free(s->lis[d].v);
    free(s->lip.v);
    free(s->lsp.v);
    if (s->own_sigmap) free(s->sigmap);
}

int gv_grow(gv_speck *s, void **v, size_t *cap, size_t item) {
    size_t n = *cap ? 2 * *cap : 256;
    void *w = realloc(*v, n * item);
    if (!w) {
        s->oom = 1;
        return 0;
    }
    *v = w;
    *cap = n;
    return 1;
}

uint8_t gv_region_bits(const gv_speck *s, const gv_set *r) {
    uint32_t acc = 0;
    for (size_t t = 0; t < r->nt; t++)
        for (size_t y = 0; y < r->ny; y++) {
            const uint32_t *row = s->mag + r->idx + (t * s->H + y) * s->W;
            for (size_t x = 0; x < r->nx; x++) acc |= row[x];
        }
    return (uint8_t)bit_length(acc);
}

/* The three coordinate blocks start the LIS (or the LIP, for 1 x 1 x 1 blocks). */
void gv_add_roots(gv_speck *s) {
    for (int c = 0; c < 3; c++) {
        uint32_t map = (uint32_t)((c * (s->T + 2) + 1) * s->mplane + s->mrow + 1); /* (c, 0, 0, 0) */
        gv_set r = {(uint32_t)(c * s->block), map, (uint16_t)s->T, (uint16_t)s->H, (uint16_t)s->W, 0, 0};
        if (s->mag) r.bits = gv_region_bits(s, &r);
        if (set_size(&r) == 1)
            gv_lip_push(s, pixel_of(&r));
        else
            gv_lis_push(s, 0, &r);
    }
}
