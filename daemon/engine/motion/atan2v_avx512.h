/* kx_atan2f4_avx's rule (atan2v_avx.h) for 8 double pairs: (float)atan2(y, x), the float32
 * that SLEEF's deterministic 1.0-ULP atan2 rounds to. The first guess is SLEEF's 3.5-ULP
 * AVX-512F atan2 with FMA (finz: its bits need not be those of the no-FMA cinz functions,
 * but it keeps SLEEF's 3.5-ULP bound, all the rule needs). Its float32 is the answer where
 * the 29 bits rounding to float32 drops lie farther than 2^13 from a tie (2^28), the rule's
 * a ± |a|·2^-40 (2^12..2^13 units in the last place) in integers: the 1.0-ULP value is
 * within 9 of the guess's units (4.5 ULP, a binade's change counted twice), and between two
 * ties the rounding is one float32. At |a| < 2^-100 (zero among them: the sign) or NaN, and
 * near a tie (about 1 lane in 2^15), the cinz 1.0-ULP function (the bits of every other
 * path) decides. For files built with the AVX-512 flags: empty elsewhere. */
#ifndef KX_ATAN2V_AVX512_H
#define KX_ATAN2V_AVX512_H

#ifdef __AVX512F__
#include <immintrin.h>
#include <sleef.h>

/* Whether a lane of the guess a must be decided by the 1.0-ULP function (above) */
static inline int kx_atan2_undecided8(__m512d a) {
  const __m512i b = _mm512_castpd_si512(a);
  /* (dropped bits - (2^28 - 2^13)) mod 2^29 <= 2^14: within 2^13 of the tie */
  const __m512i t =
      _mm512_and_si512(_mm512_sub_epi64(b, _mm512_set1_epi64((1ll << 28) - (1ll << 13))),
                       _mm512_set1_epi64((1ll << 29) - 1));
  /* |a| without its sign, shifted: below 2^-100 or from inf (NaN) up */
  const unsigned long long low = 0x39b0000000000000ull << 1, inf = 0x7ff0000000000000ull << 1;
  const __m512i m = _mm512_sub_epi64(_mm512_slli_epi64(b, 1), _mm512_set1_epi64((long long)low));
  return !_kortestz_mask8_u8(_mm512_cmple_epu64_mask(t, _mm512_set1_epi64(1ll << 14)),
                             _mm512_cmpge_epu64_mask(m, _mm512_set1_epi64((long long)(inf - low))));
}

static inline __m256 kx_atan2f8_avx512(__m512d y, __m512d x) {
  const __m512d a = Sleef_finz_atan2d8_u35avx512f(y, x);
  if (kx_atan2_undecided8(a))
    return _mm512_cvtpd_ps(Sleef_cinz_atan2d8_u10avx512fnofma(y, x));
  return _mm512_cvtpd_ps(a);
}

/* (float)atan2(-s, sqrt(max(0, 1 - s²))), all in double (Kimodo's Y angle), by the rule
 * above with -asin(s) as the guess (SLEEF's 3.5-ULP asin, under half atan2's time): with
 * the exact root the two are one angle, and the root's rounding (relative <= 2^-52.4, the
 * difference's exact when s² >= 1/2) moves atan2 by s·c·δ <= |angle|·δ, under 2 ULP; so the
 * 1.0-ULP atan2 is within 7 ULP of the guess, well inside the rule's 2^13. |s| > 1 (asin's
 * NaN) goes to the 1.0-ULP atan2 of the root's 0 with the rest. */
static inline __m256 kx_atan2f8_y_avx512(__m512d s) {
  const __m512d a = _mm512_xor_pd(Sleef_finz_asind8_u35avx512f(s), _mm512_set1_pd(-0.0));
  if (kx_atan2_undecided8(a)) {
    const __m512d zero = _mm512_setzero_pd();
    const __m512d c2 = _mm512_sub_pd(_mm512_set1_pd(1.0), _mm512_mul_pd(s, s));
    const __m512d cy =
        _mm512_sqrt_pd(_mm512_maskz_mov_pd(_mm512_cmp_pd_mask(c2, zero, _CMP_GT_OQ), c2));
    return _mm512_cvtpd_ps(
        Sleef_cinz_atan2d8_u10avx512fnofma(_mm512_xor_pd(s, _mm512_set1_pd(-0.0)), cy));
  }
  return _mm512_cvtpd_ps(a);
}
#endif

#endif
