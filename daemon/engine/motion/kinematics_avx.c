/* The motion's AVX loops (kinematics.c and build.c dispatch), built with -mavx. Globals: one
 * 3x3 row per register (lane 3 unused). Row i of G[parent]·L[j] is
 * (g_i0·L_0 + g_i1·L_1) + g_i2·L_2, the scalar code's sums in the scalar code's order, and
 * AVX has no fused multiply-add, so every entry is the same double, rounded to the same
 * float. */
#include <math.h>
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
/* kx_motion_fk's loop: p[j] = p[parent] + G[parent]·off[j] on the float32 G. The rows of
 * G[parent] are read as doubles and turned into columns, so the vector of the three sums is
 * col0·o0 + col1·o1 + col2·o2, each lane the scalar row's ((g0·o0 + g1·o1) + g2·o2): the same
 * doubles, the same floats. */
void kx_motion_fk_avx(const kx_skeleton *s, int T, const float *global, const float *root,
                      const double (*off)[3], float *posed);

void kx_motion_fk_avx(const kx_skeleton *s, int T, const float *global, const float *root,
                      const double (*off)[3], float *posed) {
  const int J = s->num_joints;
  double p[KX_MOTION_MAX_JOINTS][4];
  const __m256d zero = _mm256_setzero_pd();
  for (int t = 0; t < T; t++) {
    const float *g = global + (size_t)t * J * 9;
    float *o = posed + (size_t)t * J * 3;
    for (int j = 0; j < J; j++) {
      const int par = s->parents[j];
      __m256d pj;
      if (par < 0) {
        const double *n = s->neutral_joints[j];
        pj = root ? _mm256_set_pd(0.0, root[(size_t)t * 3 + 2], root[(size_t)t * 3 + 1],
                                  root[(size_t)t * 3])
                  : _mm256_set_pd(0.0, n[2], n[1], n[0]);
      } else {
        const float *gp = g + (size_t)par * 9;
        const __m256d r0 = row_of(gp, 0), r1 = row_of(gp, 1), r2 = row_of(gp, 2);
        const __m256d lo01 = _mm256_unpacklo_pd(r0, r1), hi01 = _mm256_unpackhi_pd(r0, r1);
        const __m256d lo2 = _mm256_unpacklo_pd(r2, zero), hi2 = _mm256_unpackhi_pd(r2, zero);
        const __m256d c0 = _mm256_permute2f128_pd(lo01, lo2, 0x20);
        const __m256d c1 = _mm256_permute2f128_pd(hi01, hi2, 0x20);
        const __m256d c2 = _mm256_permute2f128_pd(lo01, lo2, 0x31);
        const __m256d sum =
            _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(c0, _mm256_set1_pd(off[j][0])),
                                        _mm256_mul_pd(c1, _mm256_set1_pd(off[j][1]))),
                          _mm256_mul_pd(c2, _mm256_set1_pd(off[j][2])));
        pj = _mm256_add_pd(_mm256_loadu_pd(p[par]), sum);
      }
      _mm256_storeu_pd(p[j], pj);
      const __m128 f = _mm256_cvtpd_ps(pj);
      _mm_storel_pi((__m64 *)(void *)(o + (size_t)j * 3), f);
      _mm_store_ss(o + (size_t)j * 3 + 2, _mm_movehl_ps(f, f));
    }
  }
}
/* m3_not_rotation over n float32 3x3s (9 floats each, maybe unaligned): the index of the first
 * that is not a rotation or holds a value that is not finite (its sums are then inf or NaN),
 * n when all are finite rotations. The rows as doubles: RᵀR's diagonal is
 * (r0·r0 + r1·r1) + r2·r2 lane by lane, its off-diagonal (0,1), (1,2), (2,0) the same sums
 * of each row times itself turned by one lane, and the determinant r0 · (r1' r2'' − r1'' r2')
 * with the turned rows giving the cofactors; each lane the scalar check's products and sums
 * in its order (products commute, x − y = −(y − x)), so the same verdict. */
size_t kx_rotations_first_bad_avx(const void *m, size_t n);

/* Row k of a 3x3 as floats (lane 3 junk), loads inside its 9 floats, as row_of. */
static inline __m128 row_f(const float *m, int k) {
  if (k < 2)
    return _mm_loadu_ps(m + 3 * k);
  __m128 v = _mm_loadu_ps(m + 5);
  return _mm_shuffle_ps(v, v, _MM_SHUFFLE(3, 3, 2, 1));
}

/* The row as doubles, and turned by one lane (1, 2, 0) and by two (2, 0, 1). */
static inline void row_turns(const float *m, int k, __m256d *r, __m256d *t1, __m256d *t2) {
  const __m128 f = row_f(m, k);
  *r = _mm256_cvtps_pd(f);
  *t1 = _mm256_cvtps_pd(_mm_shuffle_ps(f, f, _MM_SHUFFLE(3, 0, 2, 1)));
  *t2 = _mm256_cvtps_pd(_mm_shuffle_ps(f, f, _MM_SHUFFLE(3, 1, 0, 2)));
}

