/* The algorithms of geometry.h. */
#include "geometry.h"

#include <assert.h>
#include <math.h>
#include <stdlib.h>

static double dot3(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static double seg_sqdist(const double *p, const double *a, const double *b) {
    double ab[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, ap[3] = {p[0] - a[0], p[1] - a[1], p[2] - a[2]};
    double len = dot3(ab, ab), t = len > 1e-300 ? dot3(ap, ab) / len : 0.0;
    t = t < 0 ? 0 : (t > 1 ? 1 : t);
    double d[3] = {ap[0] - t * ab[0], ap[1] - t * ab[1], ap[2] - t * ab[2]};
    return dot3(d, d);
}

/* |r - t d|^2: the squared distance from a point to the point t along an edge, both taken from one corner. */
static double off_sqdist(const double *r, double t, const double *d) {
    double q[3] = {r[0] - t * d[0], r[1] - t * d[1], r[2] - t * d[2]};
    return dot3(q, q);
}

/* Ericson, Real-Time Collision Detection, 5.1.5; degenerate triangles fall back to edges. */
static double tri_sqdist(const double *p, const double *t) {
    const double *a = t, *b = t + 3, *c = t + 6;
    double ab[3], ac[3], ap[3], bp[3], cp[3], q[3];
    for (int i = 0; i < 3; i++) {
        ab[i] = b[i] - a[i];
        ac[i] = c[i] - a[i];
        ap[i] = p[i] - a[i];
        bp[i] = p[i] - b[i];
        cp[i] = p[i] - c[i];
    }
    double n[3] = {ab[1] * ac[2] - ab[2] * ac[1], ab[2] * ac[0] - ab[0] * ac[2],
                   ab[0] * ac[1] - ab[1] * ac[0]};
    if (dot3(n, n) <= 1e-24 * dot3(ab, ab) * dot3(ac, ac) || dot3(n, n) == 0.0) {
        double d = seg_sqdist(p, a, b), e = seg_sqdist(p, b, c), f = seg_sqdist(p, c, a);
        return d < e ? (d < f ? d : f) : (e < f ? e : f);
    }
    double d1 = dot3(ab, ap), d2 = dot3(ac, ap);
    if (d1 <= 0 && d2 <= 0) return dot3(ap, ap);
    double d3 = dot3(ab, bp), d4 = dot3(ac, bp);
    if (d3 >= 0 && d4 <= d3) return dot3(bp, bp);
    double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) return off_sqdist(ap, d1 / (d1 - d3), ab);
    double d5 = dot3(ab, cp), d6 = dot3(ac, cp);
    if (d6 >= 0 && d5 <= d6) return dot3(cp, cp);
    double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) return off_sqdist(ap, d2 / (d2 - d6), ac);
    double va = d3 * d6 - d5 * d4;
    double bc[3] = {c[0] - b[0], c[1] - b[1], c[2] - b[2]};
    if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0)
        return off_sqdist(bp, (d4 - d3) / ((d4 - d3) + (d5 - d6)), bc);
    double s = 1.0 / (va + vb + vc), v = vb * s, w = vc * s;
    for (int i = 0; i < 3; i++) q[i] = ap[i] - v * ab[i] - w * ac[i];
    return dot3(q, q);
}

int gv_triangle_sqdist(const double *p, int64_t n, const double *t, int64_t F, const int64_t *cand, int64_t k,
                       double *out) {
    if (n < 0 || F < 0 || k < 1) return GV_GEO_ARGS;
    for (int64_t i = 0; i < n; i++) {
        double best = INFINITY;
        for (int64_t j = 0; j < k; j++) {
            int64_t f = cand[i * k + j];
            if (f < 0 || f >= F) return GV_GEO_INDEX;
            double e = tri_sqdist(p + 3 * i, t + 9 * f);
            if (e < best) best = e;
        }
        out[i] = best;
    }
    return GV_GEO_OK;
}

