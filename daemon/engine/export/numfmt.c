/* Exact decimal formatting: v = m·2^e with a 53-bit m, so v·10^d = m·10^d·2^e is an
 * integer (< 2^117) shifted right; the remainder decides the rounding (ties to even, as
 * glibc's printf and Python do). kx_fmt_fixed and kx_fmt_sig share that core; values out
 * of its reach take snprintf.
 *
 * The fast path (every number a BVH or CSV file holds) gets the same integer without
 * 128-bit arithmetic: p = fl(a·10^d) plus its exact rounding error (Dekker's product: 10^d
 * for d <= 11 has at most 26 significant bits, so splitting a alone is enough) tells on
 * which side of n + 1/2 the exact a·10^d lies, for p < 2^52. Digits come two at a time
 * from a table. */
#include "export/numfmt.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "motion/simd.h"

static const uint64_t kx_pow10[20] = {1ull,
                                      10ull,
                                      100ull,
                                      1000ull,
                                      10000ull,
                                      100000ull,
                                      1000000ull,
                                      10000000ull,
                                      100000000ull,
                                      1000000000ull,
                                      10000000000ull,
                                      100000000000ull,
                                      1000000000000ull,
                                      10000000000000ull,
                                      100000000000000ull,
                                      1000000000000000ull,
                                      10000000000000000ull,
                                      100000000000000000ull,
                                      1000000000000000000ull,
                                      10000000000000000000ull};

static const char kx_digit_pairs[201] =
    "00010203040506070809101112131415161718192021222324252627282930313233343536373839"
    "40414243444546474849505152535455565758596061626364656667686970717273747576777879"
    "8081828384858687888990919293949596979899";

_Static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "numfmt.c stores digit words");

/* The two digits of v < 100 as a little-endian 16-bit word. */
static inline uint16_t digit_pair(uint32_t v) {
  uint16_t w;
  memcpy(&w, kx_digit_pairs + 2 * v, 2);
  return w;
}

/* The exact core: a·10^d rounded to an integer, ties to even, for finite a >= 0 and
 * 0 <= d <= 19. The caller keeps a·10^d below 2^64 (m·10^d < 2^117 always fits). */
static uint64_t scaled_round_exact(double a, int d) {
  if (a == 0.0)
    return 0;
  int e;
  double fr = frexp(a, &e);             /* a = fr·2^e, fr in [0.5, 1) */
  uint64_t m = (uint64_t)ldexp(fr, 53); /* exact: 53 significant bits */
  e -= 53;
  unsigned __int128 n = (unsigned __int128)m * kx_pow10[d];
  if (e >= 0)
    return (uint64_t)(n << e);
  if (-e >= 127)
    return 0; /* below 2^-74·10^-d: rounds to zero */
  int sh = -e;
  unsigned __int128 one = 1;
  unsigned __int128 rem = n & ((one << sh) - 1);
  unsigned __int128 half = one << (sh - 1);
  uint64_t q = (uint64_t)(n >> sh);
  if (rem > half || (rem == half && (q & 1)))
    q++;
  return q;
}

/* The same integer for a·10^d < 2^52 and d <= 11, in a few flops. p - n is exact (n is
 * p's integer part), (p - n) - 1/2 is exact where it matters (p - n in [1/4, 1], Sterbenz),
 * and adding the exact error err keeps the sign of the exact a·10^d - n - 1/2. */
static inline uint64_t scaled_round(double a, int d) {
  const double s = (double)kx_pow10[d];
  double p = a * s;
  if (!(d <= 11 && p < 0x1p52))
    return scaled_round_exact(a, d);
  double c = a * 134217729.0; /* Veltkamp split: a = ah + al, 26 bits each */
  double ah = c - (c - a), al = a - ah;
  double err = (ah * s - p) + al * s; /* a·s - p, exactly (ah·s, al·s are exact) */
  /* p >= 0: truncation is floor. Through int64 (p < 2^52): x86-64 converts signed
   * integers in one instruction, unsigned ones with a branch */
  int64_t n = (int64_t)p;
  double side = ((p - (double)n) - 0.5) + err;
  uint64_t q = (uint64_t)n;
  /* without a branch: which way a number rounds is a coin toss the predictor loses */
  return q + (uint64_t)((side > 0.0) | ((side == 0.0) & (int)(q & 1)));
}

