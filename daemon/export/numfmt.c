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
#include "numfmt.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const uint64_t kx_pow10[20] = {
    1ull,           10ull,           100ull,           1000ull,           10000ull,
    100000ull,      1000000ull,      10000000ull,      100000000ull,      1000000000ull,
    10000000000ull, 100000000000ull, 1000000000000ull, 10000000000000ull, 100000000000000ull,
    1000000000000000ull, 10000000000000000ull, 100000000000000000ull,
    1000000000000000000ull, 10000000000000000000ull};

static const char kx_digit_pairs[201] =
    "00010203040506070809101112131415161718192021222324252627282930313233343536373839"
    "40414243444546474849505152535455565758596061626364656667686970717273747576777879"
    "8081828384858687888990919293949596979899";

/* The exact core: a·10^d rounded to an integer, ties to even, for finite a >= 0 and
 * 0 <= d <= 19. The caller keeps a·10^d below 2^64 (m·10^d < 2^117 always fits). */
static uint64_t scaled_round_exact(double a, int d) {
  if (a == 0.0) return 0;
  int e;
  double fr = frexp(a, &e);             /* a = fr·2^e, fr in [0.5, 1) */
  uint64_t m = (uint64_t)ldexp(fr, 53); /* exact: 53 significant bits */
  e -= 53;
  unsigned __int128 n = (unsigned __int128)m * kx_pow10[d];
  if (e >= 0) return (uint64_t)(n << e);
  if (-e >= 127) return 0; /* below 2^-74·10^-d: rounds to zero */
  int sh = -e;
  unsigned __int128 one = 1;
  unsigned __int128 rem = n & ((one << sh) - 1);
  unsigned __int128 half = one << (sh - 1);
  uint64_t q = (uint64_t)(n >> sh);
  if (rem > half || (rem == half && (q & 1))) q++;
  return q;
}

/* The same integer for a·10^d < 2^52 and d <= 11, in a few flops. p - n is exact (n is
 * p's integer part), (p - n) - 1/2 is exact where it matters (p - n in [1/4, 1], Sterbenz),
 * and adding the exact error err keeps the sign of the exact a·10^d - n - 1/2. */
static inline uint64_t scaled_round(double a, int d) {
  const double s = (double)kx_pow10[d];
  double p = a * s;
  if (!(d <= 11 && p < 0x1p52)) return scaled_round_exact(a, d);
  double c = a * 134217729.0; /* Veltkamp split: a = ah + al, 26 bits each */
  double ah = c - (c - a), al = a - ah;
  double err = (ah * s - p) + al * s; /* a·s - p, exactly (ah·s, al·s are exact) */
  uint64_t q = (uint64_t)p; /* p >= 0: truncation is floor */
  double side = ((p - (double)q) - 0.5) + err;
  if (side > 0.0 || (side == 0.0 && (q & 1))) q++;
  return q;
}

/* q's decimal digits at out, most significant first, left-padded with zeros to at least
 * `min` (<= 20). Returns the count. */
static int u64_digits(uint64_t q, int min, char *out) {
  char rev[24];
  char *e = rev + sizeof rev, *p = e;
  while (q >= 100) {
    uint64_t h = q / 100;
    p -= 2;
    memcpy(p, kx_digit_pairs + 2 * (q - h * 100), 2);
    q = h;
  }
  if (q >= 10) {
    p -= 2;
    memcpy(p, kx_digit_pairs + 2 * q, 2);
  } else {
    *--p = (char)('0' + q);
  }
  while (e - p < min) *--p = '0';
  int nd = (int)(e - p);
  memcpy(out, p, (size_t)nd);
  return nd;
}

size_t kx_fmt_fixed(double v, int decimals, char *out) {
  if (decimals < 0) decimals = 0;
  if (decimals > 9) decimals = 9;
  double a = fabs(v);
  /* the scaled value must fit a uint64 (with margin for the rounding carry) */
  if (!(a < 9.0e18 / (double)kx_pow10[decimals]))
    return (size_t)snprintf(out, KX_FMT_MAX, "%.*f", decimals, v);

  char *p = out;
  if (signbit(v)) *p++ = '-';
  char digits[24];
  int nd = u64_digits(scaled_round(a, decimals), decimals + 1, digits);
  memcpy(p, digits, (size_t)(nd - decimals));
  p += nd - decimals;
  if (decimals > 0) {
    *p++ = '.';
    memcpy(p, digits + nd - decimals, (size_t)decimals);
    p += decimals;
  }
  *p = '\0';
  return (size_t)(p - out);
}

/* Fixed notation from 10^KX_SIG_MIN_EXP up; below, and from 10^digits up, printf's %g. */
#define KX_SIG_MIN_EXP (-7)

size_t kx_fmt_sig(double v, int digits, char *out) {
  if (digits < 1) digits = 1;
  if (digits > 17) digits = 17;
  double a = fabs(v);
  if (a == 0.0) {
    char *p = out;
    if (signbit(v)) *p++ = '-';
    *p++ = '0';
    *p = '\0';
    return (size_t)(p - out);
  }
  /* x = the decimal exponent after rounding, as %e would print it: 10^x <= |v'| < 10^(x+1) */
  int x = 0, found = 0;
  uint64_t q = 0;
  if (isfinite(a) && a >= 1e-7 && a < (double)kx_pow10[digits]) {
    int e2;
    frexp(a, &e2); /* 2^(e2-1) <= a < 2^e2 */
    x = (int)floor((double)(e2 - 1) * 0.30102999566398120); /* exact or one low */
    /* at most: one step up for the estimate, one for a carry to the next power of ten */
    for (int tries = 0; tries < 3 && !found; tries++) {
      int d = digits - 1 - x;
      if (d < 0 || d > 19) break; /* outside the exact core's reach */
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
  int nd = u64_digits(q, digits, dig);
  while (nd > 1 && dig[nd - 1] == '0') nd--; /* trailing zeros go, as %g drops them */
  char *p = out;
  if (signbit(v)) *p++ = '-';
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
  int prec = 1;
  /* correctly rounded to prec digits; the first that reads back is the shortest */
  for (; prec < 17; prec++) {
    snprintf(buf, sizeof buf, "%.*e", prec - 1, v);
    if (strtod(buf, NULL) == v) break;
  }
  if (prec == 17) snprintf(buf, sizeof buf, "%.16e", v);

  /* split "-d.ddde±XX" into sign, digit string and decimal exponent */
  const char *s = buf;
  int neg = 0;
  if (*s == '-') { neg = 1; s++; }
  char dig[24];
  int nd = 0;
  for (; *s && *s != 'e'; s++)
    if (*s != '.') dig[nd++] = *s;
  int exp10 = (*s == 'e') ? atoi(s + 1) : 0;
  while (nd > 1 && dig[nd - 1] == '0') nd--; /* "1.0e+00" style trailing zeros */
  if (nd == 1 && dig[0] == '0') exp10 = 0;

  char *p = out;
  if (neg) *p++ = '-';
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
