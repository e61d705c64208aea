// The faces stream of the connectivity block (face_walk.h; face_walk.py's _walk is the reference,
// FORMAT.md "faces" the specification). The faces so far are kept per vertex as a list of
// neighbours, each with the directions of the edges seen between the two; the vertices nearest a
// point are found in a grid of square cells over the places.
#include "face_walk.h"

#include <stdlib.h>
#include <string.h>

#include "rangecoder.h"

#define OUT 1 // u -> v seen
#define IN  2 // v -> u seen

enum { G_SEED, G_CORNER, G_ESCAPE, G_KINDS }; // what a gamma-coded number is (its own models)

typedef struct {
    int64_t v;
    int flags;
} nb_t;

typedef struct {
    nb_t *nb;
    int64_t n, cap;
} adj_t;

typedef struct { // a candidate, ranked by (k0, k1, v)
    int64_t k0, k1, v;
} cand_t;

typedef struct {
    int64_t V;
    const int64_t *q;
    int sign;
    adj_t *adj;
    uint8_t *visited;
    int64_t *gates, head, tail; // FIFO of (x, y, w): an edge x -> y of a face whose third corner is w
    int shift;                  // cells are 2^shift wide
    int64_t cells;              // per side
    int64_t *start, *items;     // vertices of cell k: items[start[k] .. start[k + 1] - 1], by index
    cand_t near[GV_FW_NEAR];
    int64_t nnear;
    cand_t *cand;
    int64_t ncand, cap;
    gv_prob across[2];
    gv_prob gamma[G_KINDS][GV_FW_GAMMA + 1];
    uint32_t rank_storage[3][GV_FW_RANKS + 2];
    gv_symmodel rank[3];
} walk_t;

static int flags_of(const walk_t *w, int64_t u, int64_t x) {
    const adj_t *l = &w->adj[u];
    for (int64_t i = 0; i < l->n; i++)
        if (l->nb[i].v == x) return l->nb[i].flags;
    return 0;
}

static int set_flag(walk_t *w, int64_t u, int64_t x, int flag) {
    adj_t *l = &w->adj[u];
    for (int64_t i = 0; i < l->n; i++)
        if (l->nb[i].v == x) {
            l->nb[i].flags |= flag;
            return 0;
        }
    if (l->n == l->cap) {
        int64_t cap = l->cap ? 2 * l->cap : 8;
        nb_t *nb = realloc(l->nb, (size_t)cap * sizeof(nb_t));
        if (!nb) return -1;
        l->nb = nb, l->cap = cap;
    }
    l->nb[l->n++] = (nb_t){x, flag};
    return 0;
}

// The face a -> b -> c: its edges seen, its corners visited, its other two edges queued as gates
// (all three for a seed).
static int add_face(walk_t *w, int64_t a, int64_t b, int64_t c, int seed) {
    const int64_t e[3][2] = {{a, b}, {b, c}, {c, a}};
    for (int k = 0; k < 3; k++)
        if (set_flag(w, e[k][0], e[k][1], OUT) || set_flag(w, e[k][1], e[k][0], IN)) return -1;
    w->visited[a] = w->visited[b] = w->visited[c] = 1;
    int64_t *g = w->gates + 3 * w->tail;
    if (seed) *g++ = a, *g++ = b, *g++ = c, w->tail++;
    *g++ = b, *g++ = c, *g++ = a;
    *g++ = c, *g++ = a, *g++ = b;
    w->tail += 2;
    return 0;
}

static int by_key(const void *pa, const void *pb) {
    const cand_t *a = pa, *b = pb;
    if (a->k0 != b->k0) return a->k0 < b->k0 ? -1 : 1;
    if (a->k1 != b->k1) return a->k1 < b->k1 ? -1 : 1;
    return (a->v > b->v) - (a->v < b->v);
}

static int64_t cell_of(const walk_t *w, int64_t x) {
    const int64_t c = x < 0 ? 0 : x >> w->shift;
    return c < w->cells ? c : w->cells - 1;
}

