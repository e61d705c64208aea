// The faces stream of the connectivity block (face_walk.h; face_walk.py's _walk is the reference,
// FORMAT.md "faces" the specification). The directed edges seen are kept in a hash set, each
// vertex's neighbours in the order they were met; the vertices nearest a point are found in a
// quadtree over the places (the vertices in Morton order). A gate looks at GV_FW_FRONT_SCAN
// neighbours at most, and the search at GV_FW_NEAR vertices of any one place.
#include "face_walk.h"

#include <stdlib.h>
#include <string.h>

#include "rangecoder.h"

enum { G_SEED, G_CORNER, G_ESCAPE, G_KINDS }; // what a gamma-coded number is (its own models)

typedef struct { // vertex indices are below 2^24: int32 halves the lists
    int32_t *v;
    int64_t n, cap;
} adj_t;

typedef struct { // a candidate, ranked by (k0, k1, v)
    int64_t k0, k1, v;
} cand_t;

typedef struct {
    int64_t V;
    const int64_t *q;
    int sign;
    uint64_t *edges; // hash set of the directed edges seen: u << 25 | v, plus 1 (0 is empty)
    uint64_t mask;
    adj_t *adj;
    uint8_t *visited;
    int64_t *stamp, gate; // a candidate is listed once per gate: stamp[v] == gate
    int32_t *gates;       // FIFO of (x, y, w): an edge x -> y of a face whose third corner is w
    int64_t head, tail;
    int levels;      // the places lie in the square of side 2^levels at (0, 0)
    uint64_t *codes; // the vertices' Morton codes, sorted
    int64_t *items;  // the vertices in that order (ties by index)
    cand_t near[GV_FW_NEAR];
    int64_t nnear;
    cand_t cand[2 * GV_FW_FRONT_SCAN + GV_FW_NEAR];
    int64_t ncand;
    gv_prob across[2];
    gv_prob gamma[G_KINDS][GV_FW_GAMMA + 1];
    uint32_t rank_storage[3][GV_FW_RANKS + 2];
    gv_symmodel rank[3];
} walk_t;

static uint64_t *slot(const walk_t *w, int64_t u, int64_t v) {
    const uint64_t key = ((uint64_t)u << 25 | (uint64_t)v) + 1;
    uint64_t i = (key * 0x9E3779B97F4A7C15ull) >> 20 & w->mask;
    while (w->edges[i] && w->edges[i] != key) i = (i + 1) & w->mask;
    return &w->edges[i];
}

static int seen(const walk_t *w, int64_t u, int64_t v) { return *slot(w, u, v) != 0; }

static int meet(walk_t *w, int64_t u, int64_t v) {
    adj_t *l = &w->adj[u];
    if (l->n == l->cap) {
        int64_t cap = l->cap ? 2 * l->cap : 8;
        int32_t *nb = realloc(l->v, (size_t)cap * sizeof(int32_t));
        if (!nb) return -1;
        l->v = nb, l->cap = cap;
    }
    l->v[l->n++] = (int32_t)v;
    return 0;
}

// The face a -> b -> c: its edges seen (an edge's ends met, in order, if neither direction was
// seen), its corners visited, its other two edges queued as gates (all three for a seed).
static int add_face(walk_t *w, int64_t a, int64_t b, int64_t c, int seed) {
    const int64_t e[3][2] = {{a, b}, {b, c}, {c, a}};
    for (int k = 0; k < 3; k++) {
        const int64_t u = e[k][0], v = e[k][1];
        uint64_t *s = slot(w, u, v);
        if (*s) continue;
        if (!seen(w, v, u) && (meet(w, u, v) || meet(w, v, u))) return -1;
        *s = ((uint64_t)u << 25 | (uint64_t)v) + 1;
    }
    w->visited[a] = w->visited[b] = w->visited[c] = 1;
    const int32_t ia = (int32_t)a, ib = (int32_t)b, ic = (int32_t)c; // below 2^24 (start)
    int32_t *g = w->gates + 3 * w->tail;
    if (seed) *g++ = ia, *g++ = ib, *g++ = ic, w->tail++;
    *g++ = ib, *g++ = ic, *g++ = ia;
    *g++ = ic, *g++ = ia, *g++ = ib;
    w->tail += 2;
    return 0;
}

