/* kx_text_next_number (text.c), the BVH reader's frames, and kx_text_decimal,
 * kx_text_decimal_row, kx_text_number_span and kx_text_next_line, the CSV readers' rows and
 * fields: a number read in place gives strtod's bits,
 * as kx_text_number does, and the tokens strtod would take that are not plain
 * decimals (hex, inf, nan) or not whole numbers are still refused. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "import/text.h"

static uint64_t rng = 0x9e3779b97f4a7c15ull;

static uint64_t next_u64(void) { /* xorshift64*: the same values on every run */
  rng ^= rng >> 12, rng ^= rng << 25, rng ^= rng >> 27;
  return rng * 2685821657736338717ull;
}

/* tok's number through the stream reader (the text not NUL-terminated) and as a token */
static int next_number(const char *tok, double *v) {
  char text[160], t2[KX_TEXT_TOKEN_MAX];
  const size_t n = strlen(tok);
  memcpy(text, tok, n);
  text[n] = '\xff'; /* past the end: must not be read */
  kx_text t;
  kx_text_init(&t, text, n);
  kx_error err = {0};
  int line, r = kx_text_next_number(&t, t2, v, &line, &err);
  return r == 1 && kx_text_next_number(&t, t2, v + 1, &line, &err) == 0 ? 0 : -1;
}

/* tok as a CSV field, "tok,2.5,..." and alone in a heap block of its size (ASan sees a
 * read past it): kx_text_decimal stops at the comma, kx_text_number_span takes it whole. */
static void as_field(const char *tok, double *f, double *g) {
  const size_t n = strlen(tok);
  char line[200];
  snprintf(line, sizeof line, "%s,2.5,-1.25e-3,777", tok);
  assert_ptr_equal(kx_text_decimal(line, line + strlen(line), f), line + n);
  char *heap = malloc(n ? n : 1);
  assert_non_null(heap);
  memcpy(heap, tok, n);
  assert_int_equal(kx_text_number_span(heap, n, g), 0);
  free(heap);
}

static void same_as_strtod(const char *tok) {
  double v[2] = {12345.0, 0}, w = 0, f = 0, g = 0;
  char *e;
  const double want = strtod(tok, &e);
  assert_int_equal(next_number(tok, v), 0);
  assert_int_equal(kx_text_number(tok, &w), 0);
  as_field(tok, &f, &g);
  uint64_t a, b, c, d, h;
  memcpy(&a, &v[0], 8);
  memcpy(&b, &want, 8);
  memcpy(&c, &w, 8);
  memcpy(&d, &f, 8);
  memcpy(&h, &g, 8);
  if (a != b || c != b || d != b || h != b)
    fail_msg("'%s': %.17g (token %.17g, field %.17g, span %.17g), strtod %.17g", tok, v[0], w, f, g,
             want);
}

static void test_random_decimals(void **state) {
  (void)state;
  static const char *const fmts[] = {"%.6f", "%.9g", "%.17g", "%.3e", "%.12e", "%.0f", "%.15f"};
  char tok[128];
  for (int i = 0; i < 200000; i++) {
    const uint64_t r = next_u64();
    double x; /* finite doubles of every magnitude, and values near BVH angles and metres */
    if (i % 2) {
      memcpy(&x, &r, 8);
      if (!isfinite(x))
        continue;
    } else {
      x = ((double)(r >> 11) / 9007199254740992.0 - 0.5) * pow(10.0, (double)(i % 9) - 3.0);
    }
    snprintf(tok, sizeof tok, fmts[i % 7], x);
    if (strlen(tok) < sizeof tok - 1)
      same_as_strtod(tok);
  }
  for (int i = 0; i < 100000; i++) { /* integer digits with a point somewhere, ±exponents */
    const uint64_t r = next_u64();
    const int nd = 1 + (int)(r % 22), point = (int)((r >> 8) % (uint64_t)(nd + 1));
    int n = 0;
    tok[n++] = (r >> 16) & 1 ? '-' : '+';
    for (int d = 0; d < nd; d++) {
      if (d == point)
        tok[n++] = '.';
      tok[n++] = (char)('0' + (next_u64() % 10));
    }
    if ((r >> 20) & 1)
      n += snprintf(tok + n, sizeof tok - (size_t)n, "e%d", (int)((r >> 24) % 61) - 30);
    tok[n] = 0;
    same_as_strtod(tok);
  }
}

static void test_edges(void **state) {
  (void)state;
  static const char *const ok[] = {"0",
                                   "-0",
                                   "+0.0",
                                   ".5",
                                   "5.",
                                   "-0.000000",
                                   "000123.4500",
                                   "1e22",
                                   "1e23",
                                   "1e-22",
                                   "1e-23",
                                   "9007199254740992",
                                   "9007199254740993",
                                   "1E+5",
                                   "2.5e-0",
                                   "1e0000",
                                   "1e00001",
                                   "123456789012345678901",
                                   "0.1",
                                   "-180.0",
                                   "179.999999"};
  for (size_t i = 0; i < sizeof ok / sizeof *ok; i++) same_as_strtod(ok[i]);
  double v = 0, vv[2];
  assert_int_equal(next_number("-0", vv), 0);
  assert_true(signbit(vv[0]));
  static const char *const bad[] = {"",   "-",   "+",    ".",      "1.2.3", "1e",    "1e+",
                                    "e5", "0x1", "0x96", "inf",    "-inf",  "nan",   "1e999",
                                    "1-", "1 ",  "--1",  "1.5e2x", "1,5",   "1e-5.0"};
  for (size_t i = 0; i < sizeof bad / sizeof *bad; i++) {
    char line[64]; /* as a CSV field: no decimal that ends at the comma */
    const int n = snprintf(line, sizeof line, "%s,12345678", bad[i]);
    const char *end = kx_text_decimal(line, line + n, &v);
    if (end != NULL && *end == ',' && bad[i][0] && !strchr(bad[i], ','))
      fail_msg("'%s' read as a field", bad[i]);
    if (kx_text_number(bad[i], &v) == 0 ||
        (bad[i][0] && !strchr(bad[i], ' ') && next_number(bad[i], vv) == 0))
      fail_msg("'%s' taken as a number", bad[i]);
  }
}

