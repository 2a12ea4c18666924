/* numfmt.c, the exporters' number formatting: fixed decimals (BVH), shortest round trip
 * (repr, BVH's header), and significant digits (the CSV; against glibc's printf, and
 * round-tripping every float32 it prints). */
#include <float.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "export/numfmt.h"


static void check_fixed(double v, const char *want) {
  char got[KX_FMT_MAX];
  size_t n = kx_fmt_fixed(v, 6, got);
  assert_int_equal(n, strlen(got));
  if (strcmp(got, want) != 0)
    fail_msg("kx_fmt_fixed(%.17g) = \"%s\", want \"%s\"", v, got, want);
}

static void test_fixed_cases(void **state) {
  (void)state;
  check_fixed(0.0, "0.000000");
  check_fixed(-0.0, "-0.000000"); /* sign kept, as printf and Python print it */
  check_fixed(-0.0000004, "-0.000000");
  check_fixed(0.0000005, "0.000000"); /* the double is just below 5e-7 */
  check_fixed(0.00000051, "0.000001");
  check_fixed(123.4567894, "123.456789");
  check_fixed(123.4567896, "123.456790");
  check_fixed(-1e-7, "-0.000000");
  check_fixed(0.0078125, "0.007812"); /* exact tie: to even */
  check_fixed(0.0234375, "0.023438"); /* exact tie: to even */
  check_fixed(-0.0234375, "-0.023438");
  check_fixed(0.9999995, "1.000000");  /* the double is just above the tie */
  check_fixed(0.99999951, "1.000000"); /* carry into the integer part */
  check_fixed(100.0, "100.000000");
  check_fixed(-98.278022, "-98.278022");
  check_fixed(1e12, "1000000000000.000000");
  check_fixed(-123456789012.5, "-123456789012.500000");
  check_fixed(9007199254740993.0, "9007199254740992.000000"); /* past 2^53 */
}

static void test_fixed_large_and_tiny(void **state) {
  (void)state;
  const double vals[] = {1e300,
                         -1e300,
                         1.7976931348623157e308,
                         5e-324,
                         -5e-324,
                         1e19,
                         9e12,
                         4.9406564584124654e-300,
                         2.2250738585072014e-308};
  for (size_t i = 0; i < sizeof vals / sizeof vals[0]; i++) {
    char got[KX_FMT_MAX], want[KX_FMT_MAX];
    kx_fmt_fixed(vals[i], 6, got);
    snprintf(want, sizeof want, "%.6f", vals[i]);
    assert_string_equal(got, want);
  }
}

