/* kx_fmt_round6, the number text of Kimodo's BVH (Python's repr(round(v, 6))): fixed cases
 * taken from Python, and the fast path against the long way (printf's "%.6f", strtod, the
 * shortest repr) on a million float32 values of every magnitude. Run as
 * `test_numfmt_round6 --round6`, it formats the float32 values (hex bit patterns, one a line) read
 * from stdin, one a line: tests/integration/test_numfmt.py compares those with Python. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>
#include <math.h>

#include "export/numfmt.h"
#include "motion/simd.h"

typedef struct {
  double v;
  const char *want;
} fmt_case;

/* repr(round(v, 6)) printed by Python 3.11 for these doubles (most are float32 values) */
static const fmt_case cases[] = {
    {0.0, "0.0"},
    {-0.0, "-0.0"},
    {9.999999974752427e-07, "1e-06"},
    {-9.999999974752427e-07, "-1e-06"},
    {4.999999987376214e-07, "0.0"},
    {-4.999999987376214e-07, "-0.0"},
    {1.500000053056283e-06, "2e-06"},
    {0.0078125, "0.007812"}, /* an exact tie: to even */
    {1.249999968422344e-05, "1.2e-05"},
    {9.999999747378752e-06, "1e-05"},
    {9.999999747378752e-05, "0.0001"},
    {9.899999713525176e-05, "9.9e-05"},
    {9.950000094249845e-05, "0.0001"},
    {5.633289813995361, "5.63329"},
    {100.0, "100.0"},
    {-163.27789306640625, "-163.277893"},
    {180.0, "180.0"},
    {-180.0, "-180.0"},
    {0.03333333507180214, "0.033333"},
    {26.313085556030273, "26.313086"},
    {123456792.0, "123456792.0"},
    {1000000000.0, "1000000000.0"},
    {-1000000000.0, "-1000000000.0"},
    {1.5000000408846336e+16, "1.5000000408846336e+16"},
    {3.4028234663852886e+38, "3.4028234663852886e+38"},
    {1.401298464324817e-45, "0.0"},
    {0.10000000149011612, "0.1"},
    {0.1234565, "0.123456"},
    {2.0000005, "2.000001"},
    {9.999999999999999e-05, "0.0001"},
    {99.9999995, "100.0"},
    {1.5e-06, "2e-06"},
    {4503599627.370497, "4503599627.370497"},
    {1000000000000000.2, "1000000000000000.2"},
    {7.62939453125e-06, "8e-06"},
};

static void check_one(double v, const char *want) {
  char got[KX_FMT_MAX];
  size_t n = kx_fmt_round6(v, got);
  if (strcmp(got, want) != 0 || n != strlen(want))
    fail_msg("kx_fmt_round6(%.17g) = \"%s\" (%zu), want \"%s\"", v, got, n, want);
}

static void test_python_cases(void **state) {
  (void)state;
  for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) check_one(cases[i].v, cases[i].want);
}

static uint64_t rng = 0x9E3779B97F4A7C15ull;
static uint32_t next32(void) { /* xorshift64 */
  rng ^= rng << 13, rng ^= rng >> 7, rng ^= rng << 17;
  return (uint32_t)(rng >> 32);
}

/* Python's rule the long way: the decimal rounded exactly (glibc's printf, ties to even,
 * as Python's round), read back to the nearest double, its shortest repr. */
static void slow_round6(double v, char *out) {
  char buf[KX_FMT_MAX];
  snprintf(buf, sizeof buf, "%.6f", v);
  kx_fmt_repr(strtod(buf, NULL), out);
}

static void test_fast_path_matches_long_way(void **state) {
  (void)state;
  char want[KX_FMT_MAX];
  for (int i = 0; i < 1000000; i++) {
    /* float32 of every exponent from 2^-30 to 2^40, half of them below 1000 (angles) */
    uint32_t r = next32(), e = i % 2 ? 97 + r % 70 : 97 + r % 40;
    uint32_t bits = (r & 0x80000000u) | (e << 23) | (next32() & 0x7fffffu);
    float f;
    memcpy(&f, &bits, sizeof f);
    slow_round6(f, want);
    check_one(f, want);
  }
}