static int grid(walk_t *w) {
    int64_t top = 1;
    for (int64_t v = 0; v < 2 * w->V; v++) top = w->q[v] > top ? w->q[v] : top;
    w->shift = 0; // about two vertices per cell
    while (w->shift < 40 && ((top >> w->shift) + 1) * ((top >> w->shift) + 1) > w->V / 2 + 1) w->shift++;
    w->cells = (top >> w->shift) + 1;
    const int64_t n = w->cells * w->cells;
    w->start = calloc((size_t)(n + 1), sizeof(int64_t));
    w->items = malloc((size_t)w->V * sizeof(int64_t));
    if (!w->start || !w->items) return -1;
    for (int64_t v = 0; v < w->V; v++)
        w->start[cell_of(w, w->q[2 * v + 1]) * w->cells + cell_of(w, w->q[2 * v]) + 1]++;
    for (int64_t k = 0; k < n; k++) w->start[k + 1] += w->start[k];
    for (int64_t v = 0; v < w->V; v++) { // by index within a cell: start[k] counts up to start[k + 1]
        const int64_t k = cell_of(w, w->q[2 * v + 1]) * w->cells + cell_of(w, w->q[2 * v]);
        w->items[w->start[k]++] = v;
    }
    for (int64_t k = n; k > 0; k--) w->start[k] = w->start[k - 1];
    w->start[0] = 0;
    return 0;
}

// The GV_FW_NEAR vertices nearest (px, py) by (squared distance, index), into w->near.
static void nearest(walk_t *w, int64_t px, int64_t py) {
    const int64_t cx = cell_of(w, px), cy = cell_of(w, py), side = (int64_t)1 << w->shift;
    const int64_t want = w->V < GV_FW_NEAR ? w->V : GV_FW_NEAR;
    w->nnear = 0;
    for (int64_t r = 0;; r++) {
        // every cell of ring r+1 is at least r cells away from (px, py) on some axis
        if (w->nnear == want && r > 0 && (r - 1) * side * (r - 1) * side > w->near[want - 1].k0) break;
        if (cx - r < 0 && cy - r < 0 && cx + r >= w->cells && cy + r >= w->cells) break;
        for (int64_t j = cy - r; j <= cy + r; j++) {
            if (j < 0 || j >= w->cells) continue;
            const int64_t step = (j == cy - r || j == cy + r) ? 1 : 2 * r;
            for (int64_t i = cx - r; i <= cx + r; i += step ? step : 1) {
                if (i < 0 || i >= w->cells) continue;
                const int64_t k = j * w->cells + i;
                for (int64_t t = w->start[k]; t < w->start[k + 1]; t++) {
                    const int64_t v = w->items[t], dx = w->q[2 * v] - px, dy = w->q[2 * v + 1] - py;
                    const cand_t c = {dx * dx + dy * dy, 0, v};
                    if (w->nnear == want && by_key(&c, &w->near[want - 1]) >= 0) continue;
                    int64_t at = w->nnear < want ? w->nnear++ : want - 1; // insertion into the sorted list
                    while (at > 0 && by_key(&c, &w->near[at - 1]) < 0) w->near[at] = w->near[at - 1], at--;
                    w->near[at] = c;
                }
                if (r == 0) break;
            }
        }
    }
}

static int push(walk_t *w, int64_t k0, int64_t k1, int64_t v) {
    for (int64_t i = 0; i < w->ncand; i++)
        if (w->cand[i].v == v) return 0;
    if (w->ncand == w->cap) {
        int64_t cap = w->cap ? 2 * w->cap : 64;
        cand_t *c = realloc(w->cand, (size_t)cap * sizeof(cand_t));
        if (!c) return -1;
        w->cand = c, w->cap = cap;
    }
    w->cand[w->ncand++] = (cand_t){k0, k1, v};
    return 0;
}