/* Face t's corners (each checked against V) and its uv edges e = (a0, a1, b0, b1), a = uv1 - uv0, b = uv2 -
 * uv0. */
static int face_uv(const int64_t *f, int64_t t, int64_t V, const double *uv, int64_t c[3], double e[4]) {
    for (int k = 0; k < 3; k++) {
        c[k] = f[3 * t + k];
        if (c[k] < 0 || c[k] >= V) return -1;
    }
    e[0] = uv[2 * c[1]] - uv[2 * c[0]];
    e[1] = uv[2 * c[1] + 1] - uv[2 * c[0] + 1];
    e[2] = uv[2 * c[2]] - uv[2 * c[0]];
    e[3] = uv[2 * c[2] + 1] - uv[2 * c[0] + 1];
    return 0;
}

int gv_stretch_energy(const double *uv, int64_t V, const int64_t *faces, int64_t F, const double *metric,
                      double *g, double *energy) {
    if (V < 0 || F < 0) return GV_GEO_ARGS;
    const double *m = metric;
    double sum = 0.0;
    for (int64_t i = 0; i < 2 * V; i++) g[i] = 0.0;
    for (int64_t t = 0; t < F; t++) {
        int64_t c[3];
        double e[4];
        if (face_uv(faces, t, V, uv, c, e)) return GV_GEO_INDEX;
        int64_t i0 = c[0], i1 = c[1], i2 = c[2];
        double a0 = e[0], a1 = e[1], b0 = e[2], b1 = e[3];
        double det = a0 * b1 - b0 * a1;
        if (!(det > 0)) {
            *energy = INFINITY;
            return GV_GEO_OK;
        }
        const double m11 = m[4 * t], m12 = m[4 * t + 1], m22 = m[4 * t + 2], w = m[4 * t + 3];
        double num = m11 * (b0 * b0 + b1 * b1) - 2 * m12 * (a0 * b0 + a1 * b1) + m22 * (a0 * a0 + a1 * a1);
        double k1 = 0.5 * w / (det * det), k2 = w * num / (det * det * det);
        sum += k1 * num;
        double ga0 = k1 * 2 * (m22 * a0 - m12 * b0) - k2 * b1, ga1 = k1 * 2 * (m22 * a1 - m12 * b1) + k2 * b0;
        double gb0 = k1 * 2 * (m11 * b0 - m12 * a0) + k2 * a1, gb1 = k1 * 2 * (m11 * b1 - m12 * a1) - k2 * a0;
        g[2 * i1] += ga0;
        g[2 * i1 + 1] += ga1;
        g[2 * i2] += gb0;
        g[2 * i2 + 1] += gb1;
        g[2 * i0] -= ga0 + gb0;
        g[2 * i0 + 1] -= ga1 + gb1;
    }
    *energy = sum;
    return GV_GEO_OK;
}

/* A bounding-volume hierarchy over triangles: nodes split at the midpoint of their centroids'
 * longest extent (at the median where that leaves one side empty), leaves of <= LEAF triangles.
 * The tree keeps its own copy of the triangles in leaf order, so that a leaf's are adjacent. */
#define LEAF 4

typedef struct {
    double lo[3], hi[3];
    int64_t left, right; /* children, or -1; a leaf holds tri[first .. first + count - 1] */
    int64_t first, count;
} bvh_node;

struct gv_bvh {
    bvh_node *nodes;
    double *tri; /* F x 9, in leaf order */
    int64_t n, F;
};

static double box_sqdist(const bvh_node *b, const double *q) {
    double d = 0;
    for (int a = 0; a < 3; a++) {
        double e = q[a] < b->lo[a] ? b->lo[a] - q[a] : (q[a] > b->hi[a] ? q[a] - b->hi[a] : 0.0);
        d += e * e;
    }
    return d;
}

void gv_bvh_free(gv_bvh *h) {
    if (!h) return;
    free(h->nodes);
    free(h->tri);
    free(h);
}