/* Exactly `n` digits of v < 10^n at out, zero padded. */
static inline void put_fixed_width(char *out, uint64_t v, int n) {
  if (n == 9) { /* the CSV's significant digits: one digit and four pairs */
    uint32_t w = (uint32_t)v, a = w / 100000000, r = w - a * 100000000;
    uint32_t hi = r / 10000, lo = r - hi * 10000, h1 = hi / 100, l1 = lo / 100;
    out[0] = (char)('0' + a);
    memcpy(out + 1, kx_digit_pairs + 2 * h1, 2);
    memcpy(out + 3, kx_digit_pairs + 2 * (hi - h1 * 100), 2);
    memcpy(out + 5, kx_digit_pairs + 2 * l1, 2);
    memcpy(out + 7, kx_digit_pairs + 2 * (lo - l1 * 100), 2);
    return;
  }
  if (n == 6) { /* the BVH's decimals: three pairs, 32-bit divisions by constants */
    uint32_t w = (uint32_t)v, a = w / 10000, r = w - a * 10000, b = r / 100;
    memcpy(out, kx_digit_pairs + 2 * a, 2);
    memcpy(out + 2, kx_digit_pairs + 2 * b, 2);
    memcpy(out + 4, kx_digit_pairs + 2 * (r - b * 100), 2);
    return;
  }
  for (; n >= 2; n -= 2) {
    uint64_t h = v / 100;
    memcpy(out + n - 2, kx_digit_pairs + 2 * (v - h * 100), 2);
    v = h;
  }
  if (n == 1)
    out[0] = (char)('0' + v);
}

/* Unsigned decimal of v at out, no padding; returns the end. Up to three digits (every
 * angle) without a loop. */
static inline char *put_u64(char *out, uint64_t v) {
  if (v < 10) {
    *out = (char)('0' + v);
    return out + 1;
  }
  if (v < 100) {
    memcpy(out, kx_digit_pairs + 2 * v, 2);
    return out + 2;
  }
  if (v < 1000) {
    uint32_t h = (uint32_t)v / 100;
    out[0] = (char)('0' + h);
    memcpy(out + 1, kx_digit_pairs + 2 * ((uint32_t)v - h * 100), 2);
    return out + 3;
  }
  int n = 4;
  while (n < 20 && v >= kx_pow10[n]) n++;
  put_fixed_width(out, v, n);
  return out + n;
}

/* Inlined with a constant `decimals` for the common 6, so the divisions are by constants. */
static inline __attribute__((always_inline)) size_t fixed_impl(double v, int decimals, char *out) {
  double a = fabs(v);
  /* the scaled value must fit a uint64 (with margin for the rounding carry) */
  if (!(a < 9.0e18 / (double)kx_pow10[decimals]))
    return (size_t)snprintf(out, KX_FMT_MAX, "%.*f", decimals, v);
  /* sign and up to three integer digits without data-dependent branches (angles and
   * positions change sign and magnitude at random); the bytes written past the end are
   * overwritten by what follows, and stay within the KX_FMT_MAX room the caller has */
  out[0] = '-';
  char *p = out + (signbit(v) != 0);
  uint64_t q = scaled_round(a, decimals), unit = kx_pow10[decimals];
  uint64_t ip = q / unit;
  if (ip < 1000) {
    uint32_t w = (uint32_t)ip, h = w / 100, t = w - h * 100;
    /* the last nd of the three digits; 3 bytes are read from d + 3 - nd (up to d[4]) */
    char d[6] = {(char)('0' + h), kx_digit_pairs[2 * t], kx_digit_pairs[2 * t + 1], 0, 0, 0};
    int nd = 1 + (w >= 10) + (w >= 100);
    memcpy(p, d + 3 - nd, 3);
    p += nd;
  } else {
    p = put_u64(p, ip);
  }
  if (decimals > 0) {
    *p++ = '.';
    put_fixed_width(p, q - ip * unit, decimals);
    p += decimals;
  }
  *p = '\0';
  return (size_t)(p - out);
}

