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

static inline __m256 kx_atan2f8_avx512(__m512d y, __m512d x) {
  const __m512d a = Sleef_finz_atan2d8_u35avx512f(y, x);
  const __m512i b = _mm512_castpd_si512(a);
  /* (dropped bits - (2^28 - 2^13)) mod 2^29 <= 2^14: within 2^13 of the tie */
  const __m512i t =
      _mm512_and_si512(_mm512_sub_epi64(b, _mm512_set1_epi64((1ll << 28) - (1ll << 13))),
                       _mm512_set1_epi64((1ll << 29) - 1));
  /* |a| without its sign, shifted: below 2^-100 or from inf (NaN) up */
  const unsigned long long low = 0x39b0000000000000ull << 1, inf = 0x7ff0000000000000ull << 1;
  const __m512i m = _mm512_sub_epi64(_mm512_slli_epi64(b, 1), _mm512_set1_epi64((long long)low));
  if (!_kortestz_mask8_u8(_mm512_cmple_epu64_mask(t, _mm512_set1_epi64(1ll << 14)),
                          _mm512_cmpge_epu64_mask(m, _mm512_set1_epi64((long long)(inf - low)))))
    return _mm512_cvtpd_ps(Sleef_cinz_atan2d8_u10avx512fnofma(y, x));
  return _mm512_cvtpd_ps(a);
}
#endif

#endif
