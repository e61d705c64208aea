/* Adaptive range coder: binary models and multi-symbol frequency models.
 *
 * The coder knows nothing of sets or bit-planes; 3D-SPECK calls it through the functions
 * below only. Carries are resolved the LZMA way (a cached byte and a run of pending 0xFF
 * bytes), so every byte is final once written: a prefix of the output is a prefix of the
 * full stream. The decoder reads 0 past the end of its input, which is exactly what the
 * encoder's flush would have written. It renormalizes before each decision rather than
 * after, so that once a decision returns, gv_dec_ok() says whether every byte in its
 * register came from the input: the caller stops at the first decision that did not.
 *
 * A "raw" coder writes every binary decision as one bit and every symbol as `nbits` bits,
 * ignoring the models: the same decisions without entropy coding, for comparison.
 *
 * Invariants: 2^24 <= range <= 2^32 - 1 between calls; 0 < prob < 2^12; a frequency
 * model's total stays <= GV_SYM_LIMIT, so that range / total >= 2^8.
 */
#ifndef GV_RANGECODER_H
#define GV_RANGECODER_H

#include <assert.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define GV_PROB_BITS     12
#define GV_PROB_INIT     (1u << (GV_PROB_BITS - 1))
#define GV_PROB_SHIFT    5
#define GV_TOP           (1u << 24)
#define GV_SYM_MAX       255
#define GV_SYM_INC       24
#define GV_SYM_LIMIT     (1u << 16)
#define GV_RC_INIT_BYTES 5 /* bytes the decoder reads before its first decision */

typedef uint16_t gv_prob; /* probability that the bit is 0, in units of 2^-12 */

/* Adaptive frequencies, kept as cumulative counts: symbol s owns [cum[s], cum[s + 1]), and
 * cum[nsym] is the total. Every frequency starts at 1 and grows by GV_SYM_INC when its
 * symbol is coded; all are halved (rounding up, so none reaches 0) once the total passes
 * GV_SYM_LIMIT. Cumulative storage makes both the search and the update branch-free loops. */
typedef struct {
    uint32_t *cum; /* nsym + 1 entries, in storage the caller owns */
    uint16_t nsym; /* symbols are 0 .. nsym - 1, nsym <= GV_SYM_MAX */
    uint8_t nbits; /* raw mode: bits written per symbol */
} gv_symmodel;

static inline void gv_symmodel_init(gv_symmodel *m, uint32_t *storage, unsigned nsym, unsigned nbits) {
    m->cum = storage;
    m->nsym = (uint16_t)nsym;
    m->nbits = (uint8_t)nbits;
    for (unsigned i = 0; i <= nsym; i++) m->cum[i] = i;
}

static inline void gv_symmodel_update(gv_symmodel *m, unsigned s) {
    uint32_t *cum = m->cum;
    /* Every entry, the ones at or below s adding 0: a loop of fixed length vectorizes
     * without the mispredicted exit that one starting at s + 1 takes. */
    for (unsigned i = 1; i <= m->nsym; i++) cum[i] += i > s ? GV_SYM_INC : 0;
    if (cum[m->nsym] > GV_SYM_LIMIT) {
        uint32_t prev = 0, total = 0;
        for (unsigned i = 1; i <= m->nsym; i++) {
            uint32_t f = cum[i] - prev;
            prev = cum[i];
            total += (f + 1) >> 1;
            cum[i] = total;
        }
    }
}

static inline void gv_prob_update(gv_prob *p, int bit) {
    assert(0 < *p && *p < (1u << GV_PROB_BITS)); /* the update keeps it strictly inside */
    if (bit)
        *p -= (gv_prob)(*p >> GV_PROB_SHIFT);
    else
        *p += (gv_prob)(((1u << GV_PROB_BITS) - *p) >> GV_PROB_SHIFT);
}