size_t kx_fmt_fixed(double v, int decimals, char *out) {
  if (decimals == 6)
    return fixed_impl(v, 6, out);
  if (decimals < 0)
    decimals = 0;
  if (decimals > 9)
    decimals = 9;
  return fixed_impl(v, decimals, out);
}

/* Fixed notation from 10^KX_SIG_MIN_EXP up; below, and from 10^digits up, printf's %g. */
#define KX_SIG_MIN_EXP (-7)

size_t kx_fmt_sig(double v, int digits, char *out) {
  if (digits < 1)
    digits = 1;
  if (digits > 17)
    digits = 17;
  double a = fabs(v);
  if (a == 0.0) {
    char *p = out;
    if (signbit(v))
      *p++ = '-';
    *p++ = '0';
    *p = '\0';
    return (size_t)(p - out);
  }
  /* x = the decimal exponent after rounding, as %e would print it: 10^x <= |v'| < 10^(x+1) */
  int x = 0, found = 0;
  uint64_t q = 0;
  if (isfinite(a) && a >= 1e-7 && a < (double)kx_pow10[digits]) {
    uint64_t bits;
    memcpy(&bits, &a, sizeof bits); /* a >= 1e-7 is normal: 2^(e2-1) <= a < 2^e2 */
    int e2 = (int)((bits >> 52) & 0x7ff) - 1022;
    /* floor((e2 - 1)·log10 2) as 78913 / 2^18 (exact for these exponents; an arithmetic
     * shift floors negatives): exact or one low for x */
    x = ((e2 - 1) * 78913) >> 18;
    /* at most: one step up for the estimate, one for a carry to the next power of ten */
    for (int tries = 0; tries < 3 && !found; tries++) {
      int d = digits - 1 - x;
      if (d < 0 || d > 19)
        break; /* outside the exact core's reach */
      q = scaled_round(a, d);
      if (q >= kx_pow10[digits])
        x++;
      else if (q < kx_pow10[digits - 1])
        x--;
      else
        found = 1;
    }
  }
  if (!found || x < KX_SIG_MIN_EXP || x >= digits)
    return (size_t)snprintf(out, KX_FMT_SIG_MAX, "%.*g", digits, v);

  char dig[24];
  int nd = digits; /* 10^(digits-1) <= q < 10^digits */
  put_fixed_width(dig, q, digits);
  while (nd > 1 && dig[nd - 1] == '0') nd--; /* trailing zeros go, as %g drops them */
  char *p = out;
  if (signbit(v))
    *p++ = '-';
  if (x >= 0) {
    for (int i = 0; i <= x; i++) *p++ = i < nd ? dig[i] : '0';
    if (nd > x + 1) {
      *p++ = '.';
      memcpy(p, dig + x + 1, (size_t)(nd - x - 1));
      p += nd - x - 1;
    }
  } else {
    *p++ = '0';
    *p++ = '.';
    for (int i = 0; i < -x - 1; i++) *p++ = '0';
    memcpy(p, dig, (size_t)nd);
    p += nd;
  }
  *p = '\0';
  return (size_t)(p - out);
}

