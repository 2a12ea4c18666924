/* kx_motion_global_from_local's AVX loop (kinematics.c dispatches), built with -mavx: one
 * 3x3 row per register (lane 3 unused). Row i of G[parent]·L[j] is
 * (g_i0·L_0 + g_i1·L_1) + g_i2·L_2, the scalar code's sums in the scalar code's order, and
 * AVX has no fused multiply-add, so every entry is the same double, rounded to the same
 * float. */
#include <stddef.h>
#include <string.h>

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>

#include "motion/motion.h"

void kx_global_from_local_avx(const kx_skeleton *s, int T, const float *local, float *global);

/* Row k of a 3x3 as doubles, with loads that stay inside its 9 floats (lane 3 is junk). */
static inline __m256d row_of(const float *m, int k) {
  if (k < 2)
    return _mm256_cvtps_pd(_mm_loadu_ps(m + 3 * k));
  __m128 v = _mm_loadu_ps(m + 5); /* m5 m6 m7 m8 */
  return _mm256_cvtps_pd(_mm_shuffle_ps(v, v, _MM_SHUFFLE(3, 3, 2, 1)));
}

/* The three rows of out as float32: rows 0 and 1 spill one float into the next row, which
 * the next store writes over. */
static inline void store_rows(float *out, const __m256d r[3]) {
  _mm_storeu_ps(out, _mm256_cvtpd_ps(r[0]));
  _mm_storeu_ps(out + 3, _mm256_cvtpd_ps(r[1]));
  __m128 v = _mm256_cvtpd_ps(r[2]);
  _mm_storel_pi((__m64 *)(void *)(out + 6), v);
  _mm_store_ss(out + 8, _mm_movehl_ps(v, v));
}

/* Row i of G[j] kept as three doubles, stored in pieces the broadcasts read back whole. */
static inline void keep_row(double *g, __m256d r) {
  _mm_storeu_pd(g, _mm256_castpd256_pd128(r));
  _mm_store_sd(g + 2, _mm256_extractf128_pd(r, 1));
}

void kx_global_from_local_avx(const kx_skeleton *s, int T, const float *local, float *global) {
  const int J = s->num_joints;
  double g[KX_MOTION_MAX_JOINTS][3][4]; /* G of this frame, 4 doubles a row */
  for (int t = 0; t < T; t++) {
    const float *l = local + (size_t)t * J * 9;
    float *o = global + (size_t)t * J * 9;
    for (int j = 0; j < J; j++) {
      const float *lj = l + (size_t)j * 9;
      __m256d l0 = row_of(lj, 0), l1 = row_of(lj, 1), l2 = row_of(lj, 2), r[3];
      int p = s->parents[j];
      if (p < 0) {
        r[0] = l0, r[1] = l1, r[2] = l2;
      } else {
        for (int i = 0; i < 3; i++)
          r[i] = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(_mm256_broadcast_sd(&g[p][i][0]), l0),
                                             _mm256_mul_pd(_mm256_broadcast_sd(&g[p][i][1]), l1)),
                               _mm256_mul_pd(_mm256_broadcast_sd(&g[p][i][2]), l2));
      }
      for (int i = 0; i < 3; i++) keep_row(g[j][i], r[i]);
      store_rows(o + (size_t)j * 9, r);
    }
  }
}
#endif
