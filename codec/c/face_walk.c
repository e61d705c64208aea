// The face walk of the connectivity block (face_walk.h; face_walk.py's _walk is the reference,
// FORMAT.md "face ranks" the specification). The faces so far are kept per vertex as a list of
// neighbours, each with the directions of the edges seen between the two.
#include "face_walk.h"

#include <stdlib.h>
#include <string.h>

#define OUT 1 // u -> v seen
#define IN  2 // v -> u seen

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
    cand_t *c;
    int64_t n, cap;
} list_t;

typedef struct {
    int64_t V;
    const int64_t *q;
    int sign;
    adj_t *adj;
    list_t known, rest;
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

static int add_edge(walk_t *w, int64_t u, int64_t v) {
    return set_flag(w, u, v, OUT) || set_flag(w, v, u, IN);
}

static int push(list_t *l, int64_t k0, int64_t k1, int64_t v) {
    if (l->n == l->cap) {
        int64_t cap = l->cap ? 2 * l->cap : 64;
        cand_t *c = realloc(l->c, (size_t)cap * sizeof(cand_t));
        if (!c) return -1;
        l->c = c, l->cap = cap;
    }
    l->c[l->n++] = (cand_t){k0, k1, v};
    return 0;
}

static int by_key(const void *pa, const void *pb) {
    const cand_t *a = pa, *b = pb;
    if (a->k0 != b->k0) return a->k0 < b->k0 ? -1 : 1;
    if (a->k1 != b->k1) return a->k1 < b->k1 ? -1 : 1;
    return (a->v > b->v) - (a->v < b->v);
}

static void sort(list_t *l) {
    if (l->n > 1)
        qsort(l->c, (size_t)l->n, sizeof(cand_t), by_key); // (qsort of NULL is undefined, even of 0)
}

static int64_t index_of(const list_t *l, int64_t x) {
    for (int64_t i = 0; i < l->n; i++)
        if (l->c[i].v == x) return i;
    return -1;
}

static int64_t d2(const int64_t *q, int64_t x, int64_t y) {
    const int64_t dx = q[2 * x] - q[2 * y], dy = q[2 * x + 1] - q[2 * y + 1];
    return dx * dx + dy * dy;
}

// b's first candidates: the x > a with x -> a seen and a -> x not (the open edges into a).
static int known_b(walk_t *w, int64_t a) {
    w->known.n = 0;
    const adj_t *l = &w->adj[a];
    for (int64_t i = 0; i < l->n; i++) {
        const int64_t x = l->nb[i].v;
        if (x > a && (l->nb[i].flags & IN) && !(l->nb[i].flags & OUT) &&
            push(&w->known, d2(w->q, x, a), x, x))
            return -1;
    }
    sort(&w->known);
    return 0;
}

// b's other candidates: the near ones with a -> x not seen, not already known, in their order.
static int rest_b(walk_t *w, int64_t a, const int64_t *near) {
    w->rest.n = 0;
    for (int k = 0; k < GV_FW_NEAR; k++) {
        const int64_t x = near[k];
        if (x >= 0 && !(flags_of(w, a, x) & OUT) && index_of(&w->known, x) < 0 && push(&w->rest, 0, 0, x))
            return -1;
    }
    return 0;
}

// Whether y can close the face a -> b on its side (face_walk._third's filter).
static int closes(const walk_t *w, int64_t a, int64_t b, int64_t y) {
    if (y <= a || y == b) return 0;
    const int64_t *q = w->q;
    const int64_t dx = q[2 * b] - q[2 * a], dy = q[2 * b + 1] - q[2 * a + 1];
    const int64_t cross = dx * (q[2 * y + 1] - q[2 * a + 1]) - dy * (q[2 * y] - q[2 * a]);
    if ((cross > 0) != (w->sign > 0)) return 0;
    return !(flags_of(w, b, y) & OUT) && !(flags_of(w, y, a) & OUT);
}

static int64_t d2_mid(const int64_t *q, int64_t a, int64_t b, int64_t y) {
    const int64_t dx = 2 * q[2 * y] - q[2 * a] - q[2 * b],
                  dy = 2 * q[2 * y + 1] - q[2 * a + 1] - q[2 * b + 1];
    return dx * dx + dy * dy;
}

// c's first candidates: the neighbours of a or b that close the face, the common ones first.
static int known_c(walk_t *w, int64_t a, int64_t b) {
    w->known.n = 0;
    const adj_t *la = &w->adj[a], *lb = &w->adj[b];
    for (int64_t i = 0; i < la->n; i++) {
        const int64_t y = la->nb[i].v;
        if (closes(w, a, b, y) && push(&w->known, flags_of(w, b, y) ? 0 : 1, d2_mid(w->q, a, b, y), y))
            return -1;
    }
    for (int64_t i = 0; i < lb->n; i++) {
        const int64_t y = lb->nb[i].v;
        if (!flags_of(w, a, y) && closes(w, a, b, y) && push(&w->known, 1, d2_mid(w->q, a, b, y), y))
            return -1;
    }
    sort(&w->known);
    return 0;
}

// c's other candidates: the near ones that close the face, not already known, nearest the edge's middle
// first.
static int rest_c(walk_t *w, int64_t a, int64_t b, const int64_t *near) {
    w->rest.n = 0;
    for (int k = 0; k < GV_FW_NEAR; k++) {
        const int64_t y = near[k];
        if (y >= 0 && index_of(&w->known, y) < 0 && closes(w, a, b, y) &&
            push(&w->rest, 1, d2_mid(w->q, a, b, y), y))
            return -1;
    }
    sort(&w->rest);
    return 0;
}

static int start(walk_t *w, int64_t V, const int64_t *q, int64_t F, const int64_t *a, const int64_t *near,
                 int sign) {
    memset(w, 0, sizeof(*w));
    for (int64_t i = 0; i < F; i++) {
        if (a[i] < 0 || a[i] >= V) return GV_FW_ARGS;
        for (int k = 0; k < GV_FW_NEAR; k++) {
            const int64_t x = near[i * GV_FW_NEAR + k];
            if (x < -1 || x >= V || (x >= 0 && x <= a[i])) return GV_FW_ARGS;
        }
    }
    w->V = V, w->q = q, w->sign = sign;
    w->adj = calloc((size_t)(V > 0 ? V : 1), sizeof(adj_t));
    return w->adj ? GV_FW_OK : GV_FW_NOMEM;
}

static void finish(walk_t *w) {
    if (w->adj)
        for (int64_t v = 0; v < w->V; v++) free(w->adj[v].nb);
    free(w->adj);
    free(w->known.c);
    free(w->rest.c);
}

// Rank of x among the known candidates, then the rest (built only when needed), or an escape.
static int rank(walk_t *w, int64_t x, int is_c, int64_t a, int64_t b, const int64_t *near, uint8_t *out,
                int64_t *escapes, int64_t *nesc) {
    int64_t k = index_of(&w->known, x);
    if (k < 0) {
        if (is_c ? rest_c(w, a, b, near) : rest_b(w, a, near)) return GV_FW_NOMEM;
        const int64_t r = index_of(&w->rest, x);
        k = r < 0 ? GV_FW_ESCAPE : w->known.n + r;
    }
    if (k >= GV_FW_ESCAPE) {
        *out = GV_FW_ESCAPE;
        escapes[(*nesc)++] = x - a - 1;
    } else {
        *out = (uint8_t)k;
    }
    return GV_FW_OK;
}

int gv_face_walk_encode(int64_t V, const int64_t *q, int64_t F, const int64_t *a, const int64_t *near,
                        int sign, const int64_t *faces, uint8_t *ranks, int64_t *escapes, int64_t *nesc) {
    walk_t w;
    int rc = start(&w, V, q, F, a, near, sign);
    for (int64_t i = 0; i < 3 * F && rc == GV_FW_OK; i++)
        if (faces[i] < 0 || faces[i] >= V) rc = GV_FW_ARGS;
    *nesc = 0;
    for (int64_t i = 0; i < F && rc == GV_FW_OK; i++) {
        const int64_t ai = a[i], bi = faces[3 * i + 1], ci = faces[3 * i + 2], *row = near + i * GV_FW_NEAR;
        if (known_b(&w, ai)) rc = GV_FW_NOMEM;
        if (rc == GV_FW_OK) rc = rank(&w, bi, 0, ai, bi, row, &ranks[2 * i], escapes, nesc);
        if (rc == GV_FW_OK && known_c(&w, ai, bi)) rc = GV_FW_NOMEM;
        if (rc == GV_FW_OK) rc = rank(&w, ci, 1, ai, bi, row, &ranks[2 * i + 1], escapes, nesc);
        if (rc == GV_FW_OK && (add_edge(&w, ai, bi) || add_edge(&w, bi, ci) || add_edge(&w, ci, ai)))
            rc = GV_FW_NOMEM;
    }
    finish(&w);
    return rc;
}

// The vertex that the next rank names (the inverse of rank), in *x.
static int pick(walk_t *w, int is_c, int64_t a, int64_t b, const int64_t *near, const uint8_t *ranks,
                int64_t nranks, int64_t *pos, const int64_t *escapes, int64_t nesc, int64_t *e, int64_t *x) {
    if (*pos >= nranks) return GV_FW_SHORT;
    const int64_t k = ranks[(*pos)++];
    if (k == GV_FW_ESCAPE) {
        if (*e >= nesc || escapes[*e] < 0 || escapes[*e] >= w->V - a - 1) return GV_FW_BADESC;
        *x = a + 1 + escapes[(*e)++];
    } else if (k < w->known.n) {
        *x = w->known.c[k].v;
    } else {
        if (is_c ? rest_c(w, a, b, near) : rest_b(w, a, near)) return GV_FW_NOMEM;
        if (k - w->known.n >= w->rest.n) return GV_FW_BADRANK;
        *x = w->rest.c[k - w->known.n].v;
    }
    return GV_FW_OK;
}

int gv_face_walk_decode(int64_t V, const int64_t *q, int64_t F, const int64_t *a, const int64_t *near,
                        int sign, const uint8_t *ranks, int64_t nranks, const int64_t *escapes, int64_t nesc,
                        int64_t *faces) {
    walk_t w;
    int rc = start(&w, V, q, F, a, near, sign);
    int64_t pos = 0, e = 0;
    for (int64_t i = 0; i < F && rc == GV_FW_OK; i++) {
        const int64_t ai = a[i], *row = near + i * GV_FW_NEAR;
        int64_t bi = -1, ci = -1;
        if (known_b(&w, ai)) rc = GV_FW_NOMEM;
        if (rc == GV_FW_OK) rc = pick(&w, 0, ai, -1, row, ranks, nranks, &pos, escapes, nesc, &e, &bi);
        if (rc == GV_FW_OK && known_c(&w, ai, bi)) rc = GV_FW_NOMEM;
        if (rc == GV_FW_OK) rc = pick(&w, 1, ai, bi, row, ranks, nranks, &pos, escapes, nesc, &e, &ci);
        if (rc == GV_FW_OK && (ci == bi || ci <= ai || bi <= ai)) rc = GV_FW_CORNERS;
        if (rc == GV_FW_OK && (add_edge(&w, ai, bi) || add_edge(&w, bi, ci) || add_edge(&w, ci, ai)))
            rc = GV_FW_NOMEM;
        if (rc == GV_FW_OK) faces[3 * i] = ai, faces[3 * i + 1] = bi, faces[3 * i + 2] = ci;
    }
    finish(&w);
    return rc;
}
