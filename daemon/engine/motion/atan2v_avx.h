/* (float)atan2(y, x) of 4 double pairs, the float32 that SLEEF's 1.0-ULP atan2 rounds to,
 * about twice as fast: SLEEF's 3.5-ULP atan2 a first (both bounds from SLEEF's reference).
 * Rounding to float32 is monotonic, so where a − d and a + d (d = |a|·2^-40, ~1000 times
 * the 4.5 ULP the two may differ by) round to one float32, the 1.0-ULP angle rounds to it
 * too; else (about 1 lane in 2^15: within 2^-40 of a float32 rounding boundary) and for a
 * zero (its sign) or NaN, the 1.0-ULP call decides. For files built with -mavx: empty
 * elsewhere. */
#ifndef KX_ATAN2V_AVX_H
#define KX_ATAN2V_AVX_H

#ifdef __AVX__
#include <immintrin.h>
#include <sleef.h>

static inline __m128 kx_atan2f4_avx(__m256d y, __m256d x) {
  const __m256d a = Sleef_cinz_atan2d4_u35avx(y, x);
  const __m256d d =
      _mm256_mul_pd(_mm256_andnot_pd(_mm256_set1_pd(-0.0), a), _mm256_set1_pd(0x1p-40));
  const __m128 lo = _mm256_cvtpd_ps(_mm256_sub_pd(a, d));
  const __m128 hi = _mm256_cvtpd_ps(_mm256_add_pd(a, d));
  if (_mm_movemask_ps(_mm_cmp_ps(lo, hi, _CMP_NEQ_UQ)) |
      _mm256_movemask_pd(_mm256_cmp_pd(a, _mm256_setzero_pd(), _CMP_EQ_OQ)))
    return _mm256_cvtpd_ps(Sleef_cinz_atan2d4_u10avx(y, x));
  return _mm256_cvtpd_ps(a);
}
#endif

#endif
