/* arrays.c: the known-array table, as the motion builder reads it (kind, width, shape
 * after [B,]T; any other name is a pass-through). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "motion/arrays.h"

/* The known-array table, as the normaliser reads it. */
static void test_known_arrays(void **state) {
  (void)state;
  const kx_known_array *k = kx_known_array_find("global_rot_mats");
  assert_non_null(k);
  assert_int_equal(k->kind, KX_ARRAY_ROTATION);
  assert_true(k->per_joint && k->width == 9 && k->nrest == 3 && k->rest[0] == KX_KNOWN_J);
  k = kx_known_array_find("foot_contacts");
  assert_non_null(k);
  assert_int_equal(k->kind, KX_ARRAY_FRAME_BOOL);
  assert_true(!k->per_joint && k->width == 4 && k->nrest == 1 && k->rest[0] == 4);
  k = kx_known_array_find("global_root_heading");
  assert_non_null(k);
  assert_true(k->kind == KX_ARRAY_FRAME && k->width == 2);
  assert_int_equal(kx_known_array_find("posed_joints")->kind, KX_ARRAY_JOINTS);
  assert_null(kx_known_array_find("text_embedding"));
  assert_null(kx_known_array_find("Posed_joints"));
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_known_arrays),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
