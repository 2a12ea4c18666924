/* Tokens of the text importers (text.h). */
#include "import/text.h"

#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

void kx_text_init(kx_text *t, const char *s, size_t len) {
  t->p = s;
  t->end = s + len;
  t->line = 1;
}

static int is_space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n'; }

int kx_text_token(kx_text *t, char *tok, int *line, kx_error *err) {
  while (t->p < t->end && is_space(*t->p)) {
    if (*t->p == '\n')
      t->line++;
    t->p++;
  }
  if (t->p >= t->end)
    return 0;
  const char *s = t->p;
  while (t->p < t->end && !is_space(*t->p)) t->p++;
  size_t n = (size_t)(t->p - s);
  if (line)
    *line = t->line;
  if (n >= KX_TEXT_TOKEN_MAX)
    return kx_fail(err, KX_E_BAD_REQUEST, "line %d: a token of %zu bytes, at most %d", t->line, n,
                   KX_TEXT_TOKEN_MAX - 1);
  memcpy(tok, s, n);
  tok[n] = 0;
  return 1;
}

int kx_text_number(const char *tok, double *v) {
  /* decimal only: strtod would also take hex ("0x96"), "inf" and "nan" */
  for (const char *c = tok; *c; c++)
    if (!((*c >= '0' && *c <= '9') || *c == '+' || *c == '-' || *c == '.' || *c == 'e' ||
          *c == 'E'))
      return -1;
  char *e;
  double d = strtod(tok, &e);
  if (e == tok || *e != 0 || !isfinite(d))
    return -1;
  *v = d;
  return 0;
}

/* Decimals without strtod, exactly as strtod rounds them (to nearest, ties to even):
 *  - Clinger's fast path: w · 10^e with w <= 2^53 and |e| <= 22 is one IEEE multiplication
 *    or division of two exact doubles, so correctly rounded;
 *  - up to 19 digits and |e| <= 27 where long double is x87's 64-bit significand: w and
 *    10^e are exact there, the one operation is correctly rounded to 64 bits, and rounding
 *    that to double is the correct rounding unless it is a double midpoint (its 11 low bits
 *    exactly 0x400), which goes to strtod. (%.17g and %.18e text, 17 to 19 digits.)
 * Anything else goes to strtod. */
static const double POW10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                 1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

static int slow_number(const char *s, size_t n, double *v) {
  char tok[KX_TEXT_TOKEN_MAX];
  if (n >= sizeof tok)
    return -1;
  memcpy(tok, s, n);
  tok[n] = 0;
  return kx_text_number(tok, v);
}

#if LDBL_MANT_DIG == 64
static const long double POW10L[28] = {/* each exact: 5^27 < 2^64 */
                                       1e0L,  1e1L,  1e2L,  1e3L,  1e4L,  1e5L,  1e6L,
                                       1e7L,  1e8L,  1e9L,  1e10L, 1e11L, 1e12L, 1e13L,
                                       1e14L, 1e15L, 1e16L, 1e17L, 1e18L, 1e19L, 1e20L,
                                       1e21L, 1e22L, 1e23L, 1e24L, 1e25L, 1e26L, 1e27L};

static int wide_number(uint64_t w, long e10, double *v) {
  const long double p = POW10L[e10 < 0 ? -e10 : e10];
  const long double q = e10 < 0 ? (long double)w / p : (long double)w * p;
  uint64_t mant;
  memcpy(&mant, &q, sizeof mant); /* x87: the explicit 64-bit significand */
  if ((mant & 0x7ff) == 0x400)
    return -1; /* a double midpoint: strtod decides */
  *v = (double)q;
  return 0;
}
#endif

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
#define KX_TEXT_SWAR 1
static const uint64_t POW10U[9] = {1, 10, 100, 1000, 10000, 100000, 1000000, 10000000, 100000000};

/* How many of the 8 bytes in x (first byte lowest) lead as digits, and their value. Each
 * byte's flags stay in it (no carry crosses a byte): its top bit, or it is past '9' (the 7
 * low bits + 0x46 reach 0x80), or below '0' ((0x80 | low bits) - 0x30 loses 0x80). */