size_t kx_fmt_repr(double v, char *out) {
  char buf[64];
  /* correctly rounded to prec digits; the fewest that read back are the shortest. If prec
   * digits read back so do prec + 1 (the nearest of those is no farther), and 17 always do:
   * a binary search (5 tries where counting up took up to 17, for 1/30 say) */
  int lo = 1, hi = 17;
  while (lo < hi) {
    const int mid = (lo + hi) / 2;
    snprintf(buf, sizeof buf, "%.*e", mid - 1, v);
    if (strtod(buf, NULL) == v)
      hi = mid;
    else
      lo = mid + 1;
  }
  snprintf(buf, sizeof buf, "%.*e", hi - 1, v);

  /* split "-d.ddde±XX" into sign, digit string and decimal exponent */
  const char *s = buf;
  int neg = 0;
  if (*s == '-') {
    neg = 1;
    s++;
  }
  char dig[24];
  int nd = 0;
  for (; *s && *s != 'e'; s++)
    if (*s != '.')
      dig[nd++] = *s;
  int exp10 = (*s == 'e') ? atoi(s + 1) : 0;
  while (nd > 1 && dig[nd - 1] == '0') nd--; /* "1.0e+00" style trailing zeros */
  if (nd == 1 && dig[0] == '0')
    exp10 = 0;

  char *p = out;
  if (neg)
    *p++ = '-';
  int decpt = exp10 + 1; /* digits before the point */
  if (decpt > -4 && decpt <= 16) {
    if (decpt <= 0) {
      *p++ = '0';
      *p++ = '.';
      for (int i = 0; i < -decpt; i++) *p++ = '0';
      for (int i = 0; i < nd; i++) *p++ = dig[i];
    } else {
      for (int i = 0; i < decpt; i++) *p++ = i < nd ? dig[i] : '0';
      *p++ = '.';
      if (nd > decpt)
        for (int i = decpt; i < nd; i++) *p++ = dig[i];
      else
        *p++ = '0';
    }
  } else {
    *p++ = dig[0];
    if (nd > 1) {
      *p++ = '.';
      for (int i = 1; i < nd; i++) *p++ = dig[i];
    }
    p += sprintf(p, "e%c%02d", exp10 < 0 ? '-' : '+', abs(exp10));
  }
  *p = '\0';
  return (size_t)(p - out);
}

/* The text of q·10^-6 (q = v rounded to 6 decimals, v below 1e9) as repr prints that
 * double: below 1e9 six decimals need at most 16 digits, and the double nearest such a
 * decimal prints back as that decimal with its trailing zeros dropped (the doubles there are
 * closer than 1e-6 apart), so repr is the rounded digits themselves. out[0] is the sign's
 * place: p is out or out + 1. */
static inline size_t round6_text(uint64_t q, char *out, char *p) {
  if (q < 100) { /* below 1e-4: repr's exponent form, or zero */
    static const char tail[2][5] = {"e-06", "e-05"};
    if (q == 0) {
      memcpy(p, "0.0", 4);
      return (size_t)(p + 3 - out);
    }
    const int two = q >= 10;
    *p++ = (char)('0' + (two ? q / 10 : q));
    if (two && q % 10) {
      *p++ = '.';
      *p++ = (char)('0' + q % 10);
    }
    memcpy(p, tail[two], 5);
    return (size_t)(p + 4 - out);
  }
  const uint64_t ip = q / 1000000u;
  const uint32_t fr = (uint32_t)(q - ip * 1000000u);
  if (ip < 1000) { /* up to three integer digits in one store, no branch on their count */
    const uint32_t w = (uint32_t)ip, h = w / 100, nd = 1 + (w >= 10) + (w >= 100);
    uint32_t word = ('0' + h) | (uint32_t)digit_pair(w - h * 100) << 8;
    word >>= 8 * (3 - nd);
    memcpy(p, &word, 4);
    p += nd;
  } else {
    p = put_u64(p, ip);
  }
  if (fr == 0) {
    memcpy(p, ".0", 3);
    return (size_t)(p + 2 - out);
  }
  /* ".dddddd" in one 8-byte word (its last byte 0), the trailing zero digits counted on
   * the word: its top bytes that are '0' */
  const uint32_t a = fr / 10000, r = fr - a * 10000, b = r / 100;
  const uint64_t d = '.' | (uint64_t)digit_pair(a) << 8 | (uint64_t)digit_pair(b) << 24 |
                     (uint64_t)digit_pair(r - b * 100) << 40;
  const uint64_t v = (d ^ 0x0030303030303000ull) & 0x00ffffffffffff00ull; /* fr > 0: v != 0 */
  const int len = 8 - __builtin_clzll(v) / 8; /* '.' and the digits up to the last non-zero */
  memcpy(p, &d, 8);
  p[len] = '\0';
  return (size_t)(p + len - out);
}

