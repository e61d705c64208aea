/* The 3D-SPECK encoder (speck.h): sorting and refinement passes over the coefficients'
 * magnitudes, every decision range coded (or written raw), a breakpoint per bit-plane. */
#include "speck_internal.h"

static void enc_significant(gv_speck *s, gv_pixel p, int n) {
    int negative = signbit(s->coef[p.idx]) != 0;
    gv_enc_bit(&s->enc, sign_model(s, p), negative);
    gv_lsp_push(s, p, negative, 0.0f);
    double x = fabs((double)s->coef[p.idx]), xh = (1.5 + s->bias) * (double)(1u << n);
    double gain = (x - xh) * (x - xh) - x * x;
    s->sqerr += gain;
    s->block_sqerr[coord_of(s, p.idx)] += gain;
}

static void enc_codes(gv_speck *s, const gv_set *r, int depth, int n) {
    gv_set child[8];
    int k = offspring(r);
    unsigned pattern = 0;
    for (int i = 0; i < k; i++) {
        child_of(s, r, i, &child[i]);
        child[i].bits = gv_region_bits(s, &child[i]);
        if (child[i].bits > n) pattern |= 1u << i;
    }
    gv_enc_symbol(&s->enc, pattern_model(s, depth, k), pattern - 1);
    for (int i = 0; i < k; i++) {
        int sig = pattern >> i & 1u;
        if (set_size(&child[i]) == 1) {
            if (sig)
                enc_significant(s, pixel_of(&child[i]), n);
            else
                gv_lip_push(s, pixel_of(&child[i]));
        } else if (sig) {
            enc_codes(s, &child[i], depth + 1, n);
        } else {
            gv_lis_push(s, depth + 1, &child[i]);
        }
    }
}

static int enc_full(const gv_speck *s) { return gv_enc_full(&s->enc) || s->oom; }

static int enc_run(gv_speck *s, int planes, gv_breakpoint *bp, int *nbp) {
    size_t older_lsp = 0; /* LSP entries from before the previous pass */
    for (int n = planes - 1; n >= 0; n--) {
        size_t old_lsp = s->lsp.n, keep = 0;
        for (size_t i = 0; i < s->lip.n; i++) {
            if (i + GV_PREFETCH < s->lip.n) {
                gv_pixel q = s->lip.v[i + GV_PREFETCH];
                __builtin_prefetch(s->mag + q.idx);
                gv_prefetch_neighbours(s, q.map);
            }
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
            if (i + GV_PREFETCH < old_lsp) {
                __builtin_prefetch(s->mag + s->lsp.v[i + GV_PREFETCH].idx);
                __builtin_prefetch(s->coef + s->lsp.v[i + GV_PREFETCH].idx);
            }
            if (enc_full(s)) return 1;
            uint32_t idx = s->lsp.v[i].idx, mag = s->mag[idx];
            gv_enc_bit(&s->enc, &s->refine[coord_of(s, idx)][i >= older_lsp], (int)(mag >> n & 1u));
            double x = fabs((double)s->coef[idx]);
            double before = x - midpoint(mag, n + 1, s->bias), after = x - midpoint(mag, n, s->bias);
            double gain = after * after - before * before;
            s->sqerr += gain;
            s->block_sqerr[coord_of(s, idx)] += gain;
        }
        older_lsp = old_lsp;
        bp[*nbp].bytes = 1 + gv_enc_tell(&s->enc);
        bp[*nbp].sqerr = s->sqerr > 0 ? s->sqerr : 0;
        for (int c = 0; c < 3; c++) bp[*nbp].block_sqerr[c] = s->block_sqerr[c] > 0 ? s->block_sqerr[c] : 0;
        ++*nbp;
    }
    return 0;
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
        s->block_sqerr[coord_of(s, i)] += a * a;
    }
    int planes = (int)bit_length(all); /* <= 31 since every magnitude < 2^31 */
    gv_enc_init(&s->enc, p->raw, max_bytes > 1 ? max_bytes - 1 : 0);
    if (!err) {
        gv_add_roots(s);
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
