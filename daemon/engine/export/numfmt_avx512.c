/* kx_fmt_round6f_n's AVX-512 loop (numfmt.h), 16 numbers at a time: round6f_fast's exact
 * rounding (in doubles, where it is exact), the digits by multiply-shift, and each number's text in a
 * 16-byte slot of fixed places ("-ddd.dddddd " or "-d.de-0X ") whose unwanted bytes (the
 * sign, leading and trailing zeros) VBMI2's byte compress drops. A batch holding a value
 * the slots cannot (from 1000 up, NaN, inf) is formatted by the scalar code (0 for NaN and
 * inf). Built with the
 * AVX-512 flags (CMakeLists.txt) and called only where the CPU has them (numfmt.c). */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "export/numfmt.h"

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>

size_t kx_fmt_round6f_n_avx512(const float *v, size_t n, char **out);

/* The batch's constants, one vector each, read from memory through a pointer the compiler
 * cannot see into (kx_fmt_round6f_n_avx512): each is then an operand from L1. Written as
 * _mm512_set1_*, GCC built every one from an immediate and a broadcast on every batch (37
 * of its ~235 instructions), and turned products by 10, 100 and 1000 into shifts and adds. */
enum {
  K_ABS,
  K_1000F,
  K_Q6,
  K_Q3,
  K_E6,
  K_E3,
  K_W656,
  K_W100,
  K_W6554,
  K_W10,
  K_W3030,
  K_W30,
  K_ZEROS,
  K_SP24,
  K_FF,
  K_KEEP,
  K_10,
  K_4,
  K_100,
  K_2,
  K_31,
  K_1,
  K_32,
  K_MINUS,
  K_DOT,
  K_ZERO_CH,
  K_KEEP_E,
  K_KEEP_E2,
  K_DOT_E,
  K_E06,
  K_E05,
  K_COUNT
};
#define KX_R16(x) x, x, x, x, x, x, x, x, x, x, x, x, x, x, x, x
#define KX_W2(x) ((uint32_t)(x) | (uint32_t)(x) << 16) /* two 16-bit lanes */
typedef struct kx_fmt_k {
  uint32_t v[K_COUNT][16] __attribute__((aligned(64)));
  double e6[8] __attribute__((aligned(64)));
} kx_fmt_k;
static const kx_fmt_k kx_k = {
    .v = {[K_ABS] = {KX_R16(0x7fffffffu)},
          [K_1000F] = {KX_R16(0x447a0000u)},
          [K_Q6] = {KX_R16(1125899907u)}, /* div_magic's: the odd lanes unused */
          [K_Q3] = {KX_R16(1099511628u)},
          [K_E6] = {KX_R16(1000000u)},
          [K_E3] = {KX_R16(1000u)},
          [K_W656] = {KX_R16(KX_W2(656))},
          [K_W100] = {KX_R16(KX_W2(100))},
          [K_W6554] = {KX_R16(KX_W2(6554))},
          [K_W10] = {KX_R16(KX_W2(10))},
          [K_W3030] = {KX_R16(KX_W2(0x3030))},
          [K_W30] = {KX_R16(KX_W2(0x30))},
          [K_ZEROS] = {KX_R16(0x303030u)},
          [K_SP24] = {KX_R16((uint32_t)' ' << 24)},
          [K_FF] = {KX_R16(0xffu)},
          [K_KEEP] = {KX_R16(0x818u)},
          [K_10] = {KX_R16(10u)},
          [K_4] = {KX_R16(4u)},
          [K_100] = {KX_R16(100u)},
          [K_2] = {KX_R16(2u)},
          [K_31] = {KX_R16(31u)},
          [K_1] = {KX_R16(1u)},
          [K_32] = {KX_R16(32u)},
          [K_MINUS] = {KX_R16((uint32_t)'-')},
          [K_DOT] = {KX_R16((uint32_t)'.')},
          [K_ZERO_CH] = {KX_R16((uint32_t)'0')},
          [K_KEEP_E] = {KX_R16(0xbc8u)},
          [K_KEEP_E2] = {KX_R16(0xbf8u)},
          [K_DOT_E] = {KX_R16((uint32_t)('.' | 'e' << 16 | '-' << 24))},
          [K_E06] = {KX_R16((uint32_t)('0' | '6' << 8 | ' ' << 24))},
          [K_E05] = {KX_R16((uint32_t)('0' | '5' << 8 | ' ' << 24))}},
    .e6 = {1e6, 1e6, 1e6, 1e6, 1e6, 1e6, 1e6, 1e6}};
