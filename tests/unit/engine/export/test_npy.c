/* npy headers must be byte-identical to numpy 1.24's np.lib.format output. The expected
 * bytes below were produced by /usr/bin/python3 with numpy 1.24.2:
 *   np.lib.format._write_array_header(f, {'descr': d, 'fortran_order': False, 'shape': s}, None)
 * (the function np.save / np.savez use), split into prefix, dict text and padding count. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>
#include <zlib.h>

#include "export/npy.h"

typedef struct npy_case {
  const char *descr;
  int ndim;
  uint64_t shape[8];
  size_t total;
  const char *prefix; /* magic, version, u16 LE header length */
  const char *text;   /* the dict */
  size_t spaces;      /* growth room + alignment padding, before the final '\n' */
} npy_case;

static const npy_case cases[] = {
    {"<f4",
     3,
     {150u, 77u, 3u},
     128,
     "\223\116\125\115\120\131\001\000\166\000",
     "{'descr': '<f4', 'fortran_order': False, 'shape': (150, 77, 3), }",
     52},
    {"<f4",
     0,
     {0},
     128,
     "\223\116\125\115\120\131\001\000\166\000",
     "{'descr': '<f4', 'fortran_order': False, 'shape': (), }",
     62},
    {"<f4",
     1,
     {5u},
     128,
     "\223\116\125\115\120\131\001\000\166\000",
     "{'descr': '<f4', 'fortran_order': False, 'shape': (5,), }",
     60},
    {"<f8",
     2,
     {2u, 3u},
     128,
     "\223\116\125\115\120\131\001\000\166\000",
     "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3), }",
     58},
    {"<U7",
     0,
     {0},
     128,
     "\223\116\125\115\120\131\001\000\166\000",
     "{'descr': '<U7', 'fortran_order': False, 'shape': (), }",
     62},
    {"<U5",
     0,
     {0},
     128,
     "\223\116\125\115\120\131\001\000\166\000",
     "{'descr': '<U5', 'fortran_order': False, 'shape': (), }",
     62},
    {"<i8",
     0,
     {0},
     128,
     "\223\116\125\115\120\131\001\000\166\000",
     "{'descr': '<i8', 'fortran_order': False, 'shape': (), }",
     62},
    {"|b1",
     2,
     {150u, 4u},
     128,
     "\223\116\125\115\120\131\001\000\166\000",
     "{'descr': '|b1', 'fortran_order': False, 'shape': (150, 4), }",
     56},
    {"|u1",
     8,
     {1u, 2u, 3u, 4u, 5u, 6u, 7u, 8u},
     128,
     "\223\116\125\115\120\131\001\000\166\000",
     "{'descr': '|u1', 'fortran_order': False, 'shape': (1, 2, 3, 4, 5, 6, 7, 8), }",
     40},
    {"<f4",
     2,
     {18446744073709551615ull, 3u},
     128,
     "\223\116\125\115\120\131\001\000\166\000",
     "{'descr': '<f4', 'fortran_order': False, 'shape': (18446744073709551615, 3), }",
     39},
    {"<f4",
     1,
     {0u},
     128,
     "\223\116\125\115\120\131\001\000\166\000",
     "{'descr': '<f4', 'fortran_order': False, 'shape': (0,), }",
     60},
    {"<U1234567",
     8,
     {1u, 777u, 777u, 777u, 777u, 777u, 777u, 777u},
     192,
     "\223\116\125\115\120\131\001\000\266\000",
     "{'descr': '<U1234567', 'fortran_order': False, 'shape': (1, 777, 777, 777, 777, 777, 777, 777), }",
     84},
};

static void test_headers_match_numpy(void **state) {
  (void)state;
  for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
    const npy_case *k = &cases[c];
    uint8_t expect[256];
    size_t tl = strlen(k->text);
    memcpy(expect, k->prefix, 10);
    memcpy(expect + 10, k->text, tl);
    memset(expect + 10 + tl, ' ', k->spaces);
    expect[10 + tl + k->spaces] = '\n';
    assert_int_equal(10 + tl + k->spaces + 1, k->total);

    uint8_t got[KX_NPY_HEADER_MAX];
    size_t n = kx_npy_header(got, sizeof got, k->descr, k->ndim, k->shape);
    if (n != k->total || memcmp(got, expect, n) != 0)
      print_error("case %zu (%s ndim %d): got %zu bytes '%.*s'\n", c, k->descr, k->ndim, n,
                  (int)(n > 10 ? n - 10 : 0), (const char *)got + 10);
    assert_int_equal(n, k->total);
    assert_memory_equal(got, expect, n);
    assert_int_equal(n % KX_NPY_ALIGN, 0);
  }
}

