/* The spin-wait helper: no spin when asked for none or when the gate says no, a gate that
 * closes mid-spin ends it at the next check, and a spin ends by itself. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "common/kx_spin.h"

typedef struct gate {
  int open_for; /* how many more times ok says yes */
  int asked;
} gate;

static int gate_ok(void *arg) {
  gate *g = arg;
  g->asked++;
  return g->open_for-- > 0;
}

static void test_no_spin(void **state) {
  (void)state;
  kx_spin s = kx_spin_start(0, NULL, NULL);
  assert_int_equal(kx_spin_more(&s), 0);
  gate g = {.open_for = 0};
  s = kx_spin_start(1000000000u, gate_ok, &g);
  assert_int_equal(g.asked, 1);
  assert_int_equal(kx_spin_more(&s), 0); /* closed at the start: not one pause */
  assert_int_equal(s.i, 0);
}

static void test_gate_closes(void **state) {
  (void)state;
  gate g = {.open_for = 2}; /* yes at the start and at the first check, no at the second */
  kx_spin s = kx_spin_start(60ull * 1000000000u, gate_ok, &g);
  unsigned pauses = 0;
  while (kx_spin_more(&s)) pauses++;
  assert_int_equal(g.asked, 3);
  assert_int_equal(pauses, 127);         /* the 128th pause is the second check, which says no */
  assert_int_equal(kx_spin_more(&s), 0); /* over stays over */
  assert_int_equal(g.asked, 3);
}

static void test_spin_ends(void **state) {
  (void)state;
  kx_spin s = kx_spin_start(1000, NULL, NULL); /* 1 us */
  unsigned long pauses = 0;
  while (kx_spin_more(&s)) pauses++;
  assert_true(pauses >= 63); /* the clock is read only every 64 pauses */
  assert_int_equal(kx_spin_more(&s), 0);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_no_spin),
      cmocka_unit_test(test_gate_closes),
      cmocka_unit_test(test_spin_ends),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