#undef KX_R16
#undef KX_W2

static inline __m512i K(const kx_fmt_k *k, int i) { return _mm512_load_si512(k->v[i]); }
static inline __m256i K256(const kx_fmt_k *k, int i) {
  return _mm256_load_si256((const __m256i *)k->v[i]);
}

/* x / d in each 32-bit lane as (x·magic) >> shift (32 <= shift; exact for the lanes' range:
 * q < 2^30 and fr < 2^20 below, every value checked) */
static inline __m512i div_magic(__m512i x, __m512i m, int shift) {
  const __m512i even = _mm512_srli_epi64(_mm512_mul_epu32(x, m), (unsigned)shift);
  const __m512i odd = _mm512_mul_epu32(_mm512_srli_epi64(x, 32), m);
  return _mm512_mask_blend_epi32(0xaaaa, even, _mm512_srli_epi64(odd, (unsigned)shift - 32));
}

/* the bytes of vpermt2b: from each 32-bit lane of ab (x/100 + '0', x/10 % 10 + '0' as
 * 16-bit words, hi then lo) and cc (x % 10 + '0', the same), hi's three digits into bytes
 * 1..3 and lo's into bytes 0..2 */
#define KX_HI(i) 0, 4 * (i), 4 * (i) + 1, 64 + 4 * (i)
#define KX_LO(i) 4 * (i) + 2, 4 * (i) + 3, 64 + 4 * (i) + 2, 0
#define KX_IP(i) 0, 2 * (i), 2 * (i) + 1, 64 + 2 * (i)
static const uint8_t kx_ip_bytes[64] = {
    KX_IP(0), KX_IP(1), KX_IP(2),  KX_IP(3),  KX_IP(4),  KX_IP(5),  KX_IP(6),  KX_IP(7),
    KX_IP(8), KX_IP(9), KX_IP(10), KX_IP(11), KX_IP(12), KX_IP(13), KX_IP(14), KX_IP(15)};
#undef KX_IP
static const uint8_t kx_hi_bytes[64] = {
    KX_HI(0), KX_HI(1), KX_HI(2),  KX_HI(3),  KX_HI(4),  KX_HI(5),  KX_HI(6),  KX_HI(7),
    KX_HI(8), KX_HI(9), KX_HI(10), KX_HI(11), KX_HI(12), KX_HI(13), KX_HI(14), KX_HI(15)};
static const uint8_t kx_lo_bytes[64] = {
    KX_LO(0), KX_LO(1), KX_LO(2),  KX_LO(3),  KX_LO(4),  KX_LO(5),  KX_LO(6),  KX_LO(7),
    KX_LO(8), KX_LO(9), KX_LO(10), KX_LO(11), KX_LO(12), KX_LO(13), KX_LO(14), KX_LO(15)};
#undef KX_HI
#undef KX_LO

/* The six decimals: hl holds hi | lo << 16 (each < 1000) a lane; their digits in 16-bit
 * lanes (x/100 as (x·656) >> 16, r/10 as (r·6554) >> 16: exact below 1000 and 100), th8
 * gets hi's in bytes 1..3, tl lo's in bytes 0..2 (the other byte 0) */
static inline void decimals(const kx_fmt_k *k, __m512i hl, __m512i *th8, __m512i *tl) {
  const __m512i a = _mm512_mulhi_epu16(hl, K(k, K_W656));
  const __m512i r = _mm512_sub_epi16(hl, _mm512_mullo_epi16(a, K(k, K_W100)));
  const __m512i t = _mm512_mulhi_epu16(r, K(k, K_W6554));
  const __m512i u = _mm512_sub_epi16(r, _mm512_mullo_epi16(t, K(k, K_W10)));
  const __m512i ab = _mm512_add_epi16(_mm512_or_si512(a, _mm512_slli_epi16(t, 8)), K(k, K_W3030));
  const __m512i cc = _mm512_add_epi16(u, K(k, K_W30));
  *th8 = _mm512_maskz_permutex2var_epi8(0xeeeeeeeeeeeeeeeeull, ab, _mm512_loadu_si512(kx_hi_bytes),
                                        cc);
  *tl = _mm512_maskz_permutex2var_epi8(0x7777777777777777ull, ab, _mm512_loadu_si512(kx_lo_bytes),
                                       cc);
}

/* The integer part's digits (ip < 1000 a lane) in bytes 1..3, in 16-bit lanes as
 * decimals' */
