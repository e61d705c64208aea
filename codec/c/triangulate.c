// Stretch-adaptive triangulation of a geometry image (paper, Sect. 4.3, Algorithm 2; after
// Bayazit 2019): greedy region growing over the pixel grid.
//
// Vertices are the pixels, v = y * N + x at grid point (x, y). The region is a set of
// triangles whose corners are grid points; every triangle it ever takes has area 1/2 in the
// grid (a base of one pixel along a row or column and its apex on the next row or column),
// so by Pick's theorem it holds no grid point but its corners and its edges pass through
// none: a complete region uses every pixel, and two edges can only meet at a corner or
// cross properly. The region's boundary is a set of half-edges with the region on their
// left (counter-clockwise in (x, y)). Each boundary half-edge (p, q) carries a candidate, the
// best valid triangle (p, n, q) on its outer side among Algorithm 2's options a-d, at cost
// C = |r(n) - r(p)|^2 + |r(q) - r(n)|^2 (r: the pixel's xyz). The cheapest candidate of the
// whole boundary is added next (a binary heap; entries made stale by later growth are
// checked again when they come out, and their half-edge gets a fresh candidate).
//
// A candidate is valid when its apex lies on the grid and each of its two new edges either
// is already a boundary half-edge the other way round (then the two glue: the paper's ear
// and hole filling) or is not yet an edge and crosses no edge of the region (edges are
// indexed by the unit cells they touch).

#include "triangulate.h"

#include <assert.h>
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

enum { EMPTY = 0, BOUNDARY = 1, INTERIOR = 2 };

typedef struct {
    uint64_t key; // (p << 32) | q, for the half-edge p -> q
    int32_t state, cand;
} Slot;

typedef struct {
    float cost;
    int32_t p, q, n;
} Entry;

typedef struct {
    int N, reach;     // reach: the longest edge allowed, in pixels along a row or column
    const float *xyz; // (N * N, 3)
    Slot *slots;
    uint64_t mask;  // slots - 1, a power of two
    int32_t *head;  // (N - 1)^2 cells: first edge entry touching the cell, or -1
    int32_t *edges; // triples (a, b, next)
    size_t nedges, cap_edges;
    Entry *heap;
    size_t nheap, cap_heap;
    int32_t *faces;
    size_t nfaces, cap_faces;
} Tri;

static uint64_t hash64(uint64_t k) {
    k ^= k >> 33;
    k *= 0xff51afd7ed558ccdULL;
    k ^= k >> 33;
    return k;
}

static Slot *slot(Tri *t, int32_t p, int32_t q) { // the slot of p -> q (EMPTY if absent)
    const uint64_t key = ((uint64_t)(uint32_t)p << 32) | (uint32_t)q;
    for (uint64_t i = hash64(key) & t->mask;; i = (i + 1) & t->mask) {
        Slot *s = &t->slots[i];
        if (s->state == EMPTY) {
            s->key = key;
            s->cand = -1;
            return s;
        }
        if (s->key == key) return s;
    }
}

static int state(Tri *t, int32_t p, int32_t q) {
    const uint64_t key = ((uint64_t)(uint32_t)p << 32) | (uint32_t)q;
    for (uint64_t i = hash64(key) & t->mask;; i = (i + 1) & t->mask) {
        const Slot *s = &t->slots[i];
        if (s->state == EMPTY) return EMPTY;
        if (s->key == key) return s->state;
    }
}

static int grow(void **buf, size_t *cap, size_t need, size_t item) {
    if (need <= *cap) return 0;
    size_t c = *cap ? *cap : 1024;
    while (c < need) c *= 2;
    void *nb = realloc(*buf, c * item);
    if (!nb) return -1;
    *buf = nb;
    *cap = c;
    return 0;
}

static int64_t orient(int N, int32_t a, int32_t b, int32_t c) {
    const int64_t ax = a % N, ay = a / N, bx = b % N, by = b / N, cx = c % N, cy = c / N;
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax);
}

