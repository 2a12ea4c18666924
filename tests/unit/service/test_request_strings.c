/* request_strings.c: every string of the header, keys included, UTF-8 and free of \u0000,
 * each error with its code and the field named. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>
#include <cJSON.h>

#include "kxp.h"
#include "requesttest.h"

/* Every string of the header, keys included, is UTF-8 without \u0000 (bad_request naming
 * where it is); a bad id is not kept for the reply, which must itself be UTF-8. */
static void test_strings(void **state) {
  (void)state;
  /* well-formed UTF-8, raw or escaped (a surrogate pair is one character), is kept as is */
  expect_ok("{\"op\":\"ping\",\"id\":\"gen-\xc3\xa9\xe4\xb8\xad\xf0\x9f\x98\x80\xf4\x8f\xbf\xbf\"}",
            0);
  assert_string_equal(req.id, "gen-\xc3\xa9\xe4\xb8\xad\xf0\x9f\x98\x80\xf4\x8f\xbf\xbf");
  expect_ok("{\"op\":\"ping\",\"id\":\"\\ud83d\\ude00\\u00e9\"}", 0);
  assert_string_equal(req.id, "\xf0\x9f\x98\x80\xc3\xa9");
  expect_mut_ok("model", "\"Kimodo-SOMA-\xe2\x9c\x93\"");

  /* each kind of malformed sequence, in the id */
  static const char *const bad_seqs[] = {
      "\x80",             /* continuation byte alone */
      "\xbf\xbf",         /* continuation bytes alone */
      "\xc0\xaf",         /* overlong '/' */
      "\xc1\xbf",         /* overlong */
      "\xe0\x80\xaf",     /* overlong 3-byte */
      "\xf0\x80\x80\xaf", /* overlong 4-byte */
      "\xed\xa0\x80",     /* surrogate U+D800 */
      "\xed\xbf\xbf",     /* surrogate U+DFFF */
      "\xf4\x90\x80\x80", /* above U+10FFFF */
      "\xf5\x80\x80\x80", /* never a lead byte */
      "\xfe",
      "\xff",
      "\xc3",         /* cut: the string ends */
      "\xe2\x82",     /* cut */
      "\xf0\x9f\x98", /* cut */
      "\xc3(",        /* lead byte then ASCII */
      "\xe2\x28\xa1",
  };
  for (size_t i = 0; i < sizeof bad_seqs / sizeof bad_seqs[0]; i++) {
    char j[128];
    snprintf(j, sizeof j, "{\"op\":\"ping\",\"id\":\"ab%s\"}", bad_seqs[i]);
    expect_err(j, 0, KX_E_BAD_REQUEST, "id: not valid UTF-8 at byte 21 of the header");
    assert_false(req.has_id); /* never echoed */
  }

  /* every field the daemon reads, and any other string, names where it is */
  static const struct {
    const char *path, *value, *needle;
  } cases[] = {
      {"op", "\"exp\xffort\"", "op: not valid UTF-8"},
      {"id", "\"\xff\"", "id: not valid UTF-8"},
      {"token", "\"s\xc3\"", "token: not valid UTF-8"},
      {"skeleton", "\"somaskel30\xed\xa0\x80\"", "skeleton: not valid UTF-8"},
      {"model", "\"Kimodo-SOMA\xc0\xaf\"", "model: not valid UTF-8"},
      {"output", "\"runs/\xe0\x80\xafwalk\"", "output: not valid UTF-8"},
      {"formats", "[\"npz\",\"bv\xf8h\"]", "formats[1]: not valid UTF-8"},
      {"g1_projection", "\"ex\x80\"", "g1_projection: not valid UTF-8"},
      {"arrays.posed_joints.dtype", "\"<f4\xff\"", "arrays.posed_joints.dtype: not valid UTF-8"},
      {"future", "{\"a\":[1,{\"b\":\"\xff\"}]}", "future.a[1].b: not valid UTF-8"},
      {"op", "\"exp\\u0000ort\"", "op: \\u0000 at byte"},
      {"id", "\"a\\u0000\"", "id: \\u0000"},
      {"token", "\"\\u0000\"", "token: \\u0000"},
      {"skeleton", "\"somaskel30\\u0000x\"", "skeleton: \\u0000"},
      {"output", "\"runs\\u0000/walk\"", "output: \\u0000"},
      {"formats", "[\"npz\\u0000\"]", "formats[0]: \\u0000"},
      {"arrays.global_rot_mats.dtype", "\"<f4\\u0000\"", "arrays.global_rot_mats.dtype: \\u0000"},
  };
  for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++)
    expect_mut(cases[i].path, cases[i].value, KX_E_BAD_REQUEST, cases[i].needle);

  /* keys: named by the object holding them */
  expect_err("{\"op\":\"ping\",\"\xff\":1}", 0, KX_E_BAD_REQUEST,
             "header: a key is not valid UTF-8 at byte 14");
  expect_err("{\"op\":\"ping\",\"x\\u0000\":1}", 0, KX_E_BAD_REQUEST,
             "header: a key holds \\u0000");
  expect_mut("arrays.x\xc3", "{\"dtype\":\"<f4\",\"shape\":[2],\"offset\":433200}",
             KX_E_BAD_REQUEST, "arrays: a key is not valid UTF-8");
  /* deeper than the levels named: the path is cut with "..." */
  expect_err("{\"op\":\"ping\",\"x\":[[[[[[[[[[\"\xff\"]]]]]]]]]]}", 0, KX_E_BAD_REQUEST,
             "x[0][0][0][0][0][0][0]...: not valid UTF-8");
  /* an escaped quote or backslash does not end the string early for the scan */
  expect_err("{\"op\":\"ping\",\"id\":\"a\\\"b\\\\\",\"token\":\"\xff\"}", 0, KX_E_BAD_REQUEST,
             "token: not valid UTF-8");
  /* the id is read after the string checks: a bad string elsewhere is not echoed with it */
  expect_err("{\"op\":\"ping\",\"id\":\"ok\",\"token\":\"\xff\"}", 0, KX_E_BAD_REQUEST, "token:");
  assert_false(req.has_id);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_strings),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
