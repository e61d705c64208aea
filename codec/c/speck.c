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
#include "speck.h"

#include <assert.h>
#include <math.h>

#include "rangecoder.h"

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
    double sqerr;
    /* decoder */
    gv_dec dec;
} gv_speck;

size_t gv_speck_scratch_size(const gv_speck_params *p) {
    if (p->frames < 1 || p->height < 1 || p->width < 1) return 0;
    return (size_t)(3ull * (p->frames + 2ull) * (p->height + 2ull) * (p->width + 2ull)); /* 1-cell border */
}

static int gv_speck_setup(gv_speck *s, const gv_speck_params *p, uint8_t *scratch, size_t scratch_len) {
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

static void gv_speck_free(gv_speck *s) {
    for (int d = 0; d < GV_MAX_DEPTH; d++) free(s->lis[d].v);
    free(s->lip.v);
    free(s->lsp.v);
    if (s->own_sigmap) free(s->sigmap);
}

/* Room for one more entry in a list, doubling it when full; 0 (and oom) if it cannot grow. */
#define GV_RESERVE(s, list)                                                                                  \
    ((list)->n < (list)->cap || gv_grow((s), (void **)&(list)->v, &(list)->cap, sizeof *(list)->v))

static int gv_grow(gv_speck *s, void **v, size_t *cap, size_t item) {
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

static void lip_push(gv_speck *s, gv_pixel p) {
    if (GV_RESERVE(s, &s->lip)) s->lip.v[s->lip.n++] = p;
}

static void lis_push(gv_speck *s, int depth, const gv_set *r) {
    assert(0 <= depth && depth < GV_MAX_DEPTH); /* each split halves a dimension <= GV_MAX_DIM */
    if (GV_RESERVE(s, &s->lis[depth])) s->lis[depth].v[s->lis[depth].n++] = *r;
}

/* A coefficient becomes significant: it joins the LSP and the significance map. */
static void lsp_push(gv_speck *s, gv_pixel p, int negative, float value) {
    s->sigmap[p.map] = negative ? 3 : 1;
    if (GV_RESERVE(s, &s->lsp)) s->lsp.v[s->lsp.n++] = (gv_significant){p.idx, value};
}

/* ------------------------------------------------------------------------- encoder */
static uint8_t region_bits(const gv_speck *s, const gv_set *r) {
    uint32_t acc = 0;
    for (size_t t = 0; t < r->nt; t++)
        for (size_t y = 0; y < r->ny; y++) {
            const uint32_t *row = s->mag + r->idx + (t * s->H + y) * s->W;
            for (size_t x = 0; x < r->nx; x++) acc |= row[x];
        }
    return (uint8_t)bit_length(acc);
}

static void enc_significant(gv_speck *s, gv_pixel p, int n) {
    int negative = signbit(s->coef[p.idx]) != 0;
    gv_enc_bit(&s->enc, sign_model(s, p), negative);
    lsp_push(s, p, negative, 0.0f);
    double x = fabs((double)s->coef[p.idx]), xh = (1.5 + s->bias) * (double)(1u << n);
    s->sqerr += (x - xh) * (x - xh) - x * x;
}

static void enc_codes(gv_speck *s, const gv_set *r, int depth, int n) {
    gv_set child[8];
    int k = offspring(r);
    unsigned pattern = 0;
    for (int i = 0; i < k; i++) {
        child_of(s, r, i, &child[i]);
        child[i].bits = region_bits(s, &child[i]);
        if (child[i].bits > n) pattern |= 1u << i;
    }
    gv_enc_symbol(&s->enc, pattern_model(s, depth, k), pattern - 1);
    for (int i = 0; i < k; i++) {
        int sig = pattern >> i & 1u;
        if (set_size(&child[i]) == 1) {
            if (sig)
                enc_significant(s, pixel_of(&child[i]), n);
            else
                lip_push(s, pixel_of(&child[i]));
        } else if (sig) {
            enc_codes(s, &child[i], depth + 1, n);
        } else {
            lis_push(s, depth + 1, &child[i]);
        }
    }
}

static int enc_full(const gv_speck *s) { return gv_enc_full(&s->enc) || s->oom; }

static int enc_run(gv_speck *s, int planes, gv_breakpoint *bp, int *nbp) {
    size_t older_lsp = 0; /* LSP entries from before the previous pass */
    for (int n = planes - 1; n >= 0; n--) {
        size_t old_lsp = s->lsp.n, keep = 0;
        for (size_t i = 0; i < s->lip.n; i++) {
            gv_pixel p = s->lip.v[i];
            if (enc_full(s)) return 1;
            int sig = (s->mag[p.idx] >> n) != 0;
            gv_enc_bit(&s->enc, pixel_model(s, p.map), sig);
            if (sig)
                enc_significant(s, p, n);
            else
                s->lip.v[keep++] = p;
        }
        s->lip.n = keep;
        for (int d = GV_MAX_DEPTH - 1; d >= 0; d--) {
            gv_setlist *l = &s->lis[d];
            keep = 0;
            for (size_t i = 0; i < l->n; i++) {
                gv_set r = l->v[i];
                if (enc_full(s)) return 1;
                int sig = r.bits > n;
                gv_enc_bit(&s->enc, set_model(s, d), sig);
                if (sig)
                    enc_codes(s, &r, d, n); /* pushes only to depth d + 1 and the LIP */
                else
                    l->v[keep++] = r;
            }
            l->n = keep;
        }
        for (size_t i = 0; i < old_lsp; i++) {
            if (enc_full(s)) return 1;
            uint32_t idx = s->lsp.v[i].idx, mag = s->mag[idx];
            gv_enc_bit(&s->enc, &s->refine[coord_of(s, idx)][i >= older_lsp], (int)(mag >> n & 1u));
            double x = fabs((double)s->coef[idx]);
            double before = x - midpoint(mag, n + 1, s->bias), after = x - midpoint(mag, n, s->bias);
            s->sqerr += after * after - before * before;
        }
        older_lsp = old_lsp;
        bp[*nbp].bytes = 1 + gv_enc_tell(&s->enc);
        bp[*nbp].sqerr = s->sqerr > 0 ? s->sqerr : 0;
        ++*nbp;
    }
    return 0;
}

/* The three coordinate blocks start the LIS (or the LIP, for 1 x 1 x 1 blocks). */
static void add_roots(gv_speck *s) {
    for (int c = 0; c < 3; c++) {
        uint32_t map = (uint32_t)((c * (s->T + 2) + 1) * s->mplane + s->mrow + 1); /* (c, 0, 0, 0) */
        gv_set r = {(uint32_t)(c * s->block), map, (uint16_t)s->T, (uint16_t)s->H, (uint16_t)s->W, 0, 0};
        if (s->mag) r.bits = region_bits(s, &r);
        if (set_size(&r) == 1)
            lip_push(s, pixel_of(&r));
        else
            lis_push(s, 0, &r);
    }
}

int gv_speck_encode(const float *coef, const gv_speck_params *p, size_t max_bytes, uint8_t **out,
                    size_t *out_len, gv_breakpoint *bp, int *nbp) {
    gv_speck *s = (gv_speck *)malloc(sizeof *s); /* ~45 KB of models: not on the stack */
    if (!s) return GV_ERR_NOMEM;
    int err = gv_speck_setup(s, p, NULL, 0);
    *out = NULL, *out_len = 0, *nbp = 0;
    if (err) {
        gv_speck_free(s);
        free(s);
        return err;
    }
    size_t total = 3 * s->block;
    s->coef = coef;
    s->mag = (uint32_t *)malloc(total * sizeof *s->mag);
    if (!s->mag) {
        gv_speck_free(s);
        free(s);
        return GV_ERR_NOMEM;
    }
    uint32_t all = 0;
    for (size_t i = 0; i < total && !err; i++) {
        double a = fabs((double)coef[i]);
        if (!(a < 2147483648.0)) err = GV_ERR_RANGE; /* NaN too */
        s->mag[i] = err ? 0 : (uint32_t)a;
        all |= s->mag[i];
        s->sqerr += a * a;
    }
    int planes = (int)bit_length(all); /* <= 31 since every magnitude < 2^31 */
    gv_enc_init(&s->enc, p->raw, max_bytes > 1 ? max_bytes - 1 : 0);
    if (!err) {
        add_roots(s);
        int cut = max_bytes == 0 || enc_run(s, planes, bp, nbp);
        if (!cut) gv_enc_flush(&s->enc);
        err = (gv_enc_failed(&s->enc) || s->oom) ? GV_ERR_NOMEM : GV_OK;
    }
    size_t coded;
    const uint8_t *bytes = gv_enc_bytes(&s->enc, &coded);
    size_t len = coded + 1;
    if (len > max_bytes) len = max_bytes; /* a complete stream may pass the cap by its tail */
    while (*nbp > 0 && bp[*nbp - 1].bytes > len) --*nbp;
    if (!err && len > 0) {
        *out = (uint8_t *)malloc(len);
        if (!*out) {
            err = GV_ERR_NOMEM;
        } else {
            (*out)[0] = (uint8_t)planes;
            if (len > 1) memcpy(*out + 1, bytes, len - 1);
            *out_len = len;
        }
    }
    gv_enc_free(&s->enc);
    free(s->mag);
    gv_speck_free(s);
    free(s);
    return err;
}

/* ------------------------------------------------------------------------- decoder */
/* Returns nonzero to stop: the input ran out (or memory did). */
static int dec_significant(gv_speck *s, gv_pixel p, int n) {
    int negative = gv_dec_bit(&s->dec, sign_model(s, p));
    if (!gv_dec_ok(&s->dec)) return 1;
    float v = (float)((1.5 + s->bias) * (double)(1u << n));
    lsp_push(s, p, negative, negative ? -v : v);
    return s->oom;
}

static int dec_codes(gv_speck *s, const gv_set *r, int depth, int n) {
    int k = offspring(r);
    unsigned pattern = gv_dec_symbol(&s->dec, pattern_model(s, depth, k)) + 1;
    if (!gv_dec_ok(&s->dec)) return 1;
    if ((size_t)k == set_size(r)) {
        /* Every offspring is one coefficient (the commonest split): offsets from the first,
         * without building sets, which decodes faster. */
        gv_pixel first = pixel_of(r);
        int sx = r->nx > 1, sy = r->ny > 1;
        for (int i = 0; i < k; i++) {
            unsigned cx = (unsigned)(i & sx), cy = (unsigned)((i >> sx) & sy),
                     ct = (unsigned)(i >> (sx + sy));
            gv_pixel px = {first.idx + (uint32_t)((ct * s->H + cy) * s->W + cx),
                           first.map + (uint32_t)(ct * s->mplane + cy * s->mrow + cx)};
            if (!(pattern >> i & 1u))
                lip_push(s, px);
            else if (dec_significant(s, px, n))
                return 1;
        }
        return s->oom;
    }
    for (int i = 0; i < k; i++) {
        gv_set child;
        child_of(s, r, i, &child);
        int sig = pattern >> i & 1u;
        if (set_size(&child) == 1) {
            gv_pixel px = pixel_of(&child);
            if (!sig)
                lip_push(s, px);
            else if (dec_significant(s, px, n))
                return 1;
        } else if (sig) {
            if (dec_codes(s, &child, depth + 1, n)) return 1;
        } else if (GV_RESERVE(s, &s->lis[depth + 1])) {
            /* Built again in place: copying `child` whole right after its narrow stores
             * would stall store forwarding. */
            child_of(s, r, i, &s->lis[depth + 1].v[s->lis[depth + 1].n++]);
        }
    }
    return s->oom;
}

static int dec_run(gv_speck *s, int planes, gv_decode_info *info) {
    size_t older_lsp = 0;
    for (int n = planes - 1; n >= 0; n--) {
        size_t old_lsp = s->lsp.n, keep = 0;
        for (size_t i = 0; i < s->lip.n; i++) {
            gv_pixel p = s->lip.v[i];
            int sig = gv_dec_bit(&s->dec, pixel_model(s, p.map));
            if (!gv_dec_ok(&s->dec)) return 1;
            if (!sig)
                s->lip.v[keep++] = p;
            else if (dec_significant(s, p, n))
                return 1;
        }
        s->lip.n = keep;
        for (int d = GV_MAX_DEPTH - 1; d >= 0; d--) {
            gv_setlist *l = &s->lis[d];
            keep = 0;
            for (size_t i = 0; i < l->n; i++) {
                gv_set r = l->v[i];
                int sig = gv_dec_bit(&s->dec, set_model(s, d));
                if (!gv_dec_ok(&s->dec)) return 1;
                if (!sig)
                    l->v[keep++] = r;
                else if (dec_codes(s, &r, d, n))
                    return 1;
            }
            l->n = keep;
        }
        float up = (float)((0.5 - s->bias) * (double)(1u << n));
        float down = (float)((0.5 + s->bias) * (double)(1u << n));
        for (size_t i = 0; i < old_lsp; i++) {
            gv_significant *e = &s->lsp.v[i];
            int bit = gv_dec_bit(&s->dec, &s->refine[coord_of(s, e->idx)][i >= older_lsp]);
            if (!gv_dec_ok(&s->dec)) return 1;
            /* Eq. (3): the new midpoint is (r - 0.5 - b) 2^n away from the old one.
             * Branch-free: the sign is a coin toss the branch predictor would lose. */
            float step = bit ? up : -down;
            e->value += copysignf(1.0f, e->value) * step;
        }
        older_lsp = old_lsp;
        info->planes_complete++;
        info->bytes_used = 1 + gv_dec_tell(&s->dec);
    }
    return 0;
}

int gv_speck_decode(const uint8_t *data, size_t len, const gv_speck_params *p, float *out, uint8_t *scratch,
                    size_t scratch_len, gv_decode_info *info) {
    gv_speck *s = (gv_speck *)malloc(sizeof *s); /* ~45 KB of models: not on the stack */
    if (!s) return GV_ERR_NOMEM;
    int err = gv_speck_setup(s, p, scratch, scratch_len);
    memset(info, 0, sizeof *info);
    if (!err) memset(out, 0, 3 * s->block * sizeof *out);
    if (!err && len > 0 && data[0] > GV_MAX_PLANES) err = GV_ERR_STREAM;
    if (!err && len > 0) {
        info->planes = data[0];
        info->bytes_used = 1;
        gv_dec_init(&s->dec, data + 1, len - 1, p->raw);
        add_roots(s);
        if (dec_run(s, info->planes, info)) info->bytes_used = 1 + gv_dec_tell(&s->dec);
        for (size_t i = 0; i < s->lsp.n; i++) out[s->lsp.v[i].idx] = s->lsp.v[i].value;
        err = s->oom ? GV_ERR_NOMEM : GV_OK;
    }
    gv_speck_free(s);
    free(s);
    return err;
}
