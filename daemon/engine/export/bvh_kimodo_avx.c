/* kx_bvh_kimodo_locals_block's AVX build (bvh_lanes.h with -mavx); called only where the
 * CPU has AVX (bvh_kimodo.c). */
#include "export/bvh_lanes.h"


/* kx_bvh_kimodo_euler for 8 rotations at once, one per lane: quat_f's four candidates all
 * computed and the largest chosen by masks (first of equals, as argmax), glm's mat3_cast,
 * then atan2 on the entries as doubles, rounded to float32, 4 lanes a call (atan2v_avx.h:
 * SLEEF's 1.0-ULP angle's float32). Every operation is the
 * scalar code's on each lane (IEEE, no FMA; a + b == b + a exactly), so the same floats. */
#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>

#include "motion/atan2v_avx.h"

void kx_bvh_kimodo_euler8_avx(const float *lp, int n, float *zyx);

static inline __m256 sel(__m256 mask, __m256 a, __m256 b) { return _mm256_blendv_ps(b, a, mask); }

/* The three angles (radians, rounded to float32) of 4 lanes, from the entries as floats. */
static inline void angles4(__m128 r00, __m128 r10, __m128 r20, __m128 r21, __m128 r22,
                           __m128 out[3]) {
  const __m256d s = _mm256_cvtps_pd(r20);
  const __m256d c2 = _mm256_sub_pd(_mm256_set1_pd(1.0), _mm256_mul_pd(s, s));
  const __m256d cy = _mm256_sqrt_pd(_mm256_blendv_pd(
      _mm256_setzero_pd(), c2, _mm256_cmp_pd(c2, _mm256_setzero_pd(), _CMP_GT_OQ)));
  out[0] = kx_atan2f4_avx(_mm256_cvtps_pd(r10), _mm256_cvtps_pd(r00)); /* Z */
  out[1] = kx_atan2f4_avx(_mm256_xor_pd(s, _mm256_set1_pd(-0.0)), cy); /* Y: -s */
  out[2] = kx_atan2f4_avx(_mm256_cvtps_pd(r21), _mm256_cvtps_pd(r22)); /* X */
}

/* The three angles (Z, Y, X; degrees, float32) of the 8 rotations whose entries are m[0..8],
 * one rotation per lane, into out[c][lane]. */
