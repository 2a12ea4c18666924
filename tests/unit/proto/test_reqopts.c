/* The request-option table (proto/reqopts.c): defaults, typed setters with the table's
 * ranges and the messages the daemon and the CLI both give, the given bits. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "reqopts.h"

static int idx(const char *name) {
  int i = kx_reqopt_index(name);
  if (i < 0)
    fail_msg("the table has no %s", name);
  return i;
}

static void test_defaults(void **state) {
  (void)state;
  kx_reqopts o;
  kx_reqopts_init(&o);
  assert_true(o.fps == 30.0);
  assert_true(o.resample_fps == 0.0);
  assert_int_equal(o.complete, 0);
  assert_int_equal(o.overwrite, 0);
  assert_int_equal(o.given, 0);
  for (int i = 0; i < kx_reqopt_count(); i++) {
    const kx_reqopt_desc *d = kx_reqopt_at(i);
    assert_int_equal(kx_reqopt_index(d->name), i);
    assert_false(kx_reqopt_given(&o, i));
    assert_non_null(d->help);
    assert_true(d->fronts != 0);
    if (d->type == KX_REQOPT_RATE) {
      assert_true(d->min > 0 && d->min < d->max && d->arg != NULL);
      assert_true(kx_reqopt_number(&o, i) == d->def);
    } else {
      assert_int_equal(kx_reqopt_bool(&o, i), d->def != 0);
    }
  }
  assert_null(kx_reqopt_at(kx_reqopt_count()));
  assert_null(kx_reqopt_at(-1));
  assert_int_equal(kx_reqopt_index("compress"), -1); /* a format option, not one of these */
}

static void test_rates(void **state) {
  (void)state;
  kx_reqopts o;
  kx_reqopts_init(&o);
  kx_error err;
  const int fps = idx("fps");
  assert_int_equal(kx_reqopt_set_number(&o, fps, 59.94, &err), 0);
  assert_true(o.fps == 59.94);
  assert_true(kx_reqopt_given(&o, fps));
  assert_false(kx_reqopt_given(&o, idx("resample_fps")));
  const double bad[] = {0, -3, 1000.5, INFINITY, NAN};
  for (size_t k = 0; k < sizeof bad / sizeof bad[0]; k++) {
    kx_error_clear(&err);
    assert_int_equal(kx_reqopt_set_number(&o, fps, bad[k], &err), -1);
    assert_int_equal(err.code, KX_E_BAD_REQUEST);
    assert_non_null(strstr(err.message, "fps: must be >= 0.001 and <= 1000, got "));
  }
  assert_true(o.fps == 59.94); /* a refused value leaves the old one */
  assert_int_equal(kx_reqopt_set_text(&o, idx("resample_fps"), "24", &err), 0);
  assert_true(o.resample_fps == 24.0);
  assert_int_equal(kx_reqopt_set_text(&o, fps, "24x", &err), -1);
  assert_string_equal(err.message, "fps: must be a number, got \"24x\"");
  assert_int_equal(kx_reqopt_set_text(&o, fps, "5000", &err), -1);
  assert_string_equal(err.message, "fps: must be >= 0.001 and <= 1000, got 5000");
}

static void test_bools(void **state) {
  (void)state;
  kx_reqopts o;
  kx_reqopts_init(&o);
  kx_error err;
  const int ow = idx("overwrite"), co = idx("complete");
  assert_int_equal(kx_reqopt_set_bool(&o, ow, 7, &err), 0);
  assert_int_equal(o.overwrite, 1);
  assert_int_equal(kx_reqopt_set_text(&o, co, "true", &err), 0);
  assert_int_equal(o.complete, 1);
  assert_int_equal(kx_reqopt_set_text(&o, co, "0", &err), 0);
  assert_int_equal(o.complete, 0);
  assert_true(kx_reqopt_given(&o, co)); /* given false is still given */
  assert_int_equal(kx_reqopt_set_text(&o, co, "yes", &err), -1);
  assert_string_equal(err.message, "complete: must be true or false, got \"yes\"");
  /* a setter of the wrong type, or a row the table lacks, is the caller's bug */
  assert_int_equal(kx_reqopt_set_number(&o, ow, 1, &err), -1);
  assert_int_equal(err.code, KX_E_INTERNAL);
  assert_int_equal(kx_reqopt_set_bool(&o, kx_reqopt_count(), 1, &err), -1);
  assert_int_equal(err.code, KX_E_INTERNAL);
  assert_int_equal(kx_reqopt_set_text(&o, -1, "1", &err), -1);
  assert_int_equal(err.code, KX_E_INTERNAL);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_defaults),
      cmocka_unit_test(test_rates),
      cmocka_unit_test(test_bools),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
