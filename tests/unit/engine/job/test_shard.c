/* shard.c: --shard K/N parsed strictly (refusals name the flag), the hash is zlib's crc32
 * (its check value, and Python's zlib.crc32 of a path), and the shards of N partition any
 * set of paths: each path is kept by exactly one K, each shard about 1/N of them. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "job/shard.h"

static void test_parse_accepts(void **state) {
  (void)state;
  kx_shard s;
  kx_error err;
  assert_int_equal(kx_shard_parse("1/3", "--shard", &s, &err), 0);
  assert_int_equal(s.k, 1);
  assert_int_equal(s.n, 3);
  assert_int_equal(kx_shard_parse("3/3", "--shard", &s, &err), 0);
  assert_int_equal(s.k, 3);
  assert_int_equal(kx_shard_parse("1/1", "--shard", &s, &err), 0);
  assert_int_equal(kx_shard_parse("1000000/1000000", "--shard", &s, &err), 0);
  assert_int_equal(s.n, KX_SHARD_MAX);
}

static void test_parse_refuses(void **state) {
  (void)state;
  const char *bad[] = {
      "",     "3",     "/3",    "1/",   "0/3",       "4/3",          "1/0",          "0/0",  "-1/3",
      "+1/3", "1/-3",  "01/3",  "1/03", " 1/3",      "1/3 ",         "1 /3",         "1/3/", "1/3x",
      "a/b",  "1.0/3", "1/3.0", "1//3", "2/1000001", "1/9999999999", "99999999999/3"};
  for (size_t i = 0; i < sizeof bad / sizeof *bad; i++) {
    kx_shard s = {7, 9};
    kx_error err = {0};
    if (kx_shard_parse(bad[i], "--shard", &s, &err) != -1)
      fail_msg("'%s' was taken as %u/%u", bad[i], s.k, s.n);
    assert_int_equal(err.code, KX_E_BAD_REQUEST);
    assert_non_null(strstr(err.message, "--shard"));
    assert_int_equal(s.k, 7); /* untouched */
  }
}

static void test_hash_is_crc32(void **state) {
  (void)state;
  assert_int_equal(kx_shard_hash("123456789"), 0xCBF43926u); /* CRC-32's check value */
  assert_int_equal(kx_shard_hash(""), 0);
  /* python3 -c 'import zlib; print(hex(zlib.crc32(b"a/clip_0.csv")))' */
  assert_int_equal(kx_shard_hash("a/clip_0.csv"), 0x95fc6a8du);
}

static void test_shards_partition(void **state) {
  (void)state;
  for (uint32_t n = 1; n <= 7; n++) {
    int per[8] = {0};
    for (int i = 0; i < 700; i++) {
      char rel[64];
      snprintf(rel, sizeof rel, "set%d/motion_%04d.npz", i % 4, i);
      int kept = 0;
      for (uint32_t k = 1; k <= n; k++) {
        kx_shard s = {k, n};
        if (kx_shard_keeps(&s, rel)) {
          kept++;
          per[k]++;
        }
      }
      assert_int_equal(kept, 1);
    }
    for (uint32_t k = 1; k <= n; k++) /* a loose bound: the hash spreads, not a statistic */
      if (per[k] < 700 / (int)n / 2 || per[k] > 700 * 2 / (int)n)
        fail_msg("shard %u/%u kept %d of 700", k, n, per[k]);
  }
  kx_shard none = {0, 0};
  assert_int_equal(kx_shard_keeps(&none, "anything.npz"), 1);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_parse_accepts),
      cmocka_unit_test(test_parse_refuses),
      cmocka_unit_test(test_hash_is_crc32),
      cmocka_unit_test(test_shards_partition),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