// The unit cells an edge is filed under (its bounding box, at least one cell thick) and
// those a query looks in (the box grown by one): any crossing point lies in a cell of both.
static void cell_range(int N, int32_t a, int32_t b, int grown, int *x0, int *x1, int *y0, int *y1) {
    const int ax = a % N, ay = a / N, bx = b % N, by = b / N;
    int lx = ax < bx ? ax : bx, hx = ax < bx ? bx : ax, ly = ay < by ? ay : by, hy = ay < by ? by : ay;
    if (grown) {
        lx -= 1, ly -= 1, hx += 1, hy += 1;
    } else {
        if (hx == lx) hx++;
        if (hy == ly) hy++;
    }
    const int last = N - 2; // cells 0 .. N - 2 in each direction
    *x0 = lx < 0 ? 0 : (lx > last ? last : lx);
    *y0 = ly < 0 ? 0 : (ly > last ? last : ly);
    *x1 = hx > last + 1 ? last + 1 : hx;
    *y1 = hy > last + 1 ? last + 1 : hy;
    if (*x1 <= *x0) *x1 = *x0 + 1;
    if (*y1 <= *y0) *y1 = *y0 + 1;
}

static int file_edge(Tri *t, int32_t a, int32_t b) {
    int x0, x1, y0, y1;
    cell_range(t->N, a, b, 0, &x0, &x1, &y0, &y1);
    for (int y = y0; y < y1; y++)
        for (int x = x0; x < x1; x++) {
            if (grow((void **)&t->edges, &t->cap_edges, 3 * (t->nedges + 1), sizeof(int32_t))) return -1;
            const int32_t cell = y * (t->N - 1) + x;
            int32_t *e = t->edges + 3 * t->nedges;
            e[0] = a, e[1] = b, e[2] = t->head[cell];
            t->head[cell] = (int32_t)t->nedges++;
        }
    return 0;
}

static int crosses(Tri *t, int32_t a, int32_t b) { // does a-b properly cross an edge of the region?
    int x0, x1, y0, y1;
    cell_range(t->N, a, b, 1, &x0, &x1, &y0, &y1);
    for (int y = y0; y < y1; y++)
        for (int x = x0; x < x1; x++)
            for (int32_t i = t->head[y * (t->N - 1) + x]; i >= 0; i = t->edges[3 * i + 2]) {
                const int32_t c = t->edges[3 * i], d = t->edges[3 * i + 1];
                if (c == a || c == b || d == a || d == b) continue;
                const int64_t o1 = orient(t->N, a, b, c), o2 = orient(t->N, a, b, d);
                const int64_t o3 = orient(t->N, c, d, a), o4 = orient(t->N, c, d, b);
                if (((o1 > 0 && o2 < 0) || (o1 < 0 && o2 > 0)) && ((o3 > 0 && o4 < 0) || (o3 < 0 && o4 > 0)))
                    return 1;
            }
    return 0;
}

static int new_edge_ok(Tri *t, int32_t p, int32_t q) { // p -> q as an edge of a triangle added on the left
    if (state(t, q, p) == BOUNDARY) return 1;          // glues to the region
    if (state(t, p, q) != EMPTY || state(t, q, p) != EMPTY) return 0;
    return !crosses(t, p, q);
}

static float sqdist(const Tri *t, int32_t a, int32_t b) {
    const float *u = t->xyz + 3 * (size_t)a, *v = t->xyz + 3 * (size_t)b;
    const float dx = u[0] - v[0], dy = u[1] - v[1], dz = u[2] - v[2];
    return dx * dx + dy * dy + dz * dz;
}