static inline __attribute__((always_inline)) int digits8(uint64_t x, uint64_t *value) {
  const uint64_t hi = 0x8080808080808080ull, low = x & 0x7f7f7f7f7f7f7f7full;
  const uint64_t bad = (x | (low + 0x4646464646464646ull) | ~((low | hi) - 0x3030303030303030ull)) &
                       hi;
  const int k = bad ? __builtin_ctzll(bad) / 8 : 8;
  if (k == 0)
    return 0;
  /* the k digits to the top bytes (the bytes after them, borrows included, shift out);
   * the zero bytes below are leading zeros; then pairs, fours, eights */
  uint64_t d = (x - 0x3030303030303030ull) << (8 * (8 - k));
  d = (d * 10 + (d >> 8)) & 0x00ff00ff00ff00ffull;
  d = (d * 100 + (d >> 16)) & 0x0000ffff0000ffffull;
  *value = (d * 10000 + (d >> 32)) & 0xffffffffull;
  return k;
}
#endif

/* Digits from p on into w (w·10 + d each; it wraps past 19 digits, which the caller counts);
 * eight at a time where the text has room (a fraction's run), else one by one */
static inline __attribute__((always_inline)) const char *digit_run(const char *p, const char *e,
                                                                   uint64_t *w, int wide) {
#ifdef KX_TEXT_SWAR
  while (wide && e - p >= 8) {
    uint64_t x, v = 0;
    memcpy(&x, p, 8);
    const int k = digits8(x, &v);
    *w = *w * POW10U[k] + v;
    p += k;
    if (k < 8)
      return p;
  }
#else
  (void)wide;
#endif
  for (unsigned d; p < e && (d = (unsigned)(*p - '0')) < 10; p++) *w = *w * 10 + d;
  return p;
}

/* digits[.digits] from p on: their value w (wrapping past 19 digits), how many digits in
 * all and after the point; returns the end */
static inline __attribute__((always_inline)) const char *
mantissa(const char *p, const char *e, uint64_t *w, int *digits, int *frac) {
  const char *d0 = p;
  p = digit_run(p, e, w, 0); /* the integer part: mostly a digit or two */
  *digits = (int)(p - d0);
  *frac = 0;
  if (p < e && *p == '.') {
    const char *f0 = ++p;
    p = digit_run(p, e, w, 1);
    *frac = (int)(p - f0);
    *digits += *frac;
  }
  return p;
}

/* The usual CSV number, [-]digits[.digits] with at most 19 digits and no exponent, when
 * its value is one exact division (the fast path below): its end, else NULL and the whole
 * reading decides. */
static inline const char *plain_decimal(const char *s, const char *e, double *v) {
  uint64_t w = 0;
  int digits, frac;
  const char *p = mantissa(s + (*s == '-'), e, &w, &digits, &frac);
  if (digits == 0 || digits > 19 || w > (1ull << 53) || frac > 22 || (p < e && (*p | 0x20) == 'e'))
    return NULL;
  const double d = (double)(int64_t)w / POW10[frac]; /* w < 2^53: exact as a signed one */
  *v = *s == '-' ? -d : d;
  return p;
}

static __attribute__((noinline)) const char *any_decimal(const char *s, const char *e, double *v);

#ifdef KX_TEXT_SWAR
#define FAST_ROOM 18 /* sign, 7 digits, point, a word of 8 and the byte after */
/* The CSV's own numbers, [-]d{1,7}[.d{0,16}], with FAST_ROOM bytes at s (and 9 more for a
 * second fraction word before e): the integer digits one by one (mostly one or two), the
 * fraction a word of eight at a time; NULL for anything else. What plain_decimal reads them
 * as: the same w, frac and division. */