// The candidates for the corner c of the face y -> x -> c across the gate x -> y (whose face has
// the third corner wv), ranked, in w->cand; returns the context (front vertices, at most 2) or -1.
static int candidates(walk_t *w, int64_t x, int64_t y, int64_t wv) {
    const int64_t *q = w->q;
    const int64_t px = q[2 * x] + q[2 * y] - q[2 * wv], py = q[2 * x + 1] + q[2 * y + 1] - q[2 * wv + 1];
    w->ncand = 0;
    int front = 0;
    // the front: c -> x seen but not x -> c, or y -> c seen but not c -> y
    for (int side = 0; side < 2; side++) {
        const adj_t *l = &w->adj[side ? y : x];
        const int want = side ? OUT : IN;
        for (int64_t i = 0; i < l->n; i++) {
            const int64_t t = l->nb[i].v;
            if (l->nb[i].flags != want || t == x || t == y) continue;
            const int64_t dx = q[2 * t] - px, dy = q[2 * t + 1] - py, before = w->ncand;
            if (push(w, 0, dx * dx + dy * dy, t)) return -1;
            front += w->ncand > before;
        }
    }
    nearest(w, px, py);
    const int64_t ex = q[2 * x] - q[2 * y], ey = q[2 * x + 1] - q[2 * y + 1];
    for (int64_t i = 0; i < w->nnear; i++) {
        const int64_t t = w->near[i].v, d = w->near[i].k0;
        if (t == x || t == y) continue;
        const int64_t s = ex * (q[2 * t + 1] - q[2 * y + 1]) - ey * (q[2 * t] - q[2 * y]);
        const int rc = (w->sign > 0 ? s <= 0 : s >= 0) ? push(w, 1, d, t)
                       : w->visited[t]                 ? push(w, 0, 100 * d, t)
                                                       : push(w, 0, 11 * d, t);
        if (rc) return -1;
    }
    qsort(w->cand, (size_t)w->ncand, sizeof(cand_t), by_key);
    if (w->ncand > GV_FW_RANKS) w->ncand = GV_FW_RANKS;
    return front < 2 ? front : 2;
}

static int start(walk_t *w, int64_t V, const int64_t *q, int sign, int64_t F) {
    memset(w, 0, sizeof(*w));
    w->V = V, w->q = q, w->sign = sign;
    for (int64_t v = 0; v < 2 * V; v++)
        if (q[v] < 0 || q[v] >= (1 << 24)) return GV_FW_ARGS;
    w->adj = calloc((size_t)(V > 0 ? V : 1), sizeof(adj_t));
    w->visited = calloc((size_t)(V > 0 ? V : 1), 1);
    w->gates = malloc((size_t)(3 * F + 3) * 3 * sizeof(int64_t)); // a seed queues 3 gates, a face 2
    if (!w->adj || !w->visited || !w->gates || grid(w)) return GV_FW_NOMEM;
    w->across[0] = w->across[1] = GV_PROB_INIT;
    for (int k = 0; k < G_KINDS; k++)
        for (int i = 0; i <= GV_FW_GAMMA; i++) w->gamma[k][i] = GV_PROB_INIT;
    for (int k = 0; k < 3; k++) gv_symmodel_init(&w->rank[k], w->rank_storage[k], GV_FW_RANKS + 1, 5);
    return GV_FW_OK;
}

static void finish(walk_t *w) {
    if (w->adj)
        for (int64_t v = 0; v < w->V; v++) free(w->adj[v].nb);
    free(w->adj), free(w->visited), free(w->gates), free(w->start), free(w->items), free(w->cand);
}

// n >= 0 as Elias gamma: the bit length k of n + 1 in unary (adaptive, one model per place), then
// its k - 1 bits below the top one, each at probability 1/2.
static void put_gamma(gv_enc *e, gv_prob *unary, uint64_t n) {
    const uint64_t m = n + 1;
    int k = 0;
    while ((m >> k) > 1) k++;
    for (int i = 0; i < k; i++) gv_enc_bit(e, &unary[i], 1);
    gv_enc_bit(e, &unary[k], 0);
    for (int i = k - 1; i >= 0; i--) {
        gv_prob half = GV_PROB_INIT;
        gv_enc_bit(e, &half, (int)((m >> i) & 1));
    }
}

static int get_gamma(gv_dec *d, gv_prob *unary, uint64_t *n) {
    int k = 0;
    while (gv_dec_bit(d, &unary[k]))
        if (++k > GV_FW_GAMMA) return GV_FW_GAMMA_LONG;
    uint64_t m = 1;
    for (int i = 0; i < k; i++) {
        gv_prob half = GV_PROB_INIT;
        m = (m << 1) | (uint64_t)gv_dec_bit(d, &half);
    }
    *n = m - 1;
    return GV_FW_OK;
}

