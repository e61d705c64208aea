/* The inner loops of mesh processing that numpy runs too slowly, in plain C (no Python: the
 * binding is _geometry.c, the fuzzing harness tests/fuzz/fuzz_geometry.c); each has a numpy
 * twin. Arrays are C order; every index read from an array is checked before it indexes.
 */
#ifndef GV_GEOMETRY_H
#define GV_GEOMETRY_H

#include <stddef.h>
#include <stdint.h>

enum {
    GV_GEO_OK = 0,
    GV_GEO_INDEX = -1, /* an index read from the input is out of range */
    GV_GEO_NOMEM = -2, /* an allocation failed */
    GV_GEO_ARGS = -3,  /* a count is out of range, or a coordinate NaN or infinite where it must not be */
};

/* For point i of p (n x 3), the least squared distance to the k triangles cand[i*k .. i*k+k-1]
 * of t (F x 3 x 3) into out[i]. Twin: metrics.point_triangle_sqdist. */
int gv_triangle_sqdist(const double *p, int64_t n, const double *t, int64_t F, const int64_t *cand, int64_t k,
                       double *out);

/* The L2 stretch energy sum_T A_T N_T / (2 det_T^2) of uv (V x 2) over faces (F x 3) with
 * metric (F x 4: m11, m12, m22, area) into *energy, its gradient into grad (V x 2); *energy
 * is +inf when a face has det <= 0 (grad is then partial). Twin: parametrize.stretch_energy. */
int gv_stretch_energy(const double *uv, int64_t V, const int64_t *faces, int64_t F, const double *metric,
                      double *grad, double *energy);

/* A bounding-volume hierarchy over the F >= 1 finite triangles t (F x 3 x 3), holding its own
 * copy of them; NULL with *err set when t is not that or memory runs out. Free with gv_bvh_free.
 * A tree is read-only once built: threads may query one tree at once. */
typedef struct gv_bvh gv_bvh;
gv_bvh *gv_bvh_build(const double *t, int64_t F, int *err);
void gv_bvh_free(gv_bvh *h);

/* For each point of p (n x 3), the squared distance to the closest triangle of h into out,
 * exact; points in spatial order prune most (each starts from the bound its predecessor's
 * answer gives). Twin: metrics.MeshDistance.sqdist_reference. */
int gv_bvh_sqdist(const gv_bvh *h, const double *p, int64_t n, double *out);

/* The least t > 0 at which a face of uv + t * step (both V x 2) has det = 0, into *t (inf if
 * none). Twin: parametrize.max_step. */
int gv_max_step(const double *uv, const double *step, int64_t V, const int64_t *faces, int64_t F, double *t);

#endif /* GV_GEOMETRY_H */