/* A triangle's bounding box and centroid, and which triangle it is: what the build sorts. */
typedef struct {
    double lo[3], hi[3], c[3];
    int64_t f;
} tri_box;

gv_bvh *gv_bvh_build(const double *t, int64_t F, int *err) {
    *err = GV_GEO_ARGS;
    if (F < 1 || F > INT64_MAX / 16) return NULL;
    for (int64_t i = 0; i < 9 * F; i++)
        if (!isfinite(t[i])) return NULL;
    *err = GV_GEO_NOMEM;
    gv_bvh *h = calloc(1, sizeof(gv_bvh));
    if (!h) return NULL;
    h->F = F;
    h->nodes = malloc((size_t)(2 * F) * sizeof(bvh_node));
    h->tri = malloc((size_t)(9 * F) * sizeof(double));
    int64_t *stack = malloc((size_t)(2 * F + 1) * sizeof(int64_t));
    tri_box *box = malloc((size_t)F * sizeof(tri_box));
    if (!h->nodes || !h->tri || !stack || !box) {
        free(stack);
        free(box);
        gv_bvh_free(h);
        return NULL;
    }
    for (int64_t f = 0; f < F; f++) {
        const double *v = t + 9 * f;
        tri_box *b = &box[f];
        b->f = f;
        for (int a = 0; a < 3; a++) {
            double x = v[a], y = v[3 + a], z = v[6 + a];
            double lo = x < y ? x : y, hi = x < y ? y : x;
            b->lo[a] = lo < z ? lo : z;
            b->hi[a] = hi > z ? hi : z;
            b->c[a] = (x + y + z) / 3.0;
        }
    }
    int64_t top = 0;
    h->n = 1;
    h->nodes[0] = (bvh_node){{0}, {0}, -1, -1, 0, F};
    stack[top++] = 0;
    while (top) {
        bvh_node *nd = &h->nodes[stack[--top]];
        double clo[3] = {INFINITY, INFINITY, INFINITY}, chi[3] = {-INFINITY, -INFINITY, -INFINITY};
        for (int a = 0; a < 3; a++) nd->lo[a] = INFINITY, nd->hi[a] = -INFINITY;
        for (int64_t k = nd->first; k < nd->first + nd->count; k++) {
            const tri_box *b = &box[k];
            for (int a = 0; a < 3; a++) {
                if (b->lo[a] < nd->lo[a]) nd->lo[a] = b->lo[a];
                if (b->hi[a] > nd->hi[a]) nd->hi[a] = b->hi[a];
                if (b->c[a] < clo[a]) clo[a] = b->c[a];
                if (b->c[a] > chi[a]) chi[a] = b->c[a];
            }
        }
        if (nd->count <= LEAF) continue;
        int axis = 0;
        for (int a = 1; a < 3; a++)
            if (chi[a] - clo[a] > chi[axis] - clo[axis]) axis = a;
        double mid = 0.5 * (clo[axis] + chi[axis]);
        int64_t i = nd->first, j = nd->first + nd->count - 1;
        while (i <= j) { /* partition by the midpoint */
            if (box[i].c[axis] < mid)
                i++;
            else {
                tri_box tmp = box[i];
                box[i] = box[j];
                box[j--] = tmp;
            }
        }
        int64_t nleft = i - nd->first;
        if (nleft == 0 || nleft == nd->count) nleft = nd->count / 2; /* all centroids equal: split anyhow */
        assert(h->n + 2 <= 2 * F); /* a binary tree of F >= 1 leaves' worth has < 2F nodes */
        int64_t l = h->n++, r = h->n++;
        h->nodes[l] = (bvh_node){{0}, {0}, -1, -1, nd->first, nleft};
        h->nodes[r] = (bvh_node){{0}, {0}, -1, -1, nd->first + nleft, nd->count - nleft};
        nd->left = l;
        nd->right = r;
        assert(top + 2 <= 2 * F + 1);
        stack[top++] = l;
        stack[top++] = r;
    }
    for (int64_t k = 0; k < F; k++)
        for (int c = 0; c < 9; c++) h->tri[9 * k + c] = t[9 * box[k].f + c];
    free(stack);
    free(box);
    *err = GV_GEO_OK;
    return h;
}

