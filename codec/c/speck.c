/* 3D-SPECK encoder and decoder (paper, Sect. 3.3). See speck.h for the stream.
 *
 * Sets are boxes of one coordinate block. A set splits every axis longer than 1 at
 * ceil(n / 2) (the low band's length, so splits follow the subbands): 8 offspring while it
 * spans several frames, 4 after, fewer on thin boxes. The LIS is one list per split depth;
 * a sorting pass visits the deepest (smallest) sets first (Sect. 3.3.3) and each list in
 * the order its sets were added. Offspring of a set split at depth d go to depth d + 1,
 * which the pass has already visited, so they wait for the next pass as Algorithm 1 says.
 *
 * Models (Sect. 3.3.4): the significance pattern of the k offspring of a set split at depth
 * d is one symbol (pattern - 1; a split set has a significant offspring) of an adaptive
 * frequency model per (d, k); ProcessS significance has a binary model per depth, and for
 * single coefficients one per count of significant neighbours (x, y, t +- 1; 0..3+); signs
 * have a model per coordinate, refinement bits per coordinate and whether it is the
 * coefficient's first refinement. The neighbour and first-refinement contexts are ours, not
 * the paper's: on a 16x64x64 synthetic GOF at 40 KB they make the stream 8% smaller.
 *
 * Reconstruction (Eqs. 2-3): a magnitude known to lie in [m, m + 2^n) is m + (0.5 + b) 2^n.
 */
#include "speck.h"

#include <math.h>

#include "rangecoder.h"

#define GV_MAX_DEPTH 20

typedef struct {
    uint16_t t, y, x, nt, ny, nx;
    uint8_t c;
    uint8_t bits; /* encoder: bit length of the largest magnitude in the set */
} gv_set;

typedef struct {
    gv_set *v;
    size_t n, cap;
} gv_setlist;

typedef struct {
    size_t T, H, W, block; /* block = T * H * W coefficients per coordinate */
    double bias;
    gv_prob sig[GV_MAX_DEPTH], sigpx[4], sign[3], refine[3][2];
    gv_symmodel pat[GV_MAX_DEPTH][7]; /* k = 2..8 offspring */
    gv_setlist lis[GV_MAX_DEPTH];
    uint32_t *lsp;
    size_t nlsp, caplsp;
    uint8_t *sigmap; /* 1 where a coefficient is significant */
    int oom;
    /* encoder */
    gv_enc enc;
    const float *coef;
    uint32_t *mag;
    double sqerr;
    /* decoder */
    gv_dec dec;
    float *out;
} gv_speck;

static int gv_speck_setup(gv_speck *s, const gv_speck_params *p) {
    if (p->frames < 1 || p->height < 1 || p->width < 1 || p->frames > GV_MAX_DIM ||
        p->height > GV_MAX_DIM || p->width > GV_MAX_DIM)
        return GV_ERR_ARGS;
    uint64_t block = (uint64_t)p->frames * (uint64_t)p->height * (uint64_t)p->width;
    if (3 * block > GV_MAX_COEFFS) return GV_ERR_ARGS;
    if (!(p->bias > -0.5f && p->bias <= 0.0f)) return GV_ERR_ARGS;
    memset(s, 0, sizeof *s);
    s->T = (size_t)p->frames;
    s->H = (size_t)p->height;
    s->W = (size_t)p->width;
    s->block = (size_t)block;
    s->bias = p->bias;
    for (int d = 0; d < GV_MAX_DEPTH; d++) {
        s->sig[d] = GV_PROB_INIT;
        for (unsigned k = 2; k <= 8; k++) gv_symmodel_init(&s->pat[d][k - 2], (1u << k) - 1, k);
    }
    for (int i = 0; i < 4; i++) s->sigpx[i] = GV_PROB_INIT;
    for (int c = 0; c < 3; c++) s->sign[c] = s->refine[c][0] = s->refine[c][1] = GV_PROB_INIT;
    s->sigmap = (uint8_t *)calloc(3 * s->block, 1);
    return s->sigmap ? GV_OK : GV_ERR_NOMEM;
}

static void gv_speck_free(gv_speck *s) {
    for (int d = 0; d < GV_MAX_DEPTH; d++) free(s->lis[d].v);
    free(s->lsp);
    free(s->sigmap);
}