// Options a-d of Algorithm 2 for the triangle (p, n, q) on the outer side of p -> q: n one
// step along a row from q or p (when p, q are one row apart), or along a column (one column
// apart), on the side that makes (p, n, q) counter-clockwise.
static int32_t best_option(Tri *t, int32_t p, int32_t q, float *cost) {
    const int N = t->N, px = p % N, py = p / N, qx = q % N, qy = q / N;
    int32_t opts[4];
    int k = 0;
    for (int axis = 0; axis < 2; axis++) {
        if (axis == 0 && abs(py - qy) != 1) continue;
        if (axis == 1 && abs(px - qx) != 1) continue;
        for (int s = -1; s <= 1; s += 2)
            for (int from = 0; from < 2; from++) { // from q (options a, c), from p (b, d)
                const int bx = from ? px : qx, by = from ? py : qy;
                const int nx = bx + (axis == 0 ? s : 0), ny = by + (axis == 1 ? s : 0);
                if (nx < 0 || nx >= N || ny < 0 || ny >= N) continue;
                const int32_t n = ny * N + nx;
                if (n == p || n == q || orient(N, p, n, q) <= 0) continue;
                if (abs(nx - px) > t->reach || abs(ny - py) > t->reach || abs(nx - qx) > t->reach ||
                    abs(ny - qy) > t->reach)
                    continue;
                opts[k++] = n;
            }
    }
    int32_t best = -1;
    *cost = INFINITY;
    for (int i = 0; i < k; i++) {
        float c = sqdist(t, opts[i], p) + sqdist(t, q, opts[i]);
        if (!(c <= FLT_MAX)) c = FLT_MAX; // NaN or overflow: still an option, the costliest
        if (c < *cost && new_edge_ok(t, p, opts[i]) && new_edge_ok(t, opts[i], q)) *cost = c, best = opts[i];
    }
    return best;
}

static int push(Tri *t, float cost, int32_t p, int32_t q, int32_t n) {
    if (grow((void **)&t->heap, &t->cap_heap, t->nheap + 1, sizeof(Entry))) return -1;
    size_t i = t->nheap++;
    while (i > 0) {
        const size_t up = (i - 1) / 2;
        if (t->heap[up].cost <= cost) break;
        t->heap[i] = t->heap[up];
        i = up;
    }
    t->heap[i] = (Entry){cost, p, q, n};
    return 0;
}

static Entry pop(Tri *t) {
    const Entry top = t->heap[0], last = t->heap[--t->nheap];
    size_t i = 0;
    for (;;) {
        size_t c = 2 * i + 1;
        if (c >= t->nheap) break;
        if (c + 1 < t->nheap && t->heap[c + 1].cost < t->heap[c].cost) c++;
        if (t->heap[c].cost >= last.cost) break;
        t->heap[i] = t->heap[c];
        i = c;
    }
    if (t->nheap) t->heap[i] = last;
    return top;
}

static int candidate(Tri *t, int32_t p, int32_t q) { // give boundary half-edge p -> q its best candidate
    float cost;
    const int32_t n = best_option(t, p, q, &cost);
    slot(t, p, q)->cand = n;
    return n >= 0 ? push(t, cost, p, q, n) : 0;
}

static int add_face(Tri *t, int32_t a, int32_t b, int32_t c) {
    if (grow((void **)&t->faces, &t->cap_faces, 3 * (t->nfaces + 1), sizeof(int32_t))) return -1;
    int32_t *f = t->faces + 3 * t->nfaces++;
    f[0] = a, f[1] = b, f[2] = c;
    return 0;
}

// The seed: of the right triangles of the quads split along either diagonal, the one of
// smallest 3D perimeter, counter-clockwise.
static void seed(const Tri *t, int32_t out[3]) {
    const int N = t->N;
    float best = INFINITY;
    for (int y = 0; y + 1 < N; y++)
        for (int x = 0; x + 1 < N; x++) {
            const int32_t v00 = y * N + x, v10 = v00 + 1, v01 = v00 + N, v11 = v00 + N + 1;
            const int32_t tris[4][3] = {{v00, v10, v11}, {v00, v11, v01}, {v00, v10, v01}, {v10, v11, v01}};
            for (int k = 0; k < 4; k++) {
                const int32_t *r = tris[k];
                const float per = sqrtf(sqdist(t, r[0], r[1])) + sqrtf(sqdist(t, r[1], r[2])) +
                                  sqrtf(sqdist(t, r[2], r[0]));
                if (per < best) best = per, out[0] = r[0], out[1] = r[1], out[2] = r[2];
            }
        }
    if (orient(N, out[0], out[1], out[2]) < 0) {
        const int32_t s = out[1];
        out[1] = out[2], out[2] = s;
    }
}

