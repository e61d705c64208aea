/* The 3D-SPECK decoder (speck.h): the encoder's passes replayed from any prefix, stopping at
 * the first decision its bytes do not determine. */
#include "speck_internal.h"

/* The significance map is read all over, so its reads would miss the cache; each is asked
 * for ahead (gv_prefetch_neighbours): a pixel's context GV_PREFETCH tests ahead in the LIP, a
 * set's first rows GV_PREFETCH sets ahead in the LIS, a small set's rows when it splits (its
 * offspring's signs read them right after), the output GV_PREFETCH writes ahead. */
#define GV_SMALL_SET 64

/* The rows of a set of at most GV_SMALL_SET coefficients, and the row above each. */
static inline void prefetch_set(const gv_speck *s, const gv_set *r) {
    if (set_size(r) > GV_SMALL_SET) return;
    const uint8_t *m = s->sigmap + r->map - s->mrow;
    for (size_t t = 0; t < r->nt; t++)
        for (size_t y = 0; y <= r->ny; y++) __builtin_prefetch(m + t * s->mplane + y * s->mrow);
}

/* Returns nonzero to stop: the input ran out (or memory did). */
static inline __attribute__((always_inline)) int dec_significant(gv_speck *s, gv_pixel p, int n) {
    int negative = gv_dec_bit(&s->dec, sign_model(s, p));
    if (!gv_dec_ok(&s->dec)) return 1;
    float v = (float)((1.5 + s->bias) * (double)(1u << n));
    gv_lsp_push(s, p, negative, negative ? -v : v);
    return s->oom;
}

static int dec_codes(gv_speck *s, const gv_set *r, int depth, int n) {
    prefetch_set(s, r);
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
                gv_lip_push(s, px);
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
                gv_lip_push(s, px);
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
            if (i + GV_PREFETCH < s->lip.n) gv_prefetch_neighbours(s, s->lip.v[i + GV_PREFETCH].map);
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
                if (i + GV_PREFETCH < l->n) {
                    const uint8_t *m = s->sigmap + l->v[i + GV_PREFETCH].map;
                    __builtin_prefetch(m);
                    __builtin_prefetch(m - s->mrow);
                }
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
        gv_add_roots(s);
        if (dec_run(s, info->planes, info)) info->bytes_used = 1 + gv_dec_tell(&s->dec);
        for (size_t i = 0; i < s->lsp.n; i++) {
            if (i + GV_PREFETCH < s->lsp.n) __builtin_prefetch(out + s->lsp.v[i + GV_PREFETCH].idx, 1);
            out[s->lsp.v[i].idx] = s->lsp.v[i].value;
        }
        err = s->oom ? GV_ERR_NOMEM : GV_OK;
    }
    gv_speck_free(s);
    free(s);
    return err;
}