static void euler_v(const __m256 *m, float out[3][8]) {
  const __m256 m00 = m[0], m01 = m[1], m02 = m[2], m10 = m[3], m11 = m[4], m12 = m[5];
  const __m256 m20 = m[6], m21 = m[7], m22 = m[8];
  const __m256 one = _mm256_set1_ps(1.0f), zero = _mm256_setzero_ps();
  const __m256 x[4] = {_mm256_add_ps(_mm256_add_ps(_mm256_add_ps(one, m00), m11), m22),
                       _mm256_sub_ps(_mm256_sub_ps(_mm256_add_ps(one, m00), m11), m22),
                       _mm256_sub_ps(_mm256_add_ps(_mm256_sub_ps(one, m00), m11), m22),
                       _mm256_add_ps(_mm256_sub_ps(_mm256_sub_ps(one, m00), m11), m22)};
  __m256 a[4];
  for (int i = 0; i < 4; i++)
    a[i] = sel(_mm256_cmp_ps(x[i], zero, _CMP_GT_OQ), _mm256_sqrt_ps(x[i]), zero);
  __m256 best = a[0], is[4];
  for (int i = 1; i < 4; i++) best = sel(_mm256_cmp_ps(a[i], best, _CMP_GT_OQ), a[i], best);
  /* the first index whose value is the largest */
  __m256 left = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
  for (int i = 0; i < 4; i++) {
    is[i] = _mm256_and_ps(left, _mm256_cmp_ps(a[i], best, _CMP_EQ_OQ));
    left = _mm256_andnot_ps(is[i], left);
  }
  const __m256 tenth = _mm256_set1_ps(0.1f);
  const __m256 d =
      _mm256_mul_ps(_mm256_set1_ps(2.0f), sel(_mm256_cmp_ps(best, tenth, _CMP_GT_OQ), best, tenth));
  const __m256 A = _mm256_sub_ps(m21, m12), B = _mm256_sub_ps(m02, m20),
               C = _mm256_sub_ps(m10, m01);
  const __m256 D = _mm256_add_ps(m10, m01), E = _mm256_add_ps(m02, m20),
               F = _mm256_add_ps(m12, m21);
  __m256 s[4];
  for (int i = 0; i < 4; i++) s[i] = _mm256_mul_ps(a[i], a[i]);
    /* the components of the four cases (quat_f's switch), chosen lane by lane */
#define KX_PICK(c0, c1, c2, c3) sel(is[0], c0, sel(is[1], c1, sel(is[2], c2, c3)))
  const __m256 w = _mm256_div_ps(KX_PICK(s[0], A, B, C), d);
  const __m256 qx = _mm256_div_ps(KX_PICK(A, s[1], D, E), d);
  const __m256 qy = _mm256_div_ps(KX_PICK(B, D, s[2], F), d);
  const __m256 qz = _mm256_div_ps(KX_PICK(C, E, F, s[3]), d);
#undef KX_PICK
  const __m256 two = _mm256_set1_ps(2.0f);
  const __m256 r00 = _mm256_sub_ps(
      one, _mm256_mul_ps(two, _mm256_add_ps(_mm256_mul_ps(qy, qy), _mm256_mul_ps(qz, qz))));
  const __m256 r10 = _mm256_mul_ps(two, _mm256_add_ps(_mm256_mul_ps(qx, qy), _mm256_mul_ps(w, qz)));
  const __m256 r20 = _mm256_mul_ps(two, _mm256_sub_ps(_mm256_mul_ps(qx, qz), _mm256_mul_ps(w, qy)));
  const __m256 r21 = _mm256_mul_ps(two, _mm256_add_ps(_mm256_mul_ps(qy, qz), _mm256_mul_ps(w, qx)));
  const __m256 r22 = _mm256_sub_ps(
      one, _mm256_mul_ps(two, _mm256_add_ps(_mm256_mul_ps(qx, qx), _mm256_mul_ps(qy, qy))));
  __m128 lo[3], hi[3];
  angles4(_mm256_castps256_ps128(r00), _mm256_castps256_ps128(r10), _mm256_castps256_ps128(r20),
          _mm256_castps256_ps128(r21), _mm256_castps256_ps128(r22), lo);
  angles4(_mm256_extractf128_ps(r00, 1), _mm256_extractf128_ps(r10, 1),
          _mm256_extractf128_ps(r20, 1), _mm256_extractf128_ps(r21, 1),
          _mm256_extractf128_ps(r22, 1), hi);
  const __m256 deg = _mm256_set1_ps(57.295779513082320876798154814105f);
  for (int c = 0; c < 3; c++) /* glm::degrees in float32 */
    _mm256_storeu_ps(out[c], _mm256_mul_ps(_mm256_set_m128(hi[c], lo[c]), deg));
}

static void euler8(const float *lp, int n, float *zyx) {
  float m[9][8];
  for (int r = 0; r < 8; r++) { /* lanes past n repeat the last rotation */
    const float *src = lp + 9 * (r < n ? r : n - 1);
    for (int e = 0; e < 9; e++) m[e][r] = src[e];
  }
  __m256 v[9];
  for (int e = 0; e < 9; e++) v[e] = _mm256_loadu_ps(m[e]);
  float out[3][8];
  euler_v(v, out);
  for (int r = 0; r < n; r++)
    for (int c = 0; c < 3; c++) zyx[3 * r + c] = out[c][r];
}

void kx_bvh_kimodo_euler8_avx(const float *lp, int n, float *zyx) {
  for (int k = 0; k < n; k += 8) euler8(lp + 9 * k, n - k < 8 ? n - k : 8, zyx + 3 * k);
}

/* The block's chain, then every joint's angles straight from its lanes (one frame a lane,
 * no transposes): zyx [n][J][3]. */
void kx_bvh_kimodo_block_avx(const kx_bvh_kimodo *k, int t0, int n, void *work, float *lp,
                             float *zyx);

void kx_bvh_kimodo_block_avx(const kx_bvh_kimodo *k, int t0, int n, void *work, float *lp,
                             float *zyx) {
  const kx_vf *lanes = kx_bvh_lanes_block(k, t0, n, work, lp);
  const int J = k->J;
  for (int j = 0; j < J; j++) {
    __m256 v[9];
    for (int e = 0; e < 9; e++) v[e] = (__m256)lanes[9 * j + e];
    float out[3][8];
    euler_v(v, out);
    for (int l = 0; l < n; l++)
      for (int c = 0; c < 3; c++) zyx[((size_t)l * J + j) * 3 + c] = out[c][l];
  }
}
#endif