/* The long way, from 1e9 up (and for what is not finite): printf's rounding, then repr. */
static size_t round6_long(double v, char *out) {
  char buf[KX_FMT_MAX];
  snprintf(buf, sizeof buf, "%.6f", v);
  return kx_fmt_repr(strtod(buf, NULL), out);
}

size_t kx_fmt_round6(double v, char *out) {
  const double a = fabs(v);
  if (!(a < 1e9))
    return round6_long(v, out);
  out[0] = '-';
  return round6_text(scaled_round(a, 6), out, out + (signbit(v) != 0));
}

/* "000" .. "999" as little-endian words (the fourth byte 0): a number's three integer
 * digits and its six decimals in three loads. */
#define KX_D3(a, b, c) ((uint32_t)('0' + a) | (uint32_t)('0' + b) << 8 | (uint32_t)('0' + c) << 16)
#define KX_D2(a, b)                                                                               \
  KX_D3(a, b, 0), KX_D3(a, b, 1), KX_D3(a, b, 2), KX_D3(a, b, 3), KX_D3(a, b, 4), KX_D3(a, b, 5), \
      KX_D3(a, b, 6), KX_D3(a, b, 7), KX_D3(a, b, 8), KX_D3(a, b, 9)
#define KX_D1(a)                                                                             \
  KX_D2(a, 0), KX_D2(a, 1), KX_D2(a, 2), KX_D2(a, 3), KX_D2(a, 4), KX_D2(a, 5), KX_D2(a, 6), \
      KX_D2(a, 7), KX_D2(a, 8), KX_D2(a, 9)
static const uint32_t kx_digit_triples[1000] = {KX_D1(0), KX_D1(1), KX_D1(2), KX_D1(3), KX_D1(4),
                                                KX_D1(5), KX_D1(6), KX_D1(7), KX_D1(8), KX_D1(9)};
#undef KX_D1
#undef KX_D2
#undef KX_D3

/* kx_fmt_round6f below 1000 (nearly every number of a BVH), inlined: the exact rounding of
 * kx_fmt_round6f, then from 1e-4 up the digits from three table words, the integer
 * digits' count and the trailing zeros without a branch (the text is only as long as the
 * dependency chain from v to its length: several numbers are then worked on at once).
 * Returns the length (no NUL; may write 6 bytes past it), or 0, writing nothing, from
 * 1000 up. */
static inline __attribute__((always_inline)) size_t round6f_fast(float v, char *out) {
  uint32_t bits;
  memcpy(&bits, &v, sizeof bits);
  const uint32_t be = (bits >> 23) & 0xffu;
  if (be > 136) /* from 2^10 up */
    return 0;
  uint64_t q = 0; /* below 2^-27 v rounds to zero */
  if (be >= 100) {
    const uint64_t n = (uint64_t)((bits & 0x7fffffu) | 0x800000u) * 1000000u;
    const int sh = 150 - (int)be; /* 14..50: v = m·2^-sh */
    /* round half to even: a remainder of exactly half carries only onto an odd quotient */
    q = (n + ((1ull << (sh - 1)) - 1) + ((n >> sh) & 1)) >> sh;
  }
  if (q >= 1000000000u)
    return 0;
  out[0] = '-';
  char *p = out + (bits >> 31);
  if (q < 100)
    return round6_text(q, out, p);
  const uint32_t q32 = (uint32_t)q, ip = q32 / 1000000u, fr = q32 - ip * 1000000u;
  const uint32_t hi = fr / 1000u, lo = fr - hi * 1000u;
  const uint32_t nd = 1 + (ip >= 10) + (ip >= 100);
  const uint32_t iw = kx_digit_triples[ip] >> (8 * (3 - nd));
  memcpy(p, &iw, 4);
  p += nd;
  /* ".dddddd" and the decimals' bytes that are not '0': the text ends after the last
   * (".0" when none is: then byte 1 counts, a '0') */
  const uint64_t d = '.' | (uint64_t)kx_digit_triples[hi] << 8 |
                     (uint64_t)kx_digit_triples[lo] << 32;
  const uint64_t nz = (d ^ 0x0030303030303000ull) & 0x00ffffffffffff00ull;
  memcpy(p, &d, 8);
  return (size_t)(p - out) + (size_t)(63 - __builtin_clzll(nz | 0x100)) / 8 + 1;
}

