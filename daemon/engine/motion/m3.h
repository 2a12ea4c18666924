/* Hot-loop 3x3 helpers for the motion module, inlined (rotation.c's are out of line in
 * another file): the same operations in the same order as rotation.c's, so the same bits. */
#ifndef KX_M3_H
#define KX_M3_H

#include <math.h>
#include <string.h>

#include "motion/motion.h"

/* written out: -O2 neither unrolls nor vectorises a 9-step loop */
static inline void m3_from_f32(const float *in, double *out) {
  out[0] = in[0], out[1] = in[1], out[2] = in[2];
  out[3] = in[3], out[4] = in[4], out[5] = in[5];
  out[6] = in[6], out[7] = in[7], out[8] = in[8];
}

static inline void m3_to_f32(const double *in, float *out) {
  out[0] = (float)in[0], out[1] = (float)in[1], out[2] = (float)in[2];
  out[3] = (float)in[3], out[4] = (float)in[4], out[5] = (float)in[5];
  out[6] = (float)in[6], out[7] = (float)in[7], out[8] = (float)in[8];
}

static inline void m3_mul(const double *a, const double *b, double *out) { /* a b */
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++)
      out[i * 3 + j] =
          a[i * 3 + 0] * b[0 * 3 + j] + a[i * 3 + 1] * b[1 * 3 + j] + a[i * 3 + 2] * b[2 * 3 + j];
}

static inline void m3_mul_tn(const double *a, const double *b, double *out) { /* aᵀ b */
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++)
      out[i * 3 + j] =
          a[0 * 3 + i] * b[0 * 3 + j] + a[1 * 3 + i] * b[1 * 3 + j] + a[2 * 3 + i] * b[2 * 3 + j];
}

/* The check on kx_mat3_rotation_error's figures, eo > tol || ed > tol, without the loop: RᵀR is
 * symmetric bit for bit (the products commute), so six entries do, and eo is NaN (which
 * fails no comparison) as soon as one entry is. The same sums in the same order. */
static inline int m3_not_rotation(const double *m) {
  const double tol = KX_ROTATION_TOLERANCE;
  const double e00 = fabs(m[0] * m[0] + m[3] * m[3] + m[6] * m[6] - 1.0);
  const double e11 = fabs(m[1] * m[1] + m[4] * m[4] + m[7] * m[7] - 1.0);
  const double e22 = fabs(m[2] * m[2] + m[5] * m[5] + m[8] * m[8] - 1.0);
  const double e01 = fabs(m[0] * m[1] + m[3] * m[4] + m[6] * m[7] - 0.0);
  const double e02 = fabs(m[0] * m[2] + m[3] * m[5] + m[6] * m[8] - 0.0);
  const double e12 = fabs(m[1] * m[2] + m[4] * m[5] + m[7] * m[8] - 0.0);
  const double ed = fabs(m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6]) +
                         m[2] * (m[3] * m[7] - m[4] * m[6]) - 1.0);
  const int big = (e00 > tol) | (e11 > tol) | (e22 > tol) | (e01 > tol) | (e02 > tol) | (e12 > tol);
  const int nan = isnan(e00) | isnan(e11) | isnan(e22) | isnan(e01) | isnan(e02) | isnan(e12);
  return (big & !nan) | (ed > tol);
}

/* L[j] = G[parent]ᵀ G[j] (the root's L is its G) of one frame's float32 globals g, into out. */
static inline void m3_local_of(const int *parents, const float *g, int j, float *out) {
  double gj[9], gp[9], lj[9];
  m3_from_f32(g + (size_t)j * 9, gj);
  int p = parents[j];
  if (p < 0) {
    memcpy(lj, gj, sizeof lj);
  } else {
    m3_from_f32(g + (size_t)p * 9, gp);
    m3_mul_tn(gp, gj, lj);
  }
  m3_to_f32(lj, out);
}

#endif