/* kx_fmt_round6f, the float32 formatter, and kx_fmt_round6f_3 give kx_fmt_round6's bytes,
 * and the long way's (snprintf), for every exponent a float32 has: subnormals, around 1e9
 * and 2^31, up to FLT_MAX, both signs; plus every float32 of a few narrow ranges bit by bit
 * (the ties of 2^-7 steps, values next to x.xxxxxx5 and 1e-4, the inlined path's ends). */
static void check_f(float f) {
  char want[KX_FMT_MAX], got[KX_FMT_MAX], dbl[KX_FMT_MAX];
  slow_round6(f, want);
  size_t n = kx_fmt_round6f(f, got);
  kx_fmt_round6(f, dbl);
  if (strcmp(got, want) != 0 || n != strlen(want) || strcmp(dbl, want) != 0)
    fail_msg("kx_fmt_round6f(%a) = \"%s\" (%zu), want \"%s\"", (double)f, got, n, want);
  /* kx_fmt_round6f_3: the three texts, each and a space */
  const float three[3] = {f, -f, f * 0.37f};
  char t3[3 * KX_FMT_MAX], each[3 * KX_FMT_MAX];
  size_t len = 0;
  for (int c = 0; c < 3; c++) {
    len += kx_fmt_round6f(three[c], each + len);
    each[len++] = ' ';
  }
  size_t n3 = kx_fmt_round6f_3(three, t3);
  if (n3 != len || memcmp(t3, each, len) != 0)
    fail_msg("kx_fmt_round6f_3(%a, %a, %a) = \"%.*s\", want \"%.*s\"", (double)three[0],
             (double)three[1], (double)three[2], (int)n3, t3, (int)len, each);
}

static void test_float_path_matches_long_way(void **state) {
  (void)state;
  for (int i = 0; i < 1000000; i++) {
    uint32_t r = next32(), e = i % 4 == 0 ? r % 255 : i % 4 == 1 ? 97 + r % 70 : 110 + r % 25;
    uint32_t bits = (r & 0x80000000u) | (e << 23) | (next32() & 0x7fffffu);
    float f;
    memcpy(&f, &bits, sizeof f);
    check_f(f);
  }
  /* the ends of the inlined path too: 2^-27, 2^-14, 9.99999, 99.99999, 1000, 2^10 */
  static const float starts[] = {0.0078125f, 1e-4f,    9.5e-7f,      0x1p-27f,   0x1p-14f,
                                 0.5f,       9.99999f, 99.99999f,    179.99998f, 999.999f,
                                 0x1p10f,    1e9f,     2147483520.0f};
  for (size_t k = 0; k < sizeof starts / sizeof starts[0]; k++) {
    float f = starts[k];
    for (int i = 0; i < 20000; i++) {
      check_f(f);
      check_f(-f);
      f = nextafterf(f, INFINITY);
    }
  }
  check_f(0.0f);
  check_f(-0.0f);
  check_f(3.4028234663852886e+38f);
  check_f(1.401298464324817e-45f);
}

/* kx_fmt_round6f_n (16 numbers a step with AVX-512) against kx_fmt_round6f number by number:
 * lists of every length up to 40 (whole batches and tails) walking up from each end of the
 * vector path (1e-6 and its tie, 1e-5, 1e-4, 1, 10, 100, 1000, 2^10, where the rounding
 * carries into the next digit), with the values the vector path hands to the scalar code
 * (from 1000 up, inf, NaN, subnormals) mixed in; nothing written past its room. */