size_t kx_rotations_first_bad_avx(const void *m, size_t n) {
  const __m256d one = _mm256_set1_pd(1.0), tol = _mm256_set1_pd(KX_ROTATION_TOLERANCE);
  const __m256d sign = _mm256_set1_pd(-0.0);
  for (size_t i = 0; i < n; i++) {
    const float *a = (const float *)m + 9 * i; /* unaligned: read with loadu only */
    __m256d r0, r1, r2, r0a, r1a, r2a, r0b, r1b, r2b;
    row_turns(a, 0, &r0, &r0a, &r0b);
    row_turns(a, 1, &r1, &r1a, &r1b);
    row_turns(a, 2, &r2, &r2a, &r2b);
    (void)r0b;
    const __m256d diag =
        _mm256_sub_pd(_mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(r0, r0), _mm256_mul_pd(r1, r1)),
                                    _mm256_mul_pd(r2, r2)),
                      one);
    const __m256d off = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(r0, r0a), _mm256_mul_pd(r1, r1a)),
                                      _mm256_mul_pd(r2, r2a));
    const __m256d cof = _mm256_sub_pd(_mm256_mul_pd(r1a, r2b), _mm256_mul_pd(r1b, r2a));
    double t[4];
    _mm256_storeu_pd(t, _mm256_mul_pd(r0, cof));
    const double ed = fabs(((t[0] + t[1]) + t[2]) - 1.0);
    const __m256d ad = _mm256_andnot_pd(sign, diag), ao = _mm256_andnot_pd(sign, off);
    const int big = (_mm256_movemask_pd(_mm256_cmp_pd(ad, tol, _CMP_GT_OQ)) |
                     _mm256_movemask_pd(_mm256_cmp_pd(ao, tol, _CMP_GT_OQ))) &
                    7;
    const int nan = (_mm256_movemask_pd(_mm256_cmp_pd(diag, diag, _CMP_UNORD_Q)) |
                     _mm256_movemask_pd(_mm256_cmp_pd(off, off, _CMP_UNORD_Q))) &
                    7;
    if (big || nan || !(ed <= KX_ROTATION_TOLERANCE))
      return i;
  }
  return n;
}
/* One frame of SOMA 30 -> 77 from the 30 globals g30: each joint's local G[parent]ᵀ·G in
 * double (m3_local_of) into its slot of l77, and, when kimodo is not NULL, in float32 as
 * Kimodo has it (build.c's kimodo_locals) into its slot of kimodo. Row i of either is
 * (a0i·G0 + a1i·G1) + a2i·G2 over the rows Gk of G and the column a·i of G[parent], the
 * scalar sums in their order; each row stored as three floats. */
void kx_locals30_avx(const int *parents, int n, const int *slot, const float *g30, float *kimodo,
                     float *l77);

static inline void store_rows_f(float *out, const __m128 r[3]) {
  _mm_storeu_ps(out, r[0]); /* spills into row 1, written next */
  _mm_storeu_ps(out + 3, r[1]);
  _mm_storel_pi((__m64 *)(void *)(out + 6), r[2]);
  _mm_store_ss(out + 8, _mm_movehl_ps(r[2], r[2]));
}

void kx_locals30_avx(const int *parents, int n, const int *slot, const float *g30, float *kimodo,
                     float *l77) {
  for (int j = 0; j < n; j++) {
    const float *g = g30 + (size_t)j * 9;
    float *ol = l77 + (size_t)slot[j] * 9, *ok = kimodo ? kimodo + (size_t)slot[j] * 9 : NULL;
    if (parents[j] < 0) { /* the root's local is its global, in either precision */
      memcpy(ol, g, 9 * sizeof(float));
      if (ok)
        memcpy(ok, g, 9 * sizeof(float));
      continue;
    }
    const float *a = g30 + (size_t)parents[j] * 9;
    if (ok) {
      const __m128 g0 = row_f(g, 0), g1 = row_f(g, 1), g2 = row_f(g, 2);
      __m128 r[3];
      for (int k = 0; k < 3; k++)
        r[k] = _mm_add_ps(
            _mm_add_ps(_mm_mul_ps(_mm_set1_ps(a[k]), g0), _mm_mul_ps(_mm_set1_ps(a[3 + k]), g1)),
            _mm_mul_ps(_mm_set1_ps(a[6 + k]), g2));
      store_rows_f(ok, r);
    }
    const __m256d d0 = row_of(g, 0), d1 = row_of(g, 1), d2 = row_of(g, 2);
    __m256d r[3];
    for (int k = 0; k < 3; k++)
      r[k] = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(_mm256_set1_pd(a[k]), d0),
                                         _mm256_mul_pd(_mm256_set1_pd(a[3 + k]), d1)),
                           _mm256_mul_pd(_mm256_set1_pd(a[6 + k]), d2));
    store_rows(ol, r);
  }
}
#endif