/* Squared distance from q to the closest triangle, pruning with an upper bound `best`. */
static double bvh_query(const gv_bvh *h, const double *q, double best, int64_t *stack) {
    int64_t top = 0;
    stack[top++] = 0;
    while (top) {
        const bvh_node *nd = &h->nodes[stack[--top]];
        if (box_sqdist(nd, q) >= best) continue;
        if (nd->left < 0) {
            for (int64_t k = nd->first; k < nd->first + nd->count; k++) {
                double e = tri_sqdist(q, h->tri + 9 * k);
                if (e < best) best = e;
            }
            continue;
        }
        double dl = box_sqdist(&h->nodes[nd->left], q), dr = box_sqdist(&h->nodes[nd->right], q);
        if (dl < dr) { /* the nearer child on top of the stack */
            stack[top++] = nd->right;
            stack[top++] = nd->left;
        } else {
            stack[top++] = nd->left;
            stack[top++] = nd->right;
        }
    }
    return best;
}

int gv_bvh_sqdist(const gv_bvh *h, const double *p, int64_t n, double *d) {
    if (n < 0) return GV_GEO_ARGS;
    int64_t *stack = malloc((size_t)(2 * h->F + 2) * sizeof(int64_t)); /* this query's: trees are shared */
    if (!stack) return GV_GEO_NOMEM;
    for (int64_t i = 0; i < n; i++) {
        /* the previous point's answer bounds this one's: |q - closest(q_prev)| <= sqrt(prev) + |q - q_prev|
         */
        double best = INFINITY;
        if (i > 0 && isfinite(d[i - 1])) {
            double dx = p[3 * i] - p[3 * i - 3], dy = p[3 * i + 1] - p[3 * i - 2],
                   dz = p[3 * i + 2] - p[3 * i - 1];
            double b = sqrt(d[i - 1]) + sqrt(dx * dx + dy * dy + dz * dz);
            best = b * b * (1 + 1e-12) + 1e-300;
        }
        d[i] = bvh_query(h, p + 3 * i, best, stack);
    }
    free(stack);
    return GV_GEO_OK;
}

/* The least positive root of c0 + c1 t + c2 t^2 (inf if none). */
static double first_root(double c0, double c1, double c2) {
    double best = INFINITY;
    if (fabs(c2) < 1e-30) {
        if (c1 != 0.0 && -c0 / c1 > 0) best = -c0 / c1;
        return best;
    }
    double disc = c1 * c1 - 4 * c2 * c0;
    if (disc < 0) return best;
    double sq = sqrt(disc), r1 = (-c1 - sq) / (2 * c2), r2 = (-c1 + sq) / (2 * c2);
    if (r1 > 0 && r1 < best) best = r1;
    if (r2 > 0 && r2 < best) best = r2;
    return best;
}

int gv_max_step(const double *uv, const double *st, int64_t V, const int64_t *f, int64_t F, double *out) {
    if (V < 0 || F < 0) return GV_GEO_ARGS;
    double best = INFINITY;
    for (int64_t t = 0; t < F; t++) {
        int64_t c[3];
        double e[4], d[4];
        if (face_uv(f, t, V, uv, c, e)) return GV_GEO_INDEX;
        face_uv(f, t, V, st, c, d); /* the step's edges: the same corners, already checked */
        double a0 = e[0], a1 = e[1], b0 = e[2], b1 = e[3], da0 = d[0], da1 = d[1], db0 = d[2], db1 = d[3];
        double r =
            first_root(a0 * b1 - b0 * a1, a0 * db1 + da0 * b1 - b0 * da1 - db0 * a1, da0 * db1 - db0 * da1);
        if (r < best) best = r;
    }
    *out = best;
    return GV_GEO_OK;
}