static inline __attribute__((always_inline)) const char *fast_decimal(const char *s, const char *e,
                                                                      double *v) {
  const char *q = s + (*s == '-'), *q0 = q;
  uint64_t w = 0, x, f = 0;
  for (unsigned d; q < q0 + 7 && (d = (unsigned)(*q - '0')) < 10; q++) w = w * 10 + d;
  const int ki = (int)(q - q0);
  int kf = 0;
  if (ki == 0)
    return NULL;
  if (*q == '.') {
    memcpy(&x, q + 1, 8);
    kf = digits8(x, &f);
    w = w * POW10U[kf] + f;
    q += 1 + kf;
    if (kf == 8) { /* a ninth fraction digit and on: w stays below 10^19 */
      if (e - q < 9)
        return NULL;
      memcpy(&x, q, 8);
      f = 0;
      const int k = digits8(x, &f);
      if (k == 8 || ki + kf + k > 19)
        return NULL;
      w = w * POW10U[k] + f;
      kf += k;
      q += k;
    }
  }
  if ((unsigned)(*q - '0') < 10 || (*q | 0x20) == 'e' || w > (1ull << 53))
    return NULL;
  const double d = (double)(int64_t)w / POW10[kf];
  *v = *s == '-' ? -d : d;
  return q;
}
#endif

#if defined(KX_TEXT_SWAR) && defined(__SSE2__) && defined(__x86_64__)
#include <emmintrin.h>
#define KX_TEXT_SSE2 1
#define SSE2_ROOM 17 /* the sign and 16 bytes */
static const uint8_t KEEP[32] = {
    0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff,
    0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff}; /* [16 - n, 32 - n): n bytes kept */

/* [-]d{1,7}.d+ ending within the 16 bytes after the sign: the integer digits moved one
 * byte on over the point (a 0 first), so the 16 bytes hold w·10^m, the digits without the
 * point (< 10^15), as one number (pairs, fours, eights by pmaddwd); one division by
 * 10^(frac+m), both exact, so correctly rounded like plain_decimal's w / 10^frac: the same
 * double. NULL for anything else. */
static inline __attribute__((always_inline)) const char *sse2_decimal(const char *s, double *v) {
  const char *q = s + (*s == '-');
  const __m128i d =
      _mm_sub_epi8(_mm_loadu_si128((const __m128i *)(const void *)q), _mm_set1_epi8('0'));
  const __m128i dig = _mm_cmpeq_epi8(_mm_min_epu8(d, _mm_set1_epi8(9)), d);
  const unsigned nd = ~(unsigned)_mm_movemask_epi8(dig) & 0xffffu; /* the non-digits */
  const int i = nd ? __builtin_ctz(nd) : 16;                       /* integer digits */
  const unsigned rest = nd & (nd - 1);
  if (i == 0 || i > 7 || q[i] != '.' || rest == 0)
    return NULL;
  const int end = __builtin_ctz(rest);
  if ((q[end] | 0x20) == 'e')
    return NULL;
  const __m128i upto_i = _mm_loadu_si128((const __m128i *)(const void *)(KEEP + 15 - i));
  const __m128i below_end = _mm_loadu_si128((const __m128i *)(const void *)(KEEP + 16 - end));
  const __m128i dd = _mm_or_si128(_mm_and_si128(_mm_slli_si128(d, 1), upto_i),
                                  _mm_and_si128(d, _mm_andnot_si128(upto_i, below_end)));
  const __m128i z = _mm_setzero_si128(), w10 = _mm_set1_epi32(0x0001000a); /* 10, 1, ... */
  __m128i t = _mm_packs_epi32(_mm_madd_epi16(_mm_unpacklo_epi8(dd, z), w10),
                              _mm_madd_epi16(_mm_unpackhi_epi8(dd, z), w10));
  t = _mm_madd_epi16(t, _mm_set1_epi32(0x00010064)); /* 100, 1 */
  t = _mm_packs_epi32(t, t);
  t = _mm_madd_epi16(t, _mm_set1_epi32(0x00012710)); /* 10000, 1 */
  const uint64_t two = (uint64_t)_mm_cvtsi128_si64(t);
  const uint64_t V = (two & 0xffffffffu) * 100000000u + (two >> 32);
  const double r = (double)(int64_t)V / POW10[15 - i];
  *v = *s == '-' ? -r : r;
  return q + end;
}
#endif

static __attribute__((noinline)) const char *slow_decimal(const char *s, const char *e, double *v) {
  if (s >= e)
    return NULL;
  const char *p = plain_decimal(s, e, v);
  return p ? p : any_decimal(s, e, v);
}