static int by_key(const void *pa, const void *pb) {
    const cand_t *a = pa, *b = pb;
    if (a->k0 != b->k0) return a->k0 < b->k0 ? -1 : 1;
    if (a->k1 != b->k1) return a->k1 < b->k1 ? -1 : 1;
    return (a->v > b->v) - (a->v < b->v);
}

static uint64_t spread(uint64_t v) { // the bits of v (below 2^24) to the even places
    v = (v | v << 16) & 0x0000FFFF0000FFFFull;
    v = (v | v << 8) & 0x00FF00FF00FF00FFull;
    v = (v | v << 4) & 0x0F0F0F0F0F0F0F0Full;
    v = (v | v << 2) & 0x3333333333333333ull;
    return (v | v << 1) & 0x5555555555555555ull;
}

static uint64_t morton(int64_t x, int64_t y) { return spread((uint64_t)x) | spread((uint64_t)y) << 1; }

static int by_code(const void *pa, const void *pb) { // (code, vertex) pairs
    const uint64_t *a = pa, *b = pb;
    if (a[0] != b[0]) return a[0] < b[0] ? -1 : 1;
    return (a[1] > b[1]) - (a[1] < b[1]);
}

// The vertices sorted by (Morton code of their place, index): every square of the quadtree over
// the 2^24 x 2^24 grid is a run of them.
static int index_places(walk_t *w) {
    uint64_t *pairs = malloc((size_t)(w->V > 0 ? w->V : 1) * 2 * sizeof(uint64_t));
    w->codes = malloc((size_t)(w->V > 0 ? w->V : 1) * sizeof(uint64_t));
    w->items = malloc((size_t)(w->V > 0 ? w->V : 1) * sizeof(int64_t));
    if (!pairs || !w->codes || !w->items) {
        free(pairs);
        return -1;
    }
    w->levels = 0;
    for (int64_t v = 0; v < 2 * w->V; v++)
        while (w->q[v] >> w->levels) w->levels++;
    for (int64_t v = 0; v < w->V; v++)
        pairs[2 * v] = morton(w->q[2 * v], w->q[2 * v + 1]), pairs[2 * v + 1] = (uint64_t)v;
    qsort(pairs, (size_t)w->V, 2 * sizeof(uint64_t), by_code);
    for (int64_t i = 0; i < w->V; i++) w->codes[i] = pairs[2 * i], w->items[i] = (int64_t)pairs[2 * i + 1];
    free(pairs);
    return 0;
}