/* Only version 1.0 is written: a header past 65535 bytes (numpy would switch to version
 * 2.0; shape (1,)*25000 gives 75136 bytes there) is refused. Reference: (1,)*20000 still
 * fits version 1.0: 60096 bytes, crc32 0x92efdf77; the largest that fits, (1,)*21817, is
 * 65536 bytes (u16 length 65526), crc32 0xcb1e82de; (1,)*21818 needs version 2.0. */
static void test_large_header_refused(void **state) {
  (void)state;
  enum { ND = 25000 };
  uint64_t *shape = malloc(ND * sizeof *shape);
  uint8_t *out = malloc(100000);
  assert_non_null(shape);
  assert_non_null(out);
  for (int i = 0; i < ND; i++) shape[i] = 1;

  size_t n = kx_npy_header(out, 100000, "<f4", ND, shape);
  assert_int_equal(n, 0);

  n = kx_npy_header(out, 100000, "<f4", 20000, shape);
  assert_int_equal(n, 60096);
  assert_memory_equal(out, "\223NUMPY\001\000", 8);
  assert_int_equal(crc32(0, out, (uInt)n), 0x92efdf77u);

  n = kx_npy_header(out, 100000, "<f4", 21817, shape);
  assert_int_equal(n, 65536);
  assert_memory_equal(out, "\223NUMPY\001\000", 8);
  assert_int_equal(out[8] | out[9] << 8, 65526);
  assert_int_equal(crc32(0, out, (uInt)n), 0xcb1e82deu);
  assert_int_equal(kx_npy_header(out, 100000, "<f4", 21818, shape), 0);

  /* too small a buffer is refused, not overrun */
  assert_int_equal(kx_npy_header(out, 60095, "<f4", 20000, shape), 0);
  free(shape);
  free(out);
}

static void test_small_buffer_refused(void **state) {
  (void)state;
  uint8_t out[128 + 16];
  uint64_t shape[3] = {150, 77, 3};
  memset(out, 0xAA, sizeof out);
  assert_int_equal(kx_npy_header(out, 127, "<f4", 3, shape), 0);
  assert_int_equal(out[127], 0xAA); /* nothing written past cap */
  assert_int_equal(kx_npy_header(out, 128, "<f4", 3, shape), 128);
}

/* Every digit count, both sides of each power of ten, in both places a number goes (first
 * axis, with its growth room, and a later one), against the C library's printing. */
static void test_shape_digits(void **state) {
  (void)state;
  static const char head[] = "{'descr': '<f4', 'fortran_order': False, 'shape': (";
  for (int k = 0; k <= 20; k++) {
    uint64_t p = 1;
    for (int i = 0; i < k && i < 19; i++) p *= 10;
    uint64_t vals[3] = {p - 1, p, k == 20 ? UINT64_MAX : p + 7};
    for (int j = 0; j < 3; j++) {
      uint64_t shape[2] = {vals[j], vals[(j + 1) % 3]};
      char want[160];
      int wl = snprintf(want, sizeof want, "%s%llu, %llu), }", head, (unsigned long long)shape[0],
                        (unsigned long long)shape[1]);
      uint8_t got[KX_NPY_HEADER_MAX];
      size_t n = kx_npy_header(got, sizeof got, "<f4", 2, shape);
      assert_true(n > 10 + (size_t)wl);
      assert_memory_equal(got + 10, want, (size_t)wl);
      assert_int_equal(n % KX_NPY_ALIGN, 0);
    }
  }
}

static void test_itemsize(void **state) {
  (void)state;
  assert_int_equal(kx_npy_itemsize("<f4"), 4);
  assert_int_equal(kx_npy_itemsize("<f8"), 8);
  assert_int_equal(kx_npy_itemsize("<i8"), 8);
  assert_int_equal(kx_npy_itemsize("|b1"), 1);
  assert_int_equal(kx_npy_itemsize("|u1"), 1);
  assert_int_equal(kx_npy_itemsize("<U7"), 28);
  assert_int_equal(kx_npy_itemsize("<U12"), 48);
  assert_int_equal(kx_npy_itemsize("<U0"), 0);
  assert_int_equal(kx_npy_itemsize("<U07"), 0);
  assert_int_equal(kx_npy_itemsize("<U"), 0);
  assert_int_equal(kx_npy_itemsize("<U7x"), 0);
  assert_int_equal(kx_npy_itemsize(">f4"), 0);
  assert_int_equal(kx_npy_itemsize("<f2"), 0);
  assert_int_equal(kx_npy_itemsize("O"), 0);
  assert_int_equal(kx_npy_itemsize(""), 0);
  uint8_t out[KX_NPY_HEADER_MAX];
  assert_int_equal(kx_npy_header(out, sizeof out, "<c8", 0, NULL), 0);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_headers_match_numpy),
      cmocka_unit_test(test_large_header_refused),
      cmocka_unit_test(test_small_buffer_refused),
      cmocka_unit_test(test_shape_digits),
      cmocka_unit_test(test_itemsize),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