/* ------------------------------------------------------------------------- encoder */
typedef struct {
    uint8_t *buf;
    size_t len;   /* bytes written (final) */
    size_t cap;   /* bytes allocated */
    size_t limit; /* the caller stops coding once len >= limit */
    uint64_t low;
    uint64_t cache_size;
    uint64_t shifts; /* shift_low calls so far: the decoder has read INIT + shifts bytes */
    uint32_t range;
    uint32_t bitbuf; /* raw mode */
    int bitcount;
    int raw;
    int oom;
    uint8_t cache;
} gv_enc;

static inline void gv_enc_init(gv_enc *e, int raw, size_t limit) {
    memset(e, 0, sizeof *e);
    e->range = 0xFFFFFFFFu;
    e->cache_size = 1;
    e->raw = raw;
    e->limit = limit;
}

static inline void gv_enc_put(gv_enc *e, uint8_t byte) {
    if (e->len == e->cap) {
        size_t cap = e->cap ? 2 * e->cap : 65536;
        uint8_t *b = e->oom ? NULL : (uint8_t *)realloc(e->buf, cap);
        if (!b) {
            e->oom = 1;
            return;
        }
        e->buf = b;
        e->cap = cap;
    }
    e->buf[e->len++] = byte;
}

static inline void gv_enc_shift_low(gv_enc *e) {
    if ((uint32_t)e->low < 0xFF000000u || (e->low >> 32) != 0) {
        uint8_t carry = (uint8_t)(e->low >> 32), temp = e->cache;
        do {
            gv_enc_put(e, (uint8_t)(temp + carry));
            temp = 0xFF;
        } while (--e->cache_size != 0);
        e->cache = (uint8_t)(e->low >> 24);
    }
    e->cache_size++;
    e->shifts++;
    e->low = (e->low & 0x00FFFFFFu) << 8;
}

static inline void gv_enc_normalize(gv_enc *e) {
    while (e->range < GV_TOP) {
        e->range <<= 8;
        gv_enc_shift_low(e);
    }
}

static inline void gv_enc_rawbit(gv_enc *e, unsigned bit) {
    e->bitbuf = (e->bitbuf << 1) | (bit & 1u);
    if (++e->bitcount == 8) {
        gv_enc_put(e, (uint8_t)e->bitbuf);
        e->bitbuf = 0;
        e->bitcount = 0;
    }
}

static inline void gv_enc_bit(gv_enc *e, gv_prob *p, int bit) {
    if (e->raw) {
        gv_enc_rawbit(e, (unsigned)bit);
        return;
    }
    uint32_t bound = (e->range >> GV_PROB_BITS) * *p;
    if (bit) {
        e->low += bound;
        e->range -= bound;
    } else {
        e->range = bound;
    }
    gv_prob_update(p, bit);
    gv_enc_normalize(e);
    assert(e->range >= GV_TOP);
}

static inline void gv_enc_symbol(gv_enc *e, gv_symmodel *m, unsigned s) {
    if (e->raw) {
        for (int i = m->nbits - 1; i >= 0; i--) gv_enc_rawbit(e, s >> i);
        return;
    }
    uint32_t cum = m->cum[s];
    uint32_t r = e->range / m->cum[m->nsym];
    e->low += (uint64_t)r * cum;
    e->range = r * (m->cum[s + 1] - cum);
    gv_symmodel_update(m, s);
    gv_enc_normalize(e);
}

/* Whether the coder should stop: its final bytes reached the caller's limit, or memory ran out. */
static inline int gv_enc_full(const gv_enc *e) { return e->len >= e->limit || e->oom; }

/* Whether an allocation failed (the bytes written so far are still valid). */
static inline int gv_enc_failed(const gv_enc *e) { return e->oom; }

/* The final bytes written so far: *len of them at the returned address (owned by the coder). */
static inline const uint8_t *gv_enc_bytes(const gv_enc *e, size_t *len) {
    *len = e->len;
    return e->buf;
}

/* Frees the coder's buffer. */
static inline void gv_enc_free(gv_enc *e) {
    free(e->buf);
    e->buf = NULL;
    e->len = e->cap = 0;
}