static void lis_push(gv_speck *s, int depth, const gv_set *set) {
    gv_setlist *l = &s->lis[depth];
    if (l->n == l->cap) {
        size_t cap = l->cap ? 2 * l->cap : 64;
        gv_set *v = (gv_set *)realloc(l->v, cap * sizeof *v);
        if (!v) {
            s->oom = 1;
            return;
        }
        l->v = v;
        l->cap = cap;
    }
    l->v[l->n++] = *set;
}

static void lsp_push(gv_speck *s, uint32_t idx) {
    if (s->nlsp == s->caplsp) {
        size_t cap = s->caplsp ? 2 * s->caplsp : 1024;
        uint32_t *v = (uint32_t *)realloc(s->lsp, cap * sizeof *v);
        if (!v) {
            s->oom = 1;
            return;
        }
        s->lsp = v;
        s->caplsp = cap;
    }
    s->lsp[s->nlsp++] = idx;
}

static inline size_t set_size(const gv_set *r) { return (size_t)r->nt * r->ny * r->nx; }

static inline uint32_t set_index(const gv_speck *s, const gv_set *r) {
    return (uint32_t)(r->c * s->block + ((size_t)r->t * s->H + r->y) * s->W + r->x);
}

/* Offspring in t, y, x order; every axis longer than 1 is split at ceil(n / 2). */
static int split(const gv_set *r, gv_set child[8]) {
    uint16_t t0[2], nt[2], y0[2], ny[2], x0[2], nx[2];
    int kt = 1, ky = 1, kx = 1, k = 0;
    t0[0] = r->t, nt[0] = r->nt, y0[0] = r->y, ny[0] = r->ny, x0[0] = r->x, nx[0] = r->nx;
    if (r->nt > 1) nt[0] = (uint16_t)((r->nt + 1) / 2), t0[1] = (uint16_t)(r->t + nt[0]), nt[1] = (uint16_t)(r->nt - nt[0]), kt = 2;
    if (r->ny > 1) ny[0] = (uint16_t)((r->ny + 1) / 2), y0[1] = (uint16_t)(r->y + ny[0]), ny[1] = (uint16_t)(r->ny - ny[0]), ky = 2;
    if (r->nx > 1) nx[0] = (uint16_t)((r->nx + 1) / 2), x0[1] = (uint16_t)(r->x + nx[0]), nx[1] = (uint16_t)(r->nx - nx[0]), kx = 2;
    for (int a = 0; a < kt; a++)
        for (int b = 0; b < ky; b++)
            for (int c = 0; c < kx; c++) {
                gv_set *o = &child[k++];
                o->c = r->c, o->bits = 0;
                o->t = t0[a], o->nt = nt[a], o->y = y0[b], o->ny = ny[b], o->x = x0[c], o->nx = nx[c];
            }
    return k;
}

/* The model for ProcessS on set r at depth d: by depth, or for a single coefficient by its
 * number of significant neighbours. */