static inline __attribute__((always_inline)) const char *decimal(const char *s, const char *e,
                                                                 double *v) {
#ifdef KX_TEXT_SSE2
  if (e - s >= SSE2_ROOM) {
    const char *p = sse2_decimal(s, v);
    if (p)
      return p;
  }
#endif
#ifdef KX_TEXT_SWAR
  if (e - s >= FAST_ROOM) {
    const char *p = fast_decimal(s, e, v);
    if (p)
      return p;
  }
#endif
  return slow_decimal(s, e, v);
}

const char *kx_text_decimal(const char *s, const char *e, double *v) { return decimal(s, e, v); }

int kx_text_decimal_row(const char *s, const char *e, double *v, int n, const char **next) {
  int c = 0;
  for (; c < n; c++) { /* one loop, so that the fast path's constants stay in registers */
    const char *p = decimal(s, e, &v[c]);
    if (p == NULL || (p < e && *p != ','))
      break;
    if (p == e) {
      *next = NULL;
      return c + 1;
    }
    s = p + 1;
  }
  *next = s;
  return c;
}

static const char *any_decimal(const char *s, const char *e, double *v) {
  const char *p = s;
  const int neg = p < e && *p == '-';
  if (p < e && (*p == '+' || *p == '-'))
    p++;
  uint64_t w = 0;
  int digits, frac;
  p = mantissa(p, e, &w, &digits, &frac);
  if (digits == 0)
    return NULL;
  long ex = 0;
  if (p < e && (*p == 'e' || *p == 'E')) {
    p++;
    const int eneg = p < e && *p == '-';
    if (p < e && (*p == '+' || *p == '-'))
      p++;
    if (p == e || (unsigned)(*p - '0') >= 10)
      return NULL;
    for (; p < e && (unsigned)(*p - '0') < 10; p++)
      if (ex < 100000)
        ex = ex * 10 + (*p - '0');
    if (eneg)
      ex = -ex;
  }
  if (digits > 19) /* w may have wrapped (leading zeros included): strtod */
    return slow_number(s, (size_t)(p - s), v) == 0 ? p : NULL;
  if (w == 0) {
    *v = neg ? -0.0 : 0.0;
    return p;
  }
  const long e10 = ex - frac;
  double d;
  if (w <= (1ull << 53) && e10 >= -22 && e10 <= 22)
    d = e10 < 0 ? (double)w / POW10[-e10] : (double)w * POW10[e10];
#if LDBL_MANT_DIG == 64
  else if (e10 >= -27 && e10 <= 27 && wide_number(w, e10, &d) == 0) {
  }
#endif
  else
    return slow_number(s, (size_t)(p - s), v) == 0 ? p : NULL;
  *v = neg ? -d : d;
  return p;
}

int kx_text_number_span(const char *s, size_t n, double *v) {
  return kx_text_decimal(s, s + n, v) == s + n ? 0 : -1;
}

int kx_text_next_number(kx_text *t, char *tok, double *v, int *line, kx_error *err) {
  while (t->p < t->end && is_space(*t->p)) {
    if (*t->p == '\n')
      t->line++;
    t->p++;
  }
  const char *e = t->p;
  while (e < t->end && !is_space(*e)) e++;
  const size_t n = (size_t)(e - t->p);
  if (n > 0 && n < KX_TEXT_TOKEN_MAX && kx_text_number_span(t->p, n, v) == 0) {
    t->p = e; /* read in place: no copy */
    if (line)
      *line = t->line;
    return 1;
  }
  const int r = kx_text_token(t, tok, line, err); /* as a token: its limits and messages */
  if (r <= 0)
    return r;
  return kx_text_number(tok, v) == 0 ? 1 : 2;
}

int kx_text_next_line(const char **p, const char *end, size_t max, int *line, const char **s,
                      const char **e, kx_error *err) {
  while (*p < end) {
    const char *a = *p, *b = memchr(a, '\n', (size_t)(end - a));
    if (!b)
      b = end;
    ++*line;
    if ((size_t)(b - a) > max)
      return kx_fail(err, KX_E_TOO_LARGE, "line %d: longer than %zu bytes", *line, max);
    *p = b + 1;
    for (const char *q = a; q < b; q++)
      if (*q != ' ' && *q != '\t' && *q != '\r') {
        *s = a;
        *e = b;
        return 1;
      }
  }
  return 0;
}