static uint64_t zigzag(int64_t d) { return d >= 0 ? (uint64_t)d << 1 : ((uint64_t)(-d) << 1) - 1; }

static int64_t unzigzag(uint64_t z) { return z & 1 ? -(int64_t)(z >> 1) - 1 : (int64_t)(z >> 1); }

typedef struct { // a half-edge u -> v of face f
    int64_t u, v, f;
} half_t;

static int by_edge(const void *pa, const void *pb) {
    const half_t *a = pa, *b = pb;
    if (a->u != b->u) return a->u < b->u ? -1 : 1;
    if (a->v != b->v) return a->v < b->v ? -1 : 1;
    return (a->f > b->f) - (a->f < b->f);
}

// The first face not yet coded with the edge u -> v, or -1.
static int64_t face_with(const half_t *he, int64_t n, const uint8_t *done, int64_t u, int64_t v) {
    int64_t lo = 0, hi = n;
    while (lo < hi) {
        const int64_t mid = lo + (hi - lo) / 2;
        if (he[mid].u < u || (he[mid].u == u && he[mid].v < v))
            lo = mid + 1;
        else
            hi = mid;
    }
    for (; lo < n && he[lo].u == u && he[lo].v == v; lo++)
        if (!done[he[lo].f]) return he[lo].f;
    return -1;
}

static int encode_walk(walk_t *w, gv_enc *e, int64_t F, const int64_t *faces, const half_t *he,
                       uint8_t *done) {
    int64_t coded = 0, seed = 0, prev = 0;
    while (coded < F) {
        while (done[seed]) seed++;
        const int64_t *s = faces + 3 * seed;
        put_gamma(e, w->gamma[G_SEED], (uint64_t)(s[0] - prev));
        put_gamma(e, w->gamma[G_CORNER], (uint64_t)(s[1] - s[0] - 1));
        put_gamma(e, w->gamma[G_CORNER], (uint64_t)(s[2] - s[0] - 1));
        prev = s[0], done[seed] = 1, coded++;
        if (add_face(w, s[0], s[1], s[2], 1)) return GV_FW_NOMEM;
        while (coded < F && w->head < w->tail) {
            const int64_t *g = w->gates + 3 * w->head++, x = g[0], y = g[1], wv = g[2];
            if (flags_of(w, y, x) & OUT) continue; // y -> x seen: the face across is known
            for (int more = 0; coded < F; more = 1) {
                const int64_t f = face_with(he, 3 * F, done, y, x);
                gv_enc_bit(e, &w->across[more], f >= 0);
                if (f < 0) break;
                const int64_t *t = faces + 3 * f, c = t[0] != x && t[0] != y   ? t[0]
                                                      : t[1] != x && t[1] != y ? t[1]
                                                                               : t[2];
                const int ctx = candidates(w, x, y, wv);
                if (ctx < 0) return GV_FW_NOMEM;
                int64_t r = 0;
                while (r < w->ncand && w->cand[r].v != c) r++;
                gv_enc_symbol(e, &w->rank[ctx], r < w->ncand ? (unsigned)r : GV_FW_RANKS);
                if (r == w->ncand) put_gamma(e, w->gamma[G_ESCAPE], zigzag(c - x));
                done[f] = 1, coded++;
                if (add_face(w, y, x, c, 0)) return GV_FW_NOMEM;
            }
        }
    }
    return gv_enc_failed(e) ? GV_FW_NOMEM : GV_FW_OK;
}