static inline gv_prob *sig_model(gv_speck *s, const gv_set *r, int d) {
    if (set_size(r) != 1) return &s->sig[d];
    size_t i = set_index(s, r), plane = s->H * s->W;
    unsigned n = 0;
    if (r->x > 0) n += s->sigmap[i - 1];
    if (r->x + 1u < s->W) n += s->sigmap[i + 1];
    if (r->y > 0) n += s->sigmap[i - s->W];
    if (r->y + 1u < s->H) n += s->sigmap[i + s->W];
    if (r->t > 0) n += s->sigmap[i - plane];
    if (r->t + 1u < s->T) n += s->sigmap[i + plane];
    return &s->sigpx[n < 3 ? n : 3];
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

/* ------------------------------------------------------------------------- encoder */
static uint8_t region_bits(const gv_speck *s, const gv_set *r) {
    uint32_t acc = 0;
    for (size_t t = r->t; t < (size_t)r->t + r->nt; t++)
        for (size_t y = r->y; y < (size_t)r->y + r->ny; y++) {
            const uint32_t *row = s->mag + r->c * s->block + (t * s->H + y) * s->W + r->x;
            for (size_t x = 0; x < r->nx; x++) acc |= row[x];
        }
    return (uint8_t)bit_length(acc);
}

static void enc_pixel(gv_speck *s, const gv_set *r, int n) {
    uint32_t idx = set_index(s, r);
    gv_enc_bit(&s->enc, &s->sign[r->c], signbit(s->coef[idx]) != 0);
    lsp_push(s, idx);
    s->sigmap[idx] = 1;
    double x = fabs((double)s->coef[idx]), xh = (1.5 + s->bias) * (double)(1u << n);
    s->sqerr += (x - xh) * (x - xh) - x * x;
}

static void enc_codes(gv_speck *s, const gv_set *r, int depth, int n) {
    gv_set child[8];
    int k = split(r, child);
    unsigned pattern = 0;
    for (int i = 0; i < k; i++) {
        child[i].bits = region_bits(s, &child[i]);
        if (child[i].bits > n) pattern |= 1u << i;
    }
    gv_enc_symbol(&s->enc, &s->pat[depth][k - 2], pattern - 1);
    for (int i = 0; i < k; i++) {
        if (!(pattern >> i & 1u))
            lis_push(s, depth + 1, &child[i]);
        else if (set_size(&child[i]) == 1)
            enc_pixel(s, &child[i], n);
        else
            enc_codes(s, &child[i], depth + 1, n);
    }
}

static int enc_full(const gv_speck *s) { return s->enc.len >= s->enc.limit || s->enc.oom || s->oom; }

static int enc_run(gv_speck *s, int planes, gv_breakpoint *bp, int *nbp) {
    size_t older_lsp = 0; /* LSP entries from before the previous pass */
    for (int n = planes - 1; n >= 0; n--) {
        size_t old_lsp = s->nlsp;
        for (int d = GV_MAX_DEPTH - 1; d >= 0; d--) {
            gv_setlist *l = &s->lis[d];
            size_t keep = 0;
            for (size_t i = 0; i < l->n; i++) {
                gv_set r = l->v[i];
                if (enc_full(s)) return 1;
                int sig = r.bits > n;
                gv_enc_bit(&s->enc, sig_model(s, &r, d), sig);
                if (!sig)
                    l->v[keep++] = r;
                else if (set_size(&r) == 1)
                    enc_pixel(s, &r, n);
                else
                    enc_codes(s, &r, d, n);
                /* enc_codes never pushes to depth d, so l->v stays valid */
            }
            l->n = keep;
        }
        for (size_t i = 0; i < old_lsp; i++) {
            if (enc_full(s)) return 1;
            uint32_t idx = s->lsp[i], mag = s->mag[idx];
            gv_enc_bit(&s->enc, &s->refine[idx / s->block][i >= older_lsp], (int)(mag >> n & 1u));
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

int gv_speck_encode(const float *coef, const gv_speck_params *p, size_t max_bytes, uint8_t **out,
                    size_t *out_len, gv_breakpoint *bp, int *nbp) {
    gv_speck s;
    int err = gv_speck_setup(&s, p);
    *out = NULL, *out_len = 0, *nbp = 0;
    if (err) return err;
    size_t total = 3 * s.block;
    s.coef = coef;
    s.mag = (uint32_t *)malloc(total * sizeof *s.mag);
    if (!s.mag) return GV_ERR_NOMEM;
    uint32_t all = 0;
    for (size_t i = 0; i < total; i++) {
        double a = fabs((double)coef[i]);
        if (!(a < 2147483648.0)) { /* NaN too */
            free(s.mag);
            return GV_ERR_RANGE;
        }
        s.mag[i] = (uint32_t)a;
        all |= s.mag[i];
        s.sqerr += a * a;
    }
    int planes = (int)bit_length(all);
    if (planes > GV_MAX_PLANES) planes = GV_MAX_PLANES; /* unreachable: mag < 2^31 */
    gv_enc_init(&s.enc, p->raw, max_bytes > 1 ? max_bytes - 1 : 0);
    for (int c = 0; c < 3; c++) {
        gv_set r = {0, 0, 0, (uint16_t)s.T, (uint16_t)s.H, (uint16_t)s.W, (uint8_t)c, 0};
        r.bits = region_bits(&s, &r);
        lis_push(&s, 0, &r);
    }
    int cut = max_bytes == 0 || enc_run(&s, planes, bp, nbp);
    if (!cut) gv_enc_flush(&s.enc);
    err = (s.enc.oom || s.oom) ? GV_ERR_NOMEM : GV_OK;
    size_t len = s.enc.len + 1;
    if (len > max_bytes) len = max_bytes; /* a complete stream may pass the cap by its tail */
    while (*nbp > 0 && bp[*nbp - 1].bytes > len) --*nbp;
    if (!err && max_bytes > 0) {
        *out = (uint8_t *)malloc(len);
        if (!*out) {
            err = GV_ERR_NOMEM;
        } else {
            (*out)[0] = (uint8_t)planes;
            if (len > 1) memcpy(*out + 1, s.enc.buf, len - 1);
            *out_len = len;
        }
    }
    free(s.enc.buf);
    free(s.mag);
    gv_speck_free(&s);
    return err;
}

/* ------------------------------------------------------------------------- decoder */
static int dec_pixel(gv_speck *s, const gv_set *r, int n) {
    uint32_t idx = set_index(s, r);
    int negative = gv_dec_bit(&s->dec, &s->sign[r->c]);
    if (!s->dec.ok) return 1;
    float v = (float)((1.5 + s->bias) * (double)(1u << n));
    s->out[idx] = negative ? -v : v;
    lsp_push(s, idx);
    s->sigmap[idx] = 1;
    return s->oom;
}

static int dec_codes(gv_speck *s, const gv_set *r, int depth, int n) {
    gv_set child[8];
    int k = split(r, child);
    unsigned pattern = gv_dec_symbol(&s->dec, &s->pat[depth][k - 2]) + 1;
    if (!s->dec.ok) return 1;
    for (int i = 0; i < k; i++) {
        if (!(pattern >> i & 1u))
            lis_push(s, depth + 1, &child[i]);
        else if (set_size(&child[i]) == 1 ? dec_pixel(s, &child[i], n) : dec_codes(s, &child[i], depth + 1, n))
            return 1;
    }
    return s->oom;
}

static int dec_run(gv_speck *s, int planes, gv_decode_info *info) {
    size_t older_lsp = 0;
    for (int n = planes - 1; n >= 0; n--) {
        size_t old_lsp = s->nlsp;
        for (int d = GV_MAX_DEPTH - 1; d >= 0; d--) {
            gv_setlist *l = &s->lis[d];
            size_t keep = 0;
            for (size_t i = 0; i < l->n; i++) {
                gv_set r = l->v[i];
                int sig = gv_dec_bit(&s->dec, sig_model(s, &r, d));
                if (!s->dec.ok) return 1;
                if (!sig)
                    l->v[keep++] = r;
                else if (set_size(&r) == 1 ? dec_pixel(s, &r, n) : dec_codes(s, &r, d, n))
                    return 1;
            }
            l->n = keep;
        }
        float up = (float)((0.5 - s->bias) * (double)(1u << n));
        float down = (float)((0.5 + s->bias) * (double)(1u << n));
        for (size_t i = 0; i < old_lsp; i++) {
            uint32_t idx = s->lsp[i];
            int bit = gv_dec_bit(&s->dec, &s->refine[idx / s->block][i >= older_lsp]);
            if (!s->dec.ok) return 1;
            /* Eq. (3): the new midpoint is (r - 0.5 - b) 2^n away from the old one. */
            float step = bit ? up : -down;
            s->out[idx] += s->out[idx] < 0 ? -step : step;
        }
        older_lsp = old_lsp;
        info->planes_complete++;
        info->bytes_used = 1 + gv_dec_tell(&s->dec);
    }
    return 0;
}

int gv_speck_decode(const uint8_t *data, size_t len, const gv_speck_params *p, float *out,
                    gv_decode_info *info) {
    gv_speck s;
    int err = gv_speck_setup(&s, p);
    memset(info, 0, sizeof *info);
    if (err) return err;
    memset(out, 0, 3 * s.block * sizeof *out);
    if (len == 0) return GV_OK;
    if (data[0] > GV_MAX_PLANES) return GV_ERR_STREAM;
    info->planes = data[0];
    info->bytes_used = 1;
    s.out = out;
    gv_dec_init(&s.dec, data + 1, len - 1, p->raw);
    for (int c = 0; c < 3; c++) {
        gv_set r = {0, 0, 0, (uint16_t)s.T, (uint16_t)s.H, (uint16_t)s.W, (uint8_t)c, 0};
        lis_push(&s, 0, &r);
    }
    if (dec_run(&s, info->planes, info))
        info->bytes_used = 1 + gv_dec_tell(&s.dec);
    err = s.oom ? GV_ERR_NOMEM : GV_OK;
    gv_speck_free(&s);
    return err;
}
