/* s3_sign.c, SigV4's offline parts: canonical query strings, URI encoding, payload hashes. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "store/s3_sign.h"

static void test_canonical_query(void **state) {
  (void)state;
  char q[256];
  kx_s3_param up[] = {{"uploads", NULL}};
  assert_int_equal(kx_s3_query(up, 1, q, sizeof q), 8);
  assert_string_equal(q, "uploads=");
  kx_s3_param part[] = {{"uploadId", "2~a/b+c="}, {"partNumber", "3"}};
  assert_true(kx_s3_query(part, 2, q, sizeof q) > 0);
  assert_string_equal(q, "partNumber=3&uploadId=2~a%2Fb%2Bc%3D");
  kx_s3_param list[] = {{"uploads", ""}, {"prefix", "runs/a b/"}, {"key-marker", "k"}};
  assert_true(kx_s3_query(list, 3, q, sizeof q) > 0);
  assert_string_equal(q, "key-marker=k&prefix=runs%2Fa%20b%2F&uploads=");
  assert_int_equal(kx_s3_query(list, 3, q, 10), -1);
  char e[64];
  assert_true(kx_s3_uri_encode("dir/a b_~.npz", 1, e, sizeof e) > 0);
  assert_string_equal(e, "dir/a%20b_~.npz");
  assert_true(kx_s3_uri_encode("\xc3\xa9", 1, e, sizeof e) > 0);
  assert_string_equal(e, "%C3%A9");
}

static void test_sha256(void **state) {
  (void)state;
  char hex[65];
  kx_s3_sha256_hex("", 0, hex);
  assert_string_equal(hex, "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  kx_s3_sha256_hex("abc", 3, hex);
  assert_string_equal(hex, "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_canonical_query),
      cmocka_unit_test(test_sha256),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