static void check_list(const float *v, size_t n) {
  char got[40 * 24 + KX_FMT_N_SLACK + 16], want[40 * KX_FMT_MAX];
  size_t len = 0;
  for (size_t i = 0; i < n; i++) {
    len += kx_fmt_round6f(v[i], want + len);
    want[len++] = ' ';
  }
  memset(got, 0x5a, sizeof got);
  const size_t room = len + KX_FMT_N_SLACK; /* len < 40 · 24 here */
  size_t got_len = kx_fmt_round6f_n(v, n, got);
  int finite = 1;
  for (size_t i = 0; i < n; i++) finite &= isfinite(v[i]) != 0;
  if (!finite) { /* 0: the caller's error */
    if (got_len != 0)
      fail_msg("kx_fmt_round6f_n of %zu from %a (%s): %zu for a value not finite", n, (double)v[0],
               kx_simd_path(), got_len);
    return;
  }
  if (got_len != len || memcmp(got, want, len) != 0)
    fail_msg("kx_fmt_round6f_n of %zu from %a (%s): \"%.*s\", want \"%.*s\"", n, (double)v[0],
             kx_simd_path(), (int)got_len, got, (int)len, want);
  for (size_t i = room; i < sizeof got; i++)
    if (got[i] != 0x5a)
      fail_msg("kx_fmt_round6f_n of %zu from %a wrote byte %zu, past its room", n, (double)v[0], i);
}

static void list_walks(void) {
  static const float starts[] = {0.0f,       4.9999e-7f, 9.99999e-7f, 9.9999e-6f,
                                 9.9995e-5f, 0.99999f,   9.999995f,   99.999995f,
                                 999.99994f, 1000.0f,    0x1p10f,     0x1p-27f,
                                 0.0078125f, 179.99998f, 0x1p-149f,   5.63329e-3f};
  float v[40];
  for (size_t k = 0; k < sizeof starts / sizeof starts[0]; k++) {
    float f = starts[k];
    for (int step = 0; step < 4000; step++) {
      const size_t n = 1 + (size_t)step % 40;
      for (size_t i = 0; i < n; i++) {
        v[i] = i % 3 == 1 ? -f : f;
        f = nextafterf(f, INFINITY);
      }
      if (step % 7 == 3) /* a value for the scalar code in the batch */
        v[(size_t)step % n] = step % 21 == 3 ? NAN : step % 21 == 10 ? -INFINITY : 1234.5678f;
      check_list(v, n);
    }
  }
  for (int i = 0; i < 200000; i++) { /* random float32 of the angles' and positions' range */
    const size_t n = 1 + (size_t)i % 40;
    for (size_t j = 0; j < n; j++) {
      uint32_t r = next32(), bits = (r & 0x80000000u) | ((90 + r % 48) << 23) | (next32() >> 9);
      memcpy(v + j, &bits, sizeof bits);
    }
    check_list(v, n);
  }
}

static void test_list_paths(void **state) {
  (void)state;
  print_message("kx_fmt_round6f_n on the %s path\n", kx_simd_path());
  list_walks();
  kx_simd_force(KX_SIMD_AVX); /* the loop of CPUs without AVX-512 */
  list_walks();
  kx_simd_force(KX_SIMD_AUTO);
}

/* The filter: hex float32 bit patterns in, repr(round(v, 6)) out. */
static int filter(void) {
  char line[64], out[KX_FMT_MAX];
  while (fgets(line, sizeof line, stdin)) {
    uint32_t bits = (uint32_t)strtoul(line, NULL, 16);
    float f;
    memcpy(&f, &bits, sizeof f);
    if (!isfinite(f)) {
      puts("nonfinite");
      continue;
    }
    kx_fmt_round6(f, out);
    puts(out);
  }
  return 0;
}

int main(int argc, char **argv) {
  if (argc > 1 && strcmp(argv[1], "--round6") == 0)
    return filter();
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_python_cases),
      cmocka_unit_test(test_fast_path_matches_long_way),
      cmocka_unit_test(test_float_path_matches_long_way),
      cmocka_unit_test(test_list_paths),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
