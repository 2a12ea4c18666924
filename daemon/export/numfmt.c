/* Exact fixed-point formatting: v = m·2^e with a 53-bit m, so v·10^d = m·10^d·2^e is an
 * integer (< 2^83) shifted right; the remainder decides the rounding (ties to even, as
 * glibc's printf and Python do). Values too large for 64-bit digits take snprintf. */
#include "numfmt.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const uint64_t kx_pow10[10] = {1ull,      10ull,      100ull,      1000ull,
                                      10000ull,  100000ull,  1000000ull,  10000000ull,
                                      100000000ull, 1000000000ull};

size_t kx_fmt_fixed(double v, int decimals, char *out) {
  if (decimals < 0) decimals = 0;
  if (decimals > 9) decimals = 9;
  double a = fabs(v);
  /* the scaled value must fit a uint64 (with margin for the rounding carry) */
  if (!(a < 9.0e18 / (double)kx_pow10[decimals]))
    return (size_t)snprintf(out, KX_FMT_MAX, "%.*f", decimals, v);

  char *p = out;
  if (signbit(v)) *p++ = '-';
  uint64_t q = 0;
  if (a != 0.0) {
    int e;
    double fr = frexp(a, &e);                /* a = fr·2^e, fr in [0.5, 1) */
    uint64_t m = (uint64_t)ldexp(fr, 53);    /* exact: 53 significant bits */
    e -= 53;
    unsigned __int128 n = (unsigned __int128)m * kx_pow10[decimals];
    if (e >= 0) {
      q = (uint64_t)(n << e);
    } else if (-e < 127) {
      int sh = -e;
      unsigned __int128 one = 1;
      unsigned __int128 rem = n & ((one << sh) - 1);
      unsigned __int128 half = one << (sh - 1);
      q = (uint64_t)(n >> sh);
      if (rem > half || (rem == half && (q & 1))) q++;
    } /* else: below 2^-74, rounds to zero */
  }
  char digits[24];
  int nd = 0;
  do {
    digits[nd++] = (char)('0' + q % 10);
    q /= 10;
  } while (q);
  while (nd < decimals + 1) digits[nd++] = '0';
  for (int i = nd - 1; i >= decimals; i--) *p++ = digits[i];
  if (decimals > 0) {
    *p++ = '.';
    for (int i = decimals - 1; i >= 0; i--) *p++ = digits[i];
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