static inline __m512i integer_digits(const kx_fmt_k *k, __m512i ip) {
  const __m256i x = _mm512_cvtepi32_epi16(ip);
  const __m256i a = _mm256_mulhi_epu16(x, K256(k, K_W656));
  const __m256i r = _mm256_sub_epi16(x, _mm256_mullo_epi16(a, K256(k, K_W100)));
  const __m256i t = _mm256_mulhi_epu16(r, K256(k, K_W6554));
  const __m256i u = _mm256_sub_epi16(r, _mm256_mullo_epi16(t, K256(k, K_W10)));
  const __m256i ab =
      _mm256_add_epi16(_mm256_or_si256(a, _mm256_slli_epi16(t, 8)), K256(k, K_W3030));
  const __m256i cc = _mm256_add_epi16(u, K256(k, K_W30));
  return _mm512_maskz_permutex2var_epi8(0xeeeeeeeeeeeeeeeeull, _mm512_castsi256_si512(ab),
                                        _mm512_loadu_si512(kx_ip_bytes),
                                        _mm512_castsi256_si512(cc));
}

/* round6f_fast's q (|v|·10^6 rounded, ties to even) of 8 float32: m·2^e times 10^6 =
 * m·15625·2^(e+6) has at most 24 + 14 significant bits, so the double product is exact, and
 * its conversion rounds it as the integer code does (for |v| < 2^31 / 10^6) */