static int64_t first_at(const walk_t *w, int64_t lo, int64_t hi,
                        uint64_t code) { // first i in lo..hi with codes[i] >= code
    while (lo < hi) {
        const int64_t mid = lo + (hi - lo) / 2;
        if (w->codes[mid] < code)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo;
}

static int64_t box_d2(int64_t px, int64_t py, int64_t x0, int64_t y0, int64_t size) {
    const int64_t dx = px < x0 ? x0 - px : px > x0 + size - 1 ? px - (x0 + size - 1) : 0;
    const int64_t dy = py < y0 ? y0 - py : py > y0 + size - 1 ? py - (y0 + size - 1) : 0;
    return dx * dx + dy * dy;
}

static void insert(walk_t *w, int64_t d, int64_t v) {
    const cand_t c = {d, 0, v};
    if (w->nnear == GV_FW_NEAR && by_key(&c, &w->near[GV_FW_NEAR - 1]) >= 0) return;
    int64_t at = w->nnear < GV_FW_NEAR ? w->nnear++ : GV_FW_NEAR - 1; // into the sorted list
    while (at > 0 && by_key(&c, &w->near[at - 1]) < 0) w->near[at] = w->near[at - 1], at--;
    w->near[at] = c;
}

// The square of side 2^level at (x0, y0), whose vertices are items[lo .. hi - 1]: skipped if it
// cannot hold a vertex nearer than the GV_FW_NEAR-th so far, else its children nearest first.
// A square of one place holds its vertices by index: only its first GV_FW_NEAR can count.
static void visit(walk_t *w, int64_t px, int64_t py, int64_t x0, int64_t y0, int level, int64_t lo,
                  int64_t hi, uint64_t base) {
    if (lo >= hi) return;
    const int64_t size = (int64_t)1 << level;
    if (w->nnear == GV_FW_NEAR && box_d2(px, py, x0, y0, size) > w->near[GV_FW_NEAR - 1].k0) return;
    if (level == 0 || hi - lo <= GV_FW_LEAF) {
        for (int64_t i = lo; i < hi && (level > 0 || i < lo + GV_FW_NEAR); i++) {
            const int64_t v = w->items[i], dx = w->q[2 * v] - px, dy = w->q[2 * v + 1] - py;
            insert(w, dx * dx + dy * dy, v);
        }
        return;
    }
    const int64_t half = size / 2;
    const uint64_t quarter = (uint64_t)1 << (2 * (level - 1));
    int64_t cut[5] = {lo, 0, 0, 0, hi}, d[4];
    for (int k = 1; k < 4; k++) cut[k] = first_at(w, cut[k - 1], hi, base + (uint64_t)k * quarter);
    int order[4] = {0, 1, 2, 3};
    for (int k = 0; k < 4; k++) d[k] = box_d2(px, py, x0 + (k & 1) * half, y0 + (k >> 1) * half, half);
    for (int i = 1; i < 4; i++) // nearest child first (ties in Morton order)
        for (int j = i; j > 0 && d[order[j]] < d[order[j - 1]]; j--) {
            const int t = order[j];
            order[j] = order[j - 1], order[j - 1] = t;
        }
    for (int i = 0; i < 4; i++) {
        const int k = order[i];
        visit(w, px, py, x0 + (k & 1) * half, y0 + (k >> 1) * half, level - 1, cut[k], cut[k + 1],
              base + (uint64_t)k * quarter);
    }
}

// The GV_FW_NEAR vertices nearest (px, py) by (squared distance, index), into w->near.
static void nearest(walk_t *w, int64_t px, int64_t py) {
    w->nnear = 0;
    visit(w, px, py, 0, 0, w->levels, 0, w->V, 0);
}

static void push(walk_t *w, int64_t k0, int64_t k1, int64_t v) {
    if (w->stamp[v] == w->gate) return;
    w->stamp[v] = w->gate;
    w->cand[w->ncand++] = (cand_t){k0, k1, v};
}

// The candidates for the corner c of the face y -> x -> c across the gate x -> y (whose face has
// the third corner wv), ranked, in w->cand; returns the context (front vertices, at most 2).
static int candidates(walk_t *w, int64_t x, int64_t y, int64_t wv) {
    const int64_t *q = w->q;
    const int64_t px = q[2 * x] + q[2 * y] - q[2 * wv], py = q[2 * x + 1] + q[2 * y + 1] - q[2 * wv + 1];
    w->ncand = 0;
    w->gate++;
    w->stamp[x] = w->stamp[y] = w->gate;
    // the front, among the first neighbours met: t -> x seen but not x -> t, or y -> t but not t -> y
    for (int side = 0; side < 2; side++) {
        const adj_t *l = &w->adj[side ? y : x];
        for (int64_t i = 0; i < l->n && i < GV_FW_FRONT_SCAN; i++) {
            const int64_t t = l->v[i];
            if (side ? !seen(w, y, t) || seen(w, t, y) : !seen(w, t, x) || seen(w, x, t)) continue;
            const int64_t dx = q[2 * t] - px, dy = q[2 * t + 1] - py;
            push(w, 0, dx * dx + dy * dy, t);
        }
    }
    const int front = w->ncand < 2 ? (int)w->ncand : 2;
    nearest(w, px, py);
    const int64_t ex = q[2 * x] - q[2 * y], ey = q[2 * x + 1] - q[2 * y + 1];
    for (int64_t i = 0; i < w->nnear; i++) {
        const int64_t t = w->near[i].v, d = w->near[i].k0;
        const int64_t s = ex * (q[2 * t + 1] - q[2 * y + 1]) - ey * (q[2 * t] - q[2 * y]);
        if (w->sign > 0 ? s <= 0 : s >= 0)
            push(w, 1, d, t);
        else
            push(w, 0, (w->visited[t] ? GV_FW_VISITED : GV_FW_NEW) * d, t);
    }
    qsort(w->cand, (size_t)w->ncand, sizeof(cand_t), by_key);
    if (w->ncand > GV_FW_RANKS) w->ncand = GV_FW_RANKS;
    return front;
}

static int start(walk_t *w, int64_t V, const int64_t *q, int sign, int64_t F) {
    memset(w, 0, sizeof(*w));
    w->V = V, w->q = q, w->sign = sign;
    if (V > (1 << 24)) return GV_FW_ARGS;
    for (int64_t v = 0; v < 2 * V; v++)
        if (q[v] < 0 || q[v] >= (1 << 24)) return GV_FW_ARGS;
    uint64_t size = 16;
    while (size < 6 * (uint64_t)F + 6) size <<= 1; // at most 3 F edges: half full at most
    w->mask = size - 1;
    w->edges = calloc((size_t)size, sizeof(uint64_t));
    w->adj = calloc((size_t)(V > 0 ? V : 1), sizeof(adj_t));
    w->visited = calloc((size_t)(V > 0 ? V : 1), 1);
    w->stamp = calloc((size_t)(V > 0 ? V : 1), sizeof(int64_t));
    w->gates = malloc((size_t)(3 * F + 3) * 3 * sizeof(int32_t)); // a seed queues 3 gates, a face 2
    if (!w->edges || !w->adj || !w->visited || !w->stamp || !w->gates || index_places(w)) return GV_FW_NOMEM;
    w->across[0] = w->across[1] = GV_PROB_INIT;
    for (int k = 0; k < G_KINDS; k++)
        for (int i = 0; i <= GV_FW_GAMMA; i++) w->gamma[k][i] = GV_PROB_INIT;
    for (int k = 0; k < 3; k++) gv_symmodel_init(&w->rank[k], w->rank_storage[k], GV_FW_RANKS + 1, 5);
    return GV_FW_OK;
}

static void finish(walk_t *w) {
    if (w->adj)
        for (int64_t v = 0; v < w->V; v++) free(w->adj[v].v);
    free(w->edges), free(w->adj), free(w->visited), free(w->stamp), free(w->gates), free(w->codes),
        free(w->items);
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
            const int32_t *g = w->gates + 3 * w->head++;
            const int64_t x = g[0], y = g[1], wv = g[2];
            if (seen(w, y, x)) continue; // the face across is known
            for (int more = 0; coded < F; more = 1) {
                const int64_t f = face_with(he, 3 * F, done, y, x);
                gv_enc_bit(e, &w->across[more], f >= 0);
                if (f < 0) break;
                const int64_t *t = faces + 3 * f, c = t[0] != x && t[0] != y   ? t[0]
                                                      : t[1] != x && t[1] != y ? t[1]
                                                                               : t[2];
                const int ctx = candidates(w, x, y, wv);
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
            const int32_t *g = w->gates + 3 * w->head++;
            const int64_t x = g[0], y = g[1], wv = g[2];
            if (seen(w, y, x)) continue;
            for (int more = 0; decoded < F; more = 1) {
                if (!gv_dec_bit(d, &w->across[more])) break;
                const int ctx = candidates(w, x, y, wv);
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
