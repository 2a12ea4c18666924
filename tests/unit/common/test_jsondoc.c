/* kx_jdoc: numbers print as cJSON prints them (the integer fast path gives cJSON's own text
 * for every value it takes, and leaves the others to cJSON); raw text and printed parts copy
 * back as they were. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>
#include <cmocka.h>
#include <math.h>

#include "common/kx_jsondoc.h"

/* [v] printed by kx_jdoc and by cJSON alone */
static void check_number(double v) {
  kx_jdoc *d = kx_jdoc_new();
  assert_non_null(d);
  kx_jval *a = kx_jdoc_array(d, kx_jdoc_root(d), "a");
  kx_jdoc_number(d, a, NULL, v);
  char *got = kx_jdoc_print(d);
  cJSON *root = cJSON_CreateObject(), *arr = cJSON_AddArrayToObject(root, "a");
  cJSON_AddItemToArray(arr, cJSON_CreateNumber(v));
  char *want = cJSON_PrintUnformatted(root);
  assert_non_null(got);
  assert_non_null(want);
  if (strcmp(got, want) != 0)
    fail_msg("%.17g: kx_jdoc %s, cJSON %s", v, got, want);
  cJSON_free(want);
  cJSON_Delete(root);
  kx_jdoc_free_text(got);
  kx_jdoc_free(d);
}

static void test_numbers_as_cjson(void **state) {
  (void)state;
  static const double fixed[] = {0.0,
                                 -0.0,
                                 1.0,
                                 -1.0,
                                 9.0,
                                 10.0,
                                 5126.0,
                                 34962.0,
                                 4294967295.0,
                                 -2147483648.0,
                                 999999999999999.0,
                                 1e15,
                                 -1e15,
                                 1e16,
                                 0.5,
                                 -2.5,
                                 30.0,
                                 0.03333333333333333,
                                 1e-7,
                                 123456789012345.0,
                                 NAN,
                                 INFINITY};
  for (size_t i = 0; i < sizeof fixed / sizeof fixed[0]; i++) check_number(fixed[i]);
  uint64_t r = 0x9E3779B97F4A7C15ull;
  for (int i = 0; i < 20000; i++) {
    r ^= r << 13, r ^= r >> 7, r ^= r << 17;
    const double mag = ldexp(1.0, (int)(r % 56));
    const double v = floor((double)(r >> 11) / 9007199254740992.0 * mag) * (r & 1 ? -1 : 1);
    check_number(v);
    check_number(v + 0.25);
  }
}

static void test_raw_and_parts(void **state) {
  (void)state;
  kx_jdoc *part = kx_jdoc_new();
  kx_jval *nodes = kx_jdoc_array(part, kx_jdoc_root(part), "nodes");
  kx_jval *n = kx_jdoc_object(part, nodes, NULL);
  kx_jdoc_string(part, n, "name", "Hips");
  kx_jdoc_number(part, n, "x", 0.125);
  assert_ptr_equal(kx_jdoc_item(nodes, 0), n);
  assert_null(kx_jdoc_item(nodes, 1));
  char *text = kx_jdoc_print_value(nodes);
  assert_string_equal(text, "[{\"name\":\"Hips\",\"x\":0.125}]");
  kx_jdoc *d = kx_jdoc_new();
  kx_jdoc_raw(d, kx_jdoc_root(d), "nodes", text);
  char *whole = kx_jdoc_print(d), *want = kx_jdoc_print(part);
  assert_string_equal(whole, want);
  kx_jdoc_free_text(text);
  kx_jdoc_free_text(whole);
  kx_jdoc_free_text(want);
  kx_jdoc_free(d);
  kx_jdoc_free(part);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_numbers_as_cjson),
      cmocka_unit_test(test_raw_and_parts),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
