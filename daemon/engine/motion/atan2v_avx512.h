/* kx_atan2f4_avx's rule (atan2v_avx.h) for 8 double pairs: (float)atan2(y, x), the float32
 * that SLEEF's deterministic 1.0-ULP atan2 rounds to. The first guess is SLEEF's 3.5-ULP
 * AVX-512F atan2 with FMA (finz: its bits need not be those of the no-FMA cinz functions,
 * but it keeps SLEEF's 3.5-ULP bound, all the rule needs); where a ± |a|·2^-40 round to
 * two float32, at a zero or NaN, the cinz 1.0-ULP function (the bits of every other path)
 * decides. For files built with the AVX-512 flags: empty elsewhere. */
#ifndef KX_ATAN2V_AVX512_H
#define KX_ATAN2V_AVX512_H

#ifdef __AVX512F__
#include <immintrin.h>
#include <sleef.h>

static inline __m256 kx_atan2f8_avx512(__m512d y, __m512d x) {
  const __m512d a = Sleef_finz_atan2d8_u35avx512f(y, x);
  const __m512d d = _mm512_mul_pd(_mm512_abs_pd(a), _mm512_set1_pd(0x1p-40));
  const __m256 lo = _mm512_cvtpd_ps(_mm512_sub_pd(a, d));
  const __m256 hi = _mm512_cvtpd_ps(_mm512_add_pd(a, d));
  /* one test and branch for both masks */
  if (!_kortestz_mask8_u8(_mm256_cmp_ps_mask(lo, hi, _CMP_NEQ_UQ),
                          _mm512_cmp_pd_mask(a, _mm512_setzero_pd(), _CMP_EQ_OQ)))
    return _mm512_cvtpd_ps(Sleef_cinz_atan2d8_u10avx512fnofma(y, x));
  return lo; /* a's float32 too: a - d <= a <= a + d, and a is not 0 (so lo has its sign) */
}
#endif

#endif
