/* Error values: the wire names of every code, both ways; kx_fail truncates safely. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "common/kx_error.h"

static void test_code_names(void **state) {
  (void)state;
  static const char *const want[KX_CODE_COUNT] = {
      [KX_E_BAD_FRAME] = "bad_frame",
      [KX_E_TOO_LARGE] = "too_large",
      [KX_E_BAD_JSON] = "bad_json",
      [KX_E_BAD_REQUEST] = "bad_request",
      [KX_E_UNKNOWN_OP] = "unknown_op",
      [KX_E_UNKNOWN_SKELETON] = "unknown_skeleton",
      [KX_E_BAD_SHAPE] = "bad_shape",
      [KX_E_BAD_DTYPE] = "bad_dtype",
      [KX_E_BAD_VALUES] = "bad_values",
      [KX_E_UNSUPPORTED_FORMAT] = "unsupported_format",
      [KX_E_BAD_PATH] = "bad_path",
      [KX_E_EXISTS] = "exists",
      [KX_E_IO_ERROR] = "io_error",
      [KX_E_UNAUTHORIZED] = "unauthorized",
      [KX_E_BUSY] = "busy",
      [KX_E_SHUTTING_DOWN] = "shutting_down",
      [KX_E_INTERNAL] = "internal",
  };
  for (int c = KX_E_BAD_FRAME; c < KX_CODE_COUNT; c++) {
    assert_string_equal(kx_code_name((kx_code)c), want[c]);
    assert_int_equal(kx_code_from_name(want[c]), c);
  }
  assert_string_equal(kx_code_name(KX_CODE_COUNT), "internal");
  assert_string_equal(kx_code_name((kx_code)-1), "internal");
  assert_int_equal(kx_code_from_name("no_such_code"), KX_CODE_COUNT);
  assert_int_equal(kx_code_from_name("BAD_SHAPE"), KX_CODE_COUNT); /* exact names only */
  assert_int_equal(kx_code_from_name(NULL), KX_CODE_COUNT);
}

static void test_fail(void **state) {
  (void)state;
  kx_error err;
  assert_int_equal(kx_fail(&err, KX_E_BAD_SHAPE, "%s: got %d", "posed_joints", 7), -1);
  assert_int_equal(err.code, KX_E_BAD_SHAPE);
  assert_string_equal(err.message, "posed_joints: got 7");
  kx_error_clear(&err);
  assert_int_equal(err.code, KX_OK);
  assert_string_equal(err.message, "");
  assert_int_equal(kx_fail(NULL, KX_E_BUSY, "ignored"), -1); /* NULL err is allowed */
  kx_error_clear(NULL);

  /* A message longer than the buffer is cut, NUL-terminated, and nothing past it written. */
  struct {
    kx_error e;
    char guard[16];
  } s;
  memset(&s, 0x5a, sizeof s);
  char big[1000];
  memset(big, 'm', sizeof big - 1);
  big[sizeof big - 1] = '\0';
  kx_fail(&s.e, KX_E_INTERNAL, "%s", big);
  assert_int_equal(strlen(s.e.message), sizeof s.e.message - 1);
  for (size_t i = 0; i < sizeof s.guard; i++) assert_int_equal((unsigned char)s.guard[i], 0x5a);
}

/* Messages go out in JSON replies and must be UTF-8: a client's bytes quoted in one, or a
 * character cut by the buffer's end, become '?'; well-formed text is left alone. */
static void test_fail_utf8(void **state) {
  (void)state;
  kx_error err;
  kx_fail(&err, KX_E_BAD_PATH, "output: '%s'",
          "a\xff\xc0\xaf"
          "b\xed\xa0\x80");
  assert_string_equal(err.message, "output: 'a\x3f\x3f\x3f"
                                   "b\x3f\x3f\x3f'"); /* '?', no trigraphs */
  kx_fail(&err, KX_E_BAD_VALUES, "R\xe1\xb5\x80R\xe2\x88\x92I \xf0\x9f\x98\x80 \xc3\xa9");
  assert_string_equal(err.message, "R\xe1\xb5\x80R\xe2\x88\x92I \xf0\x9f\x98\x80 \xc3\xa9");
  /* 382 ASCII bytes then a 3-byte character: the cut keeps 1 of its bytes, made '?' */
  char big[400];
  memset(big, 'm', 382);
  strcpy(big + 382, "\xe2\x88\x92tail");
  kx_fail(&err, KX_E_INTERNAL, "%s", big);
  assert_int_equal(strlen(err.message), sizeof err.message - 1);
  assert_int_equal(err.message[382], '?');
  assert_int_equal(memcmp(err.message, big, 382), 0);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_code_names),
      cmocka_unit_test(test_fail),
      cmocka_unit_test(test_fail_utf8),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
