/* Key stripes: a key always falls in one stripe; a held stripe keeps a second holder out
 * (it gives up after its wait) until released; disjoint stripes do not wait. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "store/key_stripes.h"

static int bits(uint64_t m) {
  int n = 0;
  for (; m; m &= m - 1) n++;
  return n;
}

static void test_one_stripe_per_key(void **state) {
  (void)state;
  assert_int_equal(bits(kx_key_stripe("race/m.npz")), 1);
  assert_true(kx_key_stripe("race/m.npz") == kx_key_stripe("race/m.npz"));
  assert_int_equal(bits(kx_key_stripe("")), 1);
}

static void test_held_stripe_excludes(void **state) {
  (void)state;
  kx_key_stripes s;
  kx_key_stripes_init(&s);
  uint64_t a = kx_key_stripe("race/m.npz") | kx_key_stripe("race/m.bvh");
  assert_int_equal(kx_key_stripes_hold(&s, a, -1), 0);
  assert_int_equal(kx_key_stripes_hold(&s, kx_key_stripe("race/m.bvh"), 20), -1);
  assert_int_equal(kx_key_stripes_hold(&s, a, 0), -1);
  uint64_t other = 1; /* a stripe a does not hold */
  while (other & a) other <<= 1;
  assert_int_equal(kx_key_stripes_hold(&s, other, 0), 0);
  kx_key_stripes_release(&s, other);
  kx_key_stripes_release(&s, a);
  assert_int_equal(kx_key_stripes_hold(&s, kx_key_stripe("race/m.bvh"), 0), 0);
  kx_key_stripes_release(&s, kx_key_stripe("race/m.bvh"));
  kx_key_stripes_destroy(&s);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_one_stripe_per_key),
      cmocka_unit_test(test_held_stripe_excludes),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