/* A float32 is m·2^e with a 24-bit m, so v·10^6 = m·10^6·2^e with m·10^6 < 2^44: the exact
 * scaled value, and its rounding (ties to even), in 64-bit integers. */
size_t kx_fmt_round6f(float v, char *out) {
  const size_t len = round6f_fast(v, out);
  if (len) {
    out[len] = '\0';
    return len;
  }
  uint32_t bits;
  memcpy(&bits, &v, sizeof bits);
  const uint32_t be = (bits >> 23) & 0xffu, frac = bits & 0x7fffffu;
  if (be >= 158) /* from 2^31 up (and inf, NaN): beyond 1e9 */
    return round6_long((double)v, out);
  const uint64_t m = be ? (frac | 0x800000u) : frac;
  const int e = (be ? (int)be : 1) - 150; /* v = m·2^e */
  const uint64_t n = m * 1000000u;
  uint64_t q;
  if (e >= 0) {
    q = n << e; /* e <= 7 here */
  } else if (e > -64) {
    const int sh = -e;
    const uint64_t rem = n & ((1ull << sh) - 1), half = 1ull << (sh - 1);
    q = n >> sh;
    q += (rem > half) | ((rem == half) & (q & 1));
  } else {
    q = 0; /* below 2^-40: rounds to zero */
  }
  if (q >= 1000000000000000ull) /* 1e9 (only reached from 2^30 up) */
    return round6_long((double)v, out);
  out[0] = '-';
  return round6_text(q, out, out + (bits >> 31));
}

size_t kx_fmt_round6f_3(const float *v, char *out) {
  char *p = out;
  for (int c = 0; c < 3; c++) {
    size_t len = round6f_fast(v[c], p);
    p += len ? len : kx_fmt_round6f(v[c], p);
    *p++ = ' ';
  }
  return (size_t)(p - out);
}

#if defined(__x86_64__) || defined(__i386__)
/* numfmt_avx512.c: the batches of 16 from v[0] on that it can format into *out, up to the
 * first it cannot (a value from 1000 up, inf, NaN); returns how many numbers it did */
size_t kx_fmt_round6f_n_avx512(const float *v, size_t n, char **out);
#define KX_FMT_AVX512 1
#endif

/* v[0, n) by round6f_fast, or kx_fmt_round6f where it cannot: the end, or NULL at a value
 * that is not finite */
static char *round6f_list(const float *v, size_t n, char *p) {
  for (size_t i = 0; i < n; i++) {
    size_t len = round6f_fast(v[i], p);
    if (!len && !isfinite(v[i]))
      return NULL;
    p += len ? len : kx_fmt_round6f(v[i], p);
    *p++ = ' ';
  }
  return p;
}

size_t kx_fmt_round6f_n(const float *v, size_t n, char *out) {
  char *p = out;
#ifdef KX_FMT_AVX512
  if (kx_simd_avx512()) {
    for (size_t i = 0; i < n;) {
      i += kx_fmt_round6f_n_avx512(v + i, n - i, &p);
      const size_t m = n - i < 16 ? n - i : 16; /* the batch it could not do */
      if (m > 0 && (p = round6f_list(v + i, m, p)) == NULL)
        return 0;
      i += m;
    }
    return (size_t)(p - out);
  }
#endif
  p = round6f_list(v, n, p);
  return p ? (size_t)(p - out) : 0;
}