static inline __m256i round_q8(const kx_fmt_k *k, __m256 a) {
  const __m512d d = _mm512_mul_pd(_mm512_cvtps_pd(a), _mm512_load_pd(k->e6));
  return _mm512_cvt_roundpd_epi32(d, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
}

/* numbers 4r + k in lane 4k + r: the 4x4 transpose within 128-bit lanes then leaves numbers
 * 4r .. 4r+3 in the slots of vector r (its own inverse) */
static const int32_t kx_slot_order[16] = {0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15};

/* The text of 16 numbers (lanes beyond n: none); returns the end, or NULL, writing nothing
 * kept, when a lane needs the scalar code. */
static inline char *batch(const kx_fmt_k *k, const float *v, size_t n, char *p) {
  const __mmask16 valid = (__mmask16)(n >= 16 ? 0xffff : (1u << n) - 1);
  const __m512i order = _mm512_loadu_si512(kx_slot_order);
  const __m512i bits = _mm512_permutexvar_epi32(order, _mm512_maskz_loadu_epi32(valid, v));
  const __m512 av = _mm512_castsi512_ps(_mm512_and_si512(bits, K(k, K_ABS)));
  const __m256 a_hi = _mm256_castpd_ps(_mm512_extractf64x4_pd(_mm512_castps_pd(av), 1));
  const __m512i q = _mm512_inserti64x4(
      _mm512_castsi256_si512(round_q8(k, _mm512_castps512_ps256(av))), round_q8(k, a_hi), 1);
  /* from 1000.0f up (inf and NaN too): below it q < 10^9, the float below 1000 being
   * 999.99994 */
  if (_mm512_cmpge_epu32_mask(_mm512_castps_si512(av), K(k, K_1000F)))
    return NULL;
  const __m512i ip = div_magic(q, K(k, K_Q6), 50); /* q / 10^6 for q < 2^30 */
  const __m512i fr = _mm512_sub_epi32(q, _mm512_mullo_epi32(ip, K(k, K_E6)));
  const __m512i hi = div_magic(fr, K(k, K_Q3), 40); /* fr / 1000 for fr < 2^20 */
  const __m512i lo = _mm512_sub_epi32(fr, _mm512_mullo_epi32(hi, K(k, K_E3)));
  const __m512i ti8 = integer_digits(k, ip); /* in bytes 1..3 */
  __m512i th8, tl;                           /* hi's digits in bytes 1..3, lo's in bytes 0..2 */
  decimals(k, _mm512_or_si512(hi, _mm512_slli_epi32(lo, 16)), &th8, &tl);
  const __m512i neg = _mm512_srli_epi32(bits, 31), zeros = K(k, K_ZEROS);
  const __m512i sp24 = K(k, K_SP24), ff = K(k, K_FF);

  /* "-ddd.dddddd ": the integer digits from the first non-zero (the last always), the
   * decimals up to the last non-zero (the first always) */
  __m512i keep = _mm512_or_si512(neg, K(k, K_KEEP));
  keep = _mm512_mask_or_epi32(keep, _mm512_cmpge_epu32_mask(ip, K(k, K_10)), keep, K(k, K_4));
  keep = _mm512_mask_or_epi32(keep, _mm512_cmpge_epu32_mask(ip, K(k, K_100)), keep, K(k, K_2));
  /* decimals kept k: 3 + the last non-zero byte of lo's digits, else that of hi's, else 1 */
  const __m512i k31 = K(k, K_31);
  const __m512i kl =
      _mm512_srai_epi32(_mm512_sub_epi32(k31, _mm512_lzcnt_epi32(_mm512_xor_si512(tl, zeros))), 3);
  const __m512i kh =
      _mm512_srai_epi32(/* 1..3, or -1 */
                        _mm512_sub_epi32(k31, _mm512_lzcnt_epi32(_mm512_xor_si512(
                                                  th8, _mm512_slli_epi32(zeros, 8)))),
                        3);
  const __m512i nk = _mm512_mask_blend_epi32(_mm512_cmpge_epi32_mask(kl, _mm512_setzero_si512()),
                                             _mm512_max_epi32(kh, K(k, K_1)),
                                             _mm512_add_epi32(kl, K(k, K_4)));
  keep = _mm512_or_si512(keep, _mm512_sub_epi32(_mm512_sllv_epi32(K(k, K_32), nk), K(k, K_32)));
  __m512i a = _mm512_or_si512(K(k, K_MINUS), ti8);
  __m512i b = _mm512_or_si512(K(k, K_DOT), th8);
  __m512i c = _mm512_or_si512(tl, sp24);

  /* 1 <= q < 100: repr's exponent form, "-d.de-05 " (q's two digits) or "-de-06 " */
  const __mmask16 expf = _mm512_cmplt_epu32_mask(q, K(k, K_100)) &
                         _mm512_cmpneq_epi32_mask(q, _mm512_setzero_si512());
  const __mmask16 two = _mm512_cmpge_epu32_mask(q, K(k, K_10));
  const __m512i d0 = _mm512_and_si512(_mm512_srli_epi32(tl, 16), ff);
  const __m512i d1 =
      _mm512_mask_blend_epi32(two, d0, _mm512_and_si512(_mm512_srli_epi32(tl, 8), ff));
  const __m512i ke = _mm512_mask_or_epi32(_mm512_or_si512(neg, K(k, K_KEEP_E)),
                                          two & _mm512_cmpneq_epi32_mask(d0, K(k, K_ZERO_CH)), neg,
                                          K(k, K_KEEP_E2));
  keep = _mm512_mask_blend_epi32(expf, keep, ke);
  a = _mm512_mask_blend_epi32(expf, a, _mm512_or_si512(K(k, K_MINUS), _mm512_slli_epi32(d1, 24)));
  b = _mm512_mask_blend_epi32(expf, b, _mm512_or_si512(K(k, K_DOT_E), _mm512_slli_epi32(d0, 8)));
  c = _mm512_mask_blend_epi32(expf, c, _mm512_mask_blend_epi32(two, K(k, K_E06), K(k, K_E05)));

  /* the slots, and each slot's 16-bit keep mask in number order */
  const __m512i z = _mm512_setzero_si512();
  const __m512i ab0 = _mm512_unpacklo_epi32(a, b), ab1 = _mm512_unpackhi_epi32(a, b);
  const __m512i c0 = _mm512_unpacklo_epi32(c, z), c1 = _mm512_unpackhi_epi32(c, z);
  const __m512i t[4] = {_mm512_unpacklo_epi64(ab0, c0), _mm512_unpackhi_epi64(ab0, c0),
                        _mm512_unpacklo_epi64(ab1, c1), _mm512_unpackhi_epi64(ab1, c1)};
  uint64_t masks[4];
  _mm256_storeu_si256((__m256i *)masks,
                      _mm512_cvtepi32_epi16(_mm512_maskz_permutexvar_epi32(valid, order, keep)));
  for (int r = 0; r < 4; r++) {
    _mm512_storeu_si512(p, _mm512_maskz_compress_epi8(masks[r], t[r]));
    p += __builtin_popcountll(masks[r]);
  }
  return p;
}

size_t kx_fmt_round6f_n_avx512(const float *v, size_t n, char **out) {
  const kx_fmt_k *k = &kx_k;
  __asm__("" : "+r"(k)); /* its values unknown to the compiler: loads, not immediates */
  size_t i = 0;
  for (char *e; i < n && (e = batch(k, v + i, n - i < 16 ? n - i : 16, *out)) != NULL; i += 16)
    *out = e;
  return i < n ? i : n;
}
#endif