// Region growing; returns 0, or -1 when out of memory.
static int run(Tri *t) {
    int32_t s[3];
    seed(t, s);
    if (add_face(t, s[0], s[1], s[2])) return -1;
    for (int i = 0; i < 3; i++) {
        slot(t, s[i], s[(i + 1) % 3])->state = BOUNDARY;
        if (file_edge(t, s[i], s[(i + 1) % 3])) return -1;
    }
    for (int i = 0; i < 3; i++)
        if (candidate(t, s[i], s[(i + 1) % 3])) return -1;
    while (t->nheap) {
        const Entry e = pop(t);
        Slot *he = slot(t, e.p, e.q);
        if (he->state != BOUNDARY || he->cand != e.n) continue;       // stale
        if (!new_edge_ok(t, e.p, e.n) || !new_edge_ok(t, e.n, e.q)) { // the region grew into it
            if (candidate(t, e.p, e.q)) return -1;
            continue;
        }
        if (add_face(t, e.p, e.n, e.q)) return -1;
        he->state = INTERIOR;
        slot(t, e.q, e.p)->state = INTERIOR;
        const int32_t sides[2][2] = {{e.p, e.n}, {e.n, e.q}};
        int open[2];
        for (int i = 0; i < 2; i++) {
            const int32_t a = sides[i][0], b = sides[i][1];
            Slot *back = slot(t, b, a);
            open[i] = back->state != BOUNDARY;
            if (!open[i]) { // glue: the edge is shared by two triangles of the region now
                back->state = INTERIOR;
                slot(t, a, b)->state = INTERIOR;
            } else {
                slot(t, a, b)->state = BOUNDARY;
                if (file_edge(t, a, b)) return -1;
            }
        }
        for (int i = 0; i < 2; i++)
            if (open[i] && candidate(t, sides[i][0], sides[i][1])) return -1;
    }
    return 0;
}

int gv_triangulate(const float *xyz, int N, int reach, int32_t **faces, size_t *nfaces) {
    *faces = NULL;
    *nfaces = 0;
    if (N < 2 || N > GV_TRI_MAX_N) return GV_TRI_ARGS;
    Tri t;
    memset(&t, 0, sizeof t);
    t.N = N;
    t.reach = reach < 1 ? 1 : reach;
    t.xyz = xyz;
    const size_t halves =
        6 * (size_t)(N - 1) * (N - 1) + 4 * (size_t)N; // every half-edge of a complete region
    size_t cap = 1;
    while (cap < 2 * halves) cap *= 2;
    t.slots = calloc(cap, sizeof(Slot));
    t.mask = cap - 1;
    t.head = malloc((size_t)(N - 1) * (N - 1) * sizeof(int32_t));
    int rc = GV_TRI_NOMEM;
    if (t.slots && t.head) {
        memset(t.head, 0xff, (size_t)(N - 1) * (N - 1) * sizeof(int32_t));
        rc = run(&t) ? GV_TRI_NOMEM : GV_TRI_OK;
    }
    free(t.slots), free(t.head), free(t.edges), free(t.heap);
    if (rc == GV_TRI_OK) {
        assert(t.nfaces <= 2 * (size_t)(N - 1) * (N - 1)); // Pick: a complete region has exactly that many
        *faces = t.faces, *nfaces = t.nfaces;
    } else {
        free(t.faces);
    }
    return rc;
}