/* kx_text_decimal_row: the fields it read, each ended by a comma or the end, and where the
 * first it did not read starts; a row long enough for the 16-byte path and one too short. */
static void row_case(const char *line, int n, int want, int next_at, const double *values) {
  double v[8];
  const char *next = line;
  const int got = kx_text_decimal_row(line, line + strlen(line), v, n, &next);
  if (got != want || (next_at < 0 ? next != NULL : next != line + next_at))
    fail_msg("'%s': %d fields, next at %td; want %d, %d", line, got, next ? next - line : -1, want,
             next_at);
  for (int i = 0; i < want; i++)
    if (v[i] != values[i])
      fail_msg("'%s': field %d is %.17g, want %.17g", line, i, v[i], values[i]);
}

static void test_decimal_row(void **state) {
  (void)state;
  const double a[] = {1.5, -2.25, 3, 0.718285323, -15.3529675};
  row_case("1.5,-2.25,3,0.718285323,-15.3529675", 8, 5, -1, a);
  row_case("1.5,-2.25,3,0.718285323,-15.3529675,", 8, 5, 36, a); /* an empty sixth */
  row_case("1.5,-2.25,3,0.718285323,-15.3529675", 3, 3, 12, a);  /* n reached */
  row_case("1.5,-2.25, 3,0.718285323", 8, 2, 10, a);             /* a blank: not read */
  row_case("1.5,-2.25x,3", 8, 1, 4, a);
  row_case("1.5", 8, 1, -1, a);
  row_case("abc", 8, 0, 0, a);
}

/* kx_text_next_number reads numbers in place and the rest as kx_text_token would. */
static void test_next_number(void **state) {
  (void)state;
  static const char text[] = "1.5 -2e3\n\n0x10 abc\t7\r\n5.";
  kx_text t;
  kx_text_init(&t, text, sizeof text - 1); /* not NUL-terminated past its end: "5." last */
  char tok[KX_TEXT_TOKEN_MAX];
  double v;
  int line;
  kx_error err = {0};
  assert_int_equal(kx_text_next_number(&t, tok, &v, &line, &err), 1);
  assert_true(v == 1.5 && line == 1);
  assert_int_equal(kx_text_next_number(&t, tok, &v, &line, &err), 1);
  assert_true(v == -2000.0 && line == 1);
  assert_int_equal(kx_text_next_number(&t, tok, &v, &line, &err), 2);
  assert_string_equal(tok, "0x10");
  assert_int_equal(line, 3);
  assert_int_equal(kx_text_next_number(&t, tok, &v, &line, &err), 2);
  assert_string_equal(tok, "abc");
  assert_int_equal(kx_text_next_number(&t, tok, &v, &line, &err), 1);
  assert_true(v == 7.0);
  assert_int_equal(kx_text_next_number(&t, tok, &v, &line, &err), 1);
  assert_true(v == 5.0 && line == 4);
  assert_int_equal(kx_text_next_number(&t, tok, &v, &line, &err), 0);
  char big[300]; /* a plain decimal longer than a token may be is refused as before */
  memset(big, '0', sizeof big - 2);
  big[sizeof big - 2] = '1';
  big[sizeof big - 1] = ' ';
  kx_text_init(&t, big, sizeof big);
  assert_int_equal(kx_text_next_number(&t, tok, &v, &line, &err), -1);
  assert_non_null(strstr(err.message, "token"));
}

/* kx_text_next_line, the CSV readers' rows: blank lines skipped but counted, the last line
 * without its newline, and a line over the limit refused even when blank. */
static void test_next_line(void **state) {
  (void)state;
  static const char text[] = "a,b\n \t\r\n\nc\r\n   \nd";
  const char *p = text, *end = text + sizeof text - 1, *s = NULL, *e = NULL;
  int line = 0;
  kx_error err = {0};
  assert_int_equal(kx_text_next_line(&p, end, 16, &line, &s, &e, &err), 1);
  assert_int_equal(line, 1);
  assert_true(s == text && e - s == 3);
  assert_int_equal(kx_text_next_line(&p, end, 16, &line, &s, &e, &err), 1);
  assert_int_equal(line, 4);
  assert_true(e - s == 2 && s[0] == 'c'); /* the CR stays the row's */
  assert_int_equal(kx_text_next_line(&p, end, 16, &line, &s, &e, &err), 1);
  assert_int_equal(line, 6);
  assert_true(e == end && s[0] == 'd');
  assert_int_equal(kx_text_next_line(&p, end, 16, &line, &s, &e, &err), 0);
  static const char blank[] = "1\n      \n2";
  p = blank;
  line = 0;
  assert_int_equal(kx_text_next_line(&p, blank + sizeof blank - 1, 4, &line, &s, &e, &err), 1);
  assert_int_equal(kx_text_next_line(&p, blank + sizeof blank - 1, 4, &line, &s, &e, &err), -1);
  assert_string_equal(err.message, "line 2: longer than 4 bytes");
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_random_decimals), cmocka_unit_test(test_edges),
      cmocka_unit_test(test_next_number),     cmocka_unit_test(test_decimal_row),
      cmocka_unit_test(test_next_line),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
