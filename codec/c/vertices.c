// Geometry at the source vertices: see vertices.h. Each function follows its numpy twin's
// arithmetic step by step (the comments name the numpy lines), one rounding per operation.
#include "vertices.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

int gv_sample(const float *planes, int T, int64_t HW, const int64_t *index, const float *weight, int64_t V,
              float *out) {
    for (int64_t k = 0; k < 4 * V; k++)
        if (index[k] < 0 || index[k] >= HW) return GV_VERTICES_RANGE;
    for (int t = 0; t < T; t++)
        for (int64_t v = 0; v < V; v++) { // a vertex's corners read once for its three planes
            const int64_t at[4] = {index[v], index[V + v], index[2 * V + v], index[3 * V + v]};
            const float w[4] = {weight[v], weight[V + v], weight[2 * V + v], weight[3 * V + v]};
            for (int c = 0; c < 3; c++) {
                const float *image = planes + ((int64_t)c * T + t) * HW;
                float acc = image[at[0]] * w[0]; // acc = take(corner 0) * weight[0]
                for (int k = 1; k < 4; k++) {
                    const float tap = image[at[k]] * w[k];
                    acc += tap; // acc += tap, corner by corner
                }
                out[((int64_t)t * V + v) * 3 + c] = acc;
            }
        }
    return GV_VERTICES_OK;
}

// refine._unit: v / |v|, with |v| = sqrt((v0 v0 + v1 v1) + v2 v2), or 0 where |v| is not > 0.
static void unit(float *v) {
    const float length = sqrtf(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    for (int i = 0; i < 3; i++) v[i] = length > 0 ? v[i] / length : 0.0f;
}

// refine._cross: out = u x v, each component a difference of two rounded products.
static void cross(const float *u, const float *v, float *out) {
    out[0] = u[1] * v[2] - u[2] * v[1];
    out[1] = u[2] * v[0] - u[0] * v[2];
    out[2] = u[0] * v[1] - u[1] * v[0];
}

// refine._normals of one frame p (V, 3) into n (V, 3): each face's cross product (b - a) x
// (c - a) added to its corners' sums in face order, the order of the incidence matrix's
// rows (a face that names a vertex twice has the zero vector, whichever way it is added).
static void normals(const float *p, int64_t V, const int64_t *faces, int64_t F, float *n) {
    memset(n, 0, (size_t)V * 3 * sizeof(float));
    for (int64_t f = 0; f < F; f++) {
        const int64_t *corner = faces + 3 * f;
        const float *a = p + 3 * corner[0], *b = p + 3 * corner[1], *c = p + 3 * corner[2];
        const float u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
        const float v[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
        float fn[3];
        cross(u, v, fn);
        for (int k = 0; k < 3; k++)
            for (int i = 0; i < 3; i++) n[3 * corner[k] + i] += fn[i];
    }
    for (int64_t x = 0; x < V; x++) unit(n + 3 * x);
}

static int nonzero(const float *v) { return v[0] != 0 || v[1] != 0 || v[2] != 0; }

int gv_local_frames(const float *positions, int T, int64_t V, const int64_t *faces, int64_t F, int first,
                    int count, float *out) {
    if (first < 0 || count < 0 || first > T - count) return GV_VERTICES_RANGE;
    for (int64_t k = 0; k < 3 * F; k++)
        if (faces[k] < 0 || faces[k] >= V) return GV_VERTICES_RANGE;
    if (count < 1 || V < 1) return GV_VERTICES_OK;
    float *n = malloc((size_t)V * 3 * sizeof(float)), *a = malloc((size_t)V * 3 * sizeof(float));
    if (n == NULL || a == NULL) {
        free(n);
        free(a);
        return GV_VERTICES_NOMEM;
    }
    // a = mid x (the axis least along mid), mid the middle frame's normal; np.argmin: the first
    // of equal magnitudes, or the first NaN
    normals(positions + (int64_t)(T / 2) * V * 3, V, faces, F, n);
    for (int64_t x = 0; x < V; x++) {
        const float *mid = n + 3 * x;
        int axis = 0;
        float least = fabsf(mid[0]);
        for (int i = 1; i < 3 && !isnan(least); i++)
            if (isnan(mid[i]) || fabsf(mid[i]) < least) axis = i, least = fabsf(mid[i]);
        const float e[3] = {axis == 0, axis == 1, axis == 2};
        cross(mid, e, a + 3 * x);
    }
    for (int t = first; t < first + count; t++) {
        normals(positions + (int64_t)t * V * 3, V, faces, F, n);
        for (int64_t x = 0; x < V; x++) {
            const float *nv = n + 3 * x, *av = a + 3 * x;
            const float d = nv[0] * av[0] + nv[1] * av[1] + nv[2] * av[2];
            float t1[3] = {av[0] - d * nv[0], av[1] - d * nv[1], av[2] - d * nv[2]};
            unit(t1);
            float b[3];
            cross(nv, t1, b);
            float *m =
                out + ((int64_t)(t - first) * V + x) * 9; // row i, column k: (normal, tangent, bitangent)
            const int keep = nonzero(t1) && nonzero(nv);
            for (int i = 0; i < 3; i++) {
                m[3 * i + 0] = keep ? nv[i] : (i == 0);
                m[3 * i + 1] = keep ? t1[i] : (i == 1);
                m[3 * i + 2] = keep ? b[i] : (i == 2);
            }
        }
    }
    free(n);
    free(a);
    return GV_VERTICES_OK;
}

void gv_to_xyz(const float *frames, int T, int64_t V, const double *c, float *out) {
    const int64_t TV = (int64_t)T * V;
    for (int64_t x = 0; x < TV; x++) { // x = t * V + v
        const float *m = frames + 9 * x;
        for (int i = 0; i < 3; i++) {
            double r = m[3 * i] * c[x];
            r += m[3 * i + 1] * c[TV + x];
            r += m[3 * i + 2] * c[2 * TV + x];
            out[3 * x + i] = (float)r;
        }
    }
}