static uint64_t splitmix_next(uint64_t *s) { /* splitmix64 */
  uint64_t z = (*s += 0x9e3779b97f4a7c15ull);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

/* Byte-identical to glibc's exact "%.Nf" over many magnitudes, exact ties included. */
static void test_fixed_matches_printf(void **state) {
  (void)state;
  uint64_t seed = 12345;
  for (int i = 0; i < 400000; i++) {
    uint64_t r = splitmix_next(&seed);
    double v;
    switch (i % 4) {
    case 0: /* uniform in ±1000 */
      v = ((double)(r >> 11) / 9007199254740992.0 - 0.5) * 2000.0;
      break;
    case 1: /* random exponent 1e-12 .. 1e15 */
      v = ldexp((double)(r >> 11) / 9007199254740992.0 + 0.5, (int)(r % 90) - 40);
      if (r & 1)
        v = -v;
      break;
    case 2: /* dyadic values: exact ties at 6 decimals are common */
      v = ldexp((double)(int64_t)(r % 4000000) - 2000000.0, -(int)(r % 20));
      break;
    default: /* near multiples of 5e-7 */
      v = ((double)(int64_t)(r % 2000000) - 1000000.0) * 5e-7;
      break;
    }
    int dec = (i % 7 == 0) ? (int)(r % 10) : 6;
    char got[KX_FMT_MAX], want[KX_FMT_MAX];
    kx_fmt_fixed(v, dec, got);
    snprintf(want, sizeof want, "%.*f", dec, v);
    if (strcmp(got, want) != 0)
      fail_msg("%.17g with %d decimals: \"%s\", printf \"%s\"", v, dec, got, want);
  }
}

/* The fast path's edges: a·10^d near 2^52 (where it hands over to the exact core), exact
 * ties n + 1/2 and their neighbours one ulp away at every magnitude, every decimals. */
static void test_fixed_fast_path_edges(void **state) {
  (void)state;
  uint64_t seed = 777;
  for (int i = 0; i < 200000; i++) {
    uint64_t r = splitmix_next(&seed);
    int dec = (int)(r % 10);
    double scale = 1.0;
    for (int k = 0; k < dec; k++) scale *= 10.0;
    /* n + 1/2 over 10^dec with n up to 2^53, then nudged by -2..2 ulps */
    double top = ldexp(1.0, 1 + (int)((r >> 8) % 53));
    double n = floor((double)(r >> 11) / 9007199254740992.0 * top);
    double v = (n + 0.5) / scale;
    int nudge = (int)((r >> 4) % 5) - 2;
    for (; nudge > 0; nudge--) v = nextafter(v, INFINITY);
    for (; nudge < 0; nudge++) v = nextafter(v, 0.0);
    if (r & 1)
      v = -v;
    char got[KX_FMT_MAX], want[KX_FMT_MAX];
    kx_fmt_fixed(v, dec, got);
    snprintf(want, sizeof want, "%.*f", dec, v);
    if (strcmp(got, want) != 0)
      fail_msg("%.17g with %d decimals: \"%s\", printf \"%s\"", v, dec, got, want);
  }
  /* around 2^52 / 10^6 exactly */
  double b = ldexp(1.0, 52) / 1e6;
  double v = b;
  for (int k = 0; k < 64; k++) v = nextafter(v, 0.0);
  for (int k = 0; k < 128; k++, v = nextafter(v, INFINITY)) {
    char got[KX_FMT_MAX], want[KX_FMT_MAX];
    kx_fmt_fixed(v, 6, got);
    snprintf(want, sizeof want, "%.6f", v);
    assert_string_equal(got, want);
  }
}

static void check_repr(double v, const char *want) {
  char got[KX_FMT_MAX];
  size_t n = kx_fmt_repr(v, got);
  assert_int_equal(n, strlen(got));
  if (strcmp(got, want) != 0)
    fail_msg("kx_fmt_repr(%.17g) = \"%s\", want \"%s\"", v, got, want);
}

/* The wanted strings are Python's repr of the same doubles. */
static void test_repr(void **state) {
  (void)state;
  check_repr(1.0 / 30.0, "0.03333333333333333");
  check_repr(1.0 / 24.0, "0.041666666666666664");
  check_repr(1.0 / 60.0, "0.016666666666666666");
  check_repr(1.0 / 120.0, "0.008333333333333333");
  check_repr(1.0 / 29.97, "0.033366700033366704");
  check_repr(1.0 / 25.0, "0.04");
  check_repr(0.5, "0.5");
  check_repr(1.0, "1.0");
  check_repr(30.0, "30.0");
  check_repr(-2.5, "-2.5");
  check_repr(0.0001, "0.0001");
  check_repr(1e-5, "1e-05");
  check_repr(1.0 / 3e5, "3.3333333333333333e-06");
  check_repr(1e15, "1000000000000000.0");
  check_repr(1e16, "1e+16");
  check_repr(1.5e16, "1.5e+16");
  check_repr(0.1, "0.1");
  check_repr(0.0, "0.0");
  check_repr(-0.0, "-0.0");
}

static uint64_t xorshift_next(uint64_t *s) {
  *s ^= *s << 13;
  *s ^= *s >> 7;
  *s ^= *s << 17;
  return *s;
}

static int significant_digits(const char *s) {
  int n = 0, started = 0;
  for (const char *p = s; *p && *p != 'e'; p++) {
    if (*p < '0' || *p > '9')
      continue;
    if (*p != '0')
      started = 1;
    if (started)
      n++;
  }
  return n;
}

/* The significant digits of a number's text, trailing zeros dropped ("0.0012300" -> "123"). */
static void digit_string(const char *s, char *out, size_t cap) {
  size_t n = 0;
  int started = 0;
  for (const char *p = s; *p && *p != 'e' && n + 1 < cap; p++) {
    if (*p < '0' || *p > '9')
      continue;
    if (*p != '0')
      started = 1;
    if (started)
      out[n++] = *p;
  }
  while (n > 1 && out[n - 1] == '0') n--;
  out[n] = '\0';
}

/* kx_fmt_sig(v, digits) against glibc's "%.<digits>g": the same text where %g prints fixed
 * notation, else the same significant digits (we print 1e-7..1e-4 in fixed notation). */
static void check_vs_printf(double v, int digits) {
  char got[KX_FMT_SIG_MAX], want[64];
  kx_fmt_sig(v, digits, got);
  snprintf(want, sizeof want, "%.*g", digits, v);
  if (!strchr(want, 'e')) {
    if (strcmp(got, want) != 0)
      fail_msg("%.17g to %d digits: '%s', printf '%s'", v, digits, got, want);
    return;
  }
  char dg[64], dw[64];
  digit_string(got, dg, sizeof dg);
  digit_string(want, dw, sizeof dw);
  if (strcmp(dg, dw) != 0 || strtod(got, NULL) != strtod(want, NULL))
    fail_msg("%.17g to %d digits: '%s', printf '%s'", v, digits, got, want);
}

static void check_fmt(float v) {
  char buf[KX_FMT_SIG_MAX];
  size_t n = kx_fmt_sig(v, 9, buf);
  assert_int_equal(n, strlen(buf));
  assert_true(n < KX_FMT_SIG_MAX);
  float back = strtof(buf, NULL);
  if (memcmp(&back, &v, sizeof v) != 0)
    fail_msg("%.9g printed as '%s' reads back as %.9g", (double)v, buf, (double)back);
  /* trailing zeros may be written for integers (e.g. 120000000), not counted */
  if (strchr(buf, '.') && significant_digits(buf) > 9)
    fail_msg("%.9g printed as '%s': more than 9 significant digits", (double)v, buf);
  check_vs_printf((double)v, 9);
}
static void test_float_format(void **state) {
  (void)state;
  char buf[KX_FMT_SIG_MAX];
  kx_fmt_sig(0.0f, 9, buf);
  assert_string_equal(buf, "0");
  kx_fmt_sig(-0.0f, 9, buf);
  assert_string_equal(buf, "-0");
  kx_fmt_sig(1.0f, 9, buf);
  assert_string_equal(buf, "1");
  kx_fmt_sig(-2.5f, 9, buf);
  assert_string_equal(buf, "-2.5");
  kx_fmt_sig(0.1f, 9, buf);
  assert_string_equal(buf, "0.100000001");
  kx_fmt_sig(0.785094857f, 9, buf);
  assert_string_equal(buf, "0.785094857");
  kx_fmt_sig(123.25f, 9, buf);
  assert_string_equal(buf, "123.25");
  kx_fmt_sig(1e-3f, 9, buf);
  assert_string_equal(buf, "0.00100000005");

  /* exact ties at the 10th digit round to even, as printf does: 1 + 1/512 = 1.001953125 */
  kx_fmt_sig(1.001953125f, 9, buf);
  assert_string_equal(buf, "1.00195312");
  kx_fmt_sig(1.005859375f, 9, buf);
  assert_string_equal(buf, "1.00585938");
  kx_fmt_sig(-2.001953125f, 9, buf);
  assert_string_equal(buf, "-2.00195312");

  /* decimal powers and their float neighbours, both signs, across the fast path's edges */
  for (int e = -45; e <= 38; e++) {
    float p = (float)pow(10.0, e);
    float lo = nextafterf(p, 0.0f), hi = nextafterf(p, INFINITY);
    float vs[] = {p, lo, hi, nextafterf(lo, 0.0f), nextafterf(hi, INFINITY)};
    for (size_t i = 0; i < 5; i++) {
      if (!isfinite(vs[i]))
        continue;
      check_fmt(vs[i]);
      check_fmt(-vs[i]);
    }
  }
  float special[] = {FLT_MIN, FLT_MAX,       FLT_TRUE_MIN, 9.99999999e8f, 999999936.0f, 1e9f,
                     1e-7f,   9.9999997e-8f, (float)M_PI,  16777216.0f,   16777217.0f,  0.5f};
  for (size_t i = 0; i < sizeof special / sizeof special[0]; i++) {
    check_fmt(special[i]);
    check_fmt(-special[i]);
  }
  /* random bit patterns over the whole range, and dense in the ranges a CSV uses */
  uint64_t s = 0x9e3779b97f4a7c15ull;
  for (int i = 0; i < 2000000; i++) {
    uint32_t bits = (uint32_t)xorshift_next(&s);
    float v;
    memcpy(&v, &bits, sizeof v);
    if (!isfinite(v))
      continue;
    check_fmt(v);
    float w = (float)((double)(xorshift_next(&s) >> 11) / 9007199254740992.0 * 8.0 - 4.0);
    check_fmt(w);
  }
}

/* Other digit counts on doubles, dyadic values (exact ties) included. */
static void test_sig_digits_match_printf(void **state) {
  (void)state;
  uint64_t s = 0x2545f4914f6cdd1dull;
  for (int i = 0; i < 300000; i++) {
    uint64_t r = xorshift_next(&s);
    int digits = 1 + (int)(r % 17);
    double v;
    switch (i % 3) {
    case 0:
      v = ldexp((double)(r >> 11) / 9007199254740992.0 + 0.5, (int)(r % 100) - 50);
      break;
    case 1:
      v = ldexp((double)(int64_t)(r >> 40) - 8388608.0, -(int)(r % 24));
      break;
    default:
      v = ((double)(r >> 11) / 9007199254740992.0 - 0.5) * 2000.0;
      break;
    }
    check_vs_printf(v, digits);
  }
  char buf[KX_FMT_SIG_MAX];
  kx_fmt_sig(0.125, 2, buf);
  assert_string_equal(buf, "0.12"); /* tie to even */
  kx_fmt_sig(0.375, 2, buf);
  assert_string_equal(buf, "0.38");
  kx_fmt_sig(99.96, 3, buf);
  assert_string_equal(buf, "100"); /* carry into a new digit */
  kx_fmt_sig(999.6, 3, buf);
  assert_string_equal(buf, "1e+03"); /* carried past 10^digits: printf's form */
  kx_fmt_sig(0.00001234, 3, buf);
  assert_string_equal(buf, "0.0000123");
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_fixed_cases),
      cmocka_unit_test(test_fixed_large_and_tiny),
      cmocka_unit_test(test_fixed_matches_printf),
      cmocka_unit_test(test_fixed_fast_path_edges),
      cmocka_unit_test(test_repr),
      cmocka_unit_test(test_float_format),
      cmocka_unit_test(test_sig_digits_match_printf),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