/* Bytes a decoder needs to reproduce every decision coded so far. */
static inline size_t gv_enc_tell(const gv_enc *e) {
    if (e->raw) return e->len + (e->bitcount > 0);
    return (size_t)(GV_RC_INIT_BYTES + e->shifts);
}

static inline void gv_enc_flush(gv_enc *e) {
    if (e->raw) {
        if (e->bitcount) gv_enc_put(e, (uint8_t)(e->bitbuf << (8 - e->bitcount)));
        e->bitcount = 0;
        return;
    }
    for (int i = 0; i < 5; i++) gv_enc_shift_low(e);
}

/* ------------------------------------------------------------------------- decoder */
typedef struct {
    const uint8_t *buf;
    size_t len;
    size_t pos; /* bytes read, padding included */
    uint32_t range;
    uint32_t code;
    int raw;
    int overrun; /* a byte (or raw bit) past the end has been read */
} gv_dec;

static inline uint8_t gv_dec_byte(gv_dec *d) {
    if (d->pos >= d->len) {
        d->overrun = 1;
        d->pos++;
        return 0;
    }
    return d->buf[d->pos++];
}

static inline void gv_dec_init(gv_dec *d, const uint8_t *buf, size_t len, int raw) {
    d->buf = buf;
    d->len = len;
    d->pos = 0;
    d->range = 0xFFFFFFFFu;
    d->code = 0;
    d->raw = raw;
    d->overrun = 0;
    if (!raw)
        for (int i = 0; i < GV_RC_INIT_BYTES; i++) d->code = (d->code << 8) | gv_dec_byte(d);
}

static inline unsigned gv_dec_rawbit(gv_dec *d) {
    size_t byte = d->pos >> 3;
    unsigned bit = 0;
    if (byte < d->len)
        bit = (d->buf[byte] >> (7 - (d->pos & 7))) & 1u;
    else
        d->overrun = 1;
    d->pos++;
    return bit;
}

static inline void gv_dec_normalize(gv_dec *d) {
    while (d->range < GV_TOP) {
        d->range <<= 8;
        d->code = (d->code << 8) | gv_dec_byte(d);
    }
}

/* Whether the decisions so far were all determined by the input. */
static inline int gv_dec_ok(const gv_dec *d) { return !d->overrun; }

static inline int gv_dec_bit(gv_dec *d, gv_prob *p) {
    if (d->raw) return (int)gv_dec_rawbit(d);
    gv_dec_normalize(d);
    uint32_t bound = (d->range >> GV_PROB_BITS) * *p;
    int bit;
    if (d->code < bound) {
        d->range = bound;
        bit = 0;
    } else {
        d->code -= bound;
        d->range -= bound;
        bit = 1;
    }
    gv_prob_update(p, bit);
    return bit;
}

static inline unsigned gv_dec_symbol(gv_dec *d, gv_symmodel *m) {
    if (d->raw) {
        unsigned s = 0;
        for (int i = 0; i < m->nbits; i++) s = (s << 1) | gv_dec_rawbit(d);
        return s < m->nsym ? s : m->nsym - 1u; /* a corrupt stream may name no symbol */
    }
    gv_dec_normalize(d);
    uint32_t r = d->range / m->cum[m->nsym];
    /* s = how many of cum[1 .. nsym - 1] are <= code / r: the symbol whose interval holds
     * it (the last one too when a corrupt stream puts it past the total). cum[i] <= code / r
     * exactly when r cum[i] <= code (no overflow: r cum[i] <= range), which spares the
     * second division. */
    unsigned s = 0;
    for (unsigned i = 1; i < m->nsym; i++) s += r * m->cum[i] <= d->code;
    d->code -= r * m->cum[s];
    d->range = r * (m->cum[s + 1] - m->cum[s]);
    gv_symmodel_update(m, s);
    return s;
}

/* Bytes of input the decisions decoded so far rest on. */
static inline size_t gv_dec_tell(const gv_dec *d) {
    size_t used = d->raw ? (d->pos + 7) / 8 : d->pos;
    return used < d->len ? used : d->len;
}

#endif /* GV_RANGECODER_H */