int gv_face_walk_encode(int64_t V, const int64_t *q, int sign, int64_t F, const int64_t *faces, uint8_t **out,
                        size_t *len) {
    *out = NULL, *len = 0;
    for (int64_t i = 0; i < F; i++) {
        const int64_t *t = faces + 3 * i;
        if (t[0] < 0 || t[1] >= V || t[2] >= V || t[1] <= t[0] || t[2] <= t[0] || t[1] == t[2] ||
            (i && t[0] < t[-3]))
            return GV_FW_ARGS;
    }
    walk_t w;
    gv_enc e;
    gv_enc_init(&e, 0, SIZE_MAX);
    half_t *he = malloc((size_t)(3 * F + 1) * sizeof(half_t));
    uint8_t *done = calloc((size_t)F + 1, 1);
    int rc = start(&w, V, q, sign, F);
    if (rc == GV_FW_OK && (!he || !done)) rc = GV_FW_NOMEM;
    if (rc == GV_FW_OK) {
        for (int64_t i = 0; i < F; i++)
            for (int k = 0; k < 3; k++)
                he[3 * i + k] = (half_t){faces[3 * i + k], faces[3 * i + (k + 1) % 3], i};
        qsort(he, (size_t)(3 * F), sizeof(half_t), by_edge);
        rc = encode_walk(&w, &e, F, faces, he, done);
    }
    finish(&w), free(he), free(done);
    if (rc == GV_FW_OK) {
        gv_enc_flush(&e);
        if (gv_enc_failed(&e)) rc = GV_FW_NOMEM;
    }
    if (rc != GV_FW_OK) {
        gv_enc_free(&e);
        return rc;
    }
    *out = e.buf, *len = e.len;
    return GV_FW_OK;
}

static int decode_walk(walk_t *w, gv_dec *d, int64_t F, int64_t *faces) {
    int64_t decoded = 0, prev = 0;
    uint64_t n[3];
    while (decoded < F) {
        for (int k = 0; k < 3; k++) {
            const int rc = get_gamma(d, w->gamma[k ? G_CORNER : G_SEED], &n[k]);
            if (rc) return rc;
        }
        if (n[0] >= (uint64_t)(w->V - prev)) return GV_FW_SEED;
        const int64_t a = prev + (int64_t)n[0];
        if (n[1] >= (uint64_t)(w->V - a - 1) || n[2] >= (uint64_t)(w->V - a - 1) || n[1] == n[2])
            return GV_FW_SEED;
        int64_t *s = faces + 3 * decoded++;
        s[0] = a, s[1] = a + 1 + (int64_t)n[1], s[2] = a + 1 + (int64_t)n[2], prev = a;
        if (add_face(w, s[0], s[1], s[2], 1)) return GV_FW_NOMEM;
        while (decoded < F && w->head < w->tail) {
            const int64_t *g = w->gates + 3 * w->head++, x = g[0], y = g[1], wv = g[2];
            if (flags_of(w, y, x) & OUT) continue;
            for (int more = 0; decoded < F; more = 1) {
                if (!gv_dec_bit(d, &w->across[more])) break;
                const int ctx = candidates(w, x, y, wv);
                if (ctx < 0) return GV_FW_NOMEM;
                const unsigned r = gv_dec_symbol(d, &w->rank[ctx]);
                int64_t c;
                if (r < GV_FW_RANKS) {
                    if ((int64_t)r >= w->ncand) return GV_FW_RANK;
                    c = w->cand[r].v;
                } else {
                    uint64_t z;
                    const int rc = get_gamma(d, w->gamma[G_ESCAPE], &z);
                    if (rc) return rc;
                    if (z > (uint64_t)2 * (uint64_t)w->V) return GV_FW_ESCAPE;
                    c = x + unzigzag(z);
                    if (c < 0 || c >= w->V || c == x || c == y) return GV_FW_ESCAPE;
                }
                int64_t *t = faces + 3 * decoded++;
                t[0] = y, t[1] = x, t[2] = c;
                if (add_face(w, y, x, c, 0)) return GV_FW_NOMEM;
            }
        }
    }
    return gv_dec_ok(d) ? GV_FW_OK : GV_FW_SHORT;
}

int gv_face_walk_decode(int64_t V, const int64_t *q, int sign, int64_t F, const uint8_t *data, size_t len,
                        int64_t *faces) {
    walk_t w;
    gv_dec d;
    int rc = start(&w, V, q, sign, F);
    if (rc == GV_FW_OK) {
        gv_dec_init(&d, data, len, 0);
        rc = decode_walk(&w, &d, F, faces);
    }
    finish(&w);
    return rc;
}
