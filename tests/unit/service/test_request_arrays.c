/* request_arrays.c: the header's arrays (their layout in the payload, dtypes, shapes
 * against the skeleton and one another), each error with its code and the field named. */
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

static void test_arrays_layout(void **state) {
  (void)state;
  /* outside the payload */
  expect_err(BASE, PAYLOAD - 1, KX_E_BAD_REQUEST,
             "foot_contacts: bytes [432000, 433200) outside payload of 433199 bytes");
  expect_mut("arrays.posed_joints.offset", "9007199254740992", KX_E_BAD_REQUEST,
             "posed_joints: bytes");
  /* overlap names both */
  expect_mut("arrays.foot_contacts.offset", "107000", KX_E_BAD_REQUEST, "overlap");
  expect_mut("arrays.foot_contacts.offset", "107000", KX_E_BAD_REQUEST, "posed_joints");
  expect_mut("arrays.foot_contacts.offset", "107000", KX_E_BAD_REQUEST, "foot_contacts");
  /* touching is not overlapping; an empty array overlaps nothing */
  expect_mut_ok("arrays.z", "{\"dtype\":\"|u1\",\"shape\":[2,0],\"offset\":100}");
  expect_mut("arrays.posed_joints.offset", "-4", KX_E_BAD_REQUEST, "posed_joints.offset");
  expect_mut("arrays.posed_joints.offset", "1.5", KX_E_BAD_REQUEST, "posed_joints.offset");
  /* names */
  expect_mut("arrays.bad/name", "{\"dtype\":\"|u1\",\"shape\":[2],\"offset\":0}", KX_E_BAD_REQUEST,
             "bad/name");
  char longname[80];
  memset(longname, 'n', 64);
  strcpy(longname, "arrays.");
  memset(longname + 7, 'n', 64);
  longname[7 + 64] = '\0';
  expect_mut(longname, "{\"dtype\":\"|u1\",\"shape\":[2],\"offset\":0}", KX_E_BAD_REQUEST,
             "arrays: name");
  longname[7 + 63] = '\0'; /* 63 bytes: fits */
  expect_mut_ok(longname, "{\"dtype\":\"|u1\",\"shape\":[2,0],\"offset\":433200}");
  /* a name given twice */
  char *j = mutate(BASE, NULL, NULL);
  char *dup = malloc(strlen(j) + 100);
  size_t cut = strlen(j) - 2; /* before the closing "}}" */
  memcpy(dup, j, cut);
  strcpy(dup + cut, ",\"foot_contacts\":{\"dtype\":\"|b1\",\"shape\":[2,150,4],\"offset\":0}}}");
  expect_err(dup, PAYLOAD, KX_E_BAD_REQUEST, "foot_contacts: given more than once");
  free(dup);
  free(j);
  /* too many arrays */
  char big[8192], *p = big;
  p += sprintf(p, "{\"op\":\"export\",\"skeleton\":\"g1skel34\",\"output\":\"o\",\"arrays\":{"
                  "\"local_rot_mats\":{\"dtype\":\"<f4\",\"shape\":[1,34,3,3],\"offset\":0}");
  for (int i = 0; i < KX_MAX_ARRAYS; i++)
    p += sprintf(p, ",\"x%d\":{\"dtype\":\"|u1\",\"shape\":[1],\"offset\":%d}", i, 1224 + i);
  strcpy(p, "}}");
  expect_err(big, 2000, KX_E_BAD_REQUEST, "arrays: 33 arrays");
}

static void test_dtypes(void **state) {
  (void)state;
  expect_mut("arrays.posed_joints.dtype", "\"<i4\"", KX_E_BAD_DTYPE, "posed_joints");
  expect_mut("arrays.posed_joints.dtype", "\"<b1\"", KX_E_BAD_DTYPE, "posed_joints");
  expect_mut("arrays.posed_joints.dtype", "\">f4\"", KX_E_BAD_DTYPE, "posed_joints");
  expect_mut("arrays.global_rot_mats.dtype", "\"|u1\"", KX_E_BAD_DTYPE, "global_rot_mats");
  expect_mut("arrays.foot_contacts.dtype", "\"<f4\"", KX_E_BAD_DTYPE, "foot_contacts");
  expect_mut_ok("arrays.foot_contacts.dtype", "\"|u1\"");
  /* extras take any of the four */
  expect_mut_ok("arrays.extra", "{\"dtype\":\"<f8\",\"shape\":[2,5],\"offset\":433200}");
  expect_mut("arrays.extra", "{\"dtype\":\"<u2\",\"shape\":[2,5],\"offset\":433200}",
             KX_E_BAD_DTYPE, "extra");

  assert_int_equal(kx_dtype_size(KX_DT_F4), 4);
  assert_int_equal(kx_dtype_size(KX_DT_F8), 8);
  assert_int_equal(kx_dtype_size(KX_DT_B1), 1);
  assert_int_equal(kx_dtype_size(KX_DT_U1), 1);
  assert_string_equal(kx_dtype_name(KX_DT_F8), "<f8");
  assert_string_equal(kx_dtype_name(KX_DT_B1), "|b1");
  assert_null(kx_dtype_name((kx_dtype)9));
  assert_string_equal(kx_skel_name(KX_SKEL_SOMA77), "somaskel77");
  assert_string_equal(kx_skel_name(KX_SKEL_SMPLX22), "smplx22");
  assert_null(kx_skel_name(KX_SKEL_COUNT));
  assert_int_equal(kx_skel_joints(KX_SKEL_SOMA30), 30);
  assert_int_equal(kx_skel_joints(KX_SKEL_SOMA77), 77);
  assert_int_equal(kx_skel_joints(KX_SKEL_G1SKEL34), 34);
  assert_int_equal(kx_skel_joints(KX_SKEL_SMPLX22), 22);
}

static void test_shapes(void **state) {
  (void)state;
  /* The protocol's own example message */
  expect_mut("arrays.global_rot_mats.shape", "[2,150,30,9]", KX_E_BAD_SHAPE,
             "global_rot_mats: expected [B,T,30,3,3], got [2,150,30,9]");
  /* explicit skeleton fixes J */
  expect_mut("arrays.posed_joints.shape", "[2,150,31,3]", KX_E_BAD_SHAPE,
             "posed_joints: expected [B,T,30,3], got [2,150,31,3]; no skeleton has 31 joints "
             "(somaskel30 30, somaskel77 77, g1skel34 34, smplx22 22)");
  expect_mut("arrays.global_rot_mats.shape", "[2,150,77,3,3]", KX_E_BAD_SHAPE,
             "global_rot_mats: expected [B,T,30,3,3], got [2,150,77,3,3]; 77 joints fit "
             "somaskel77");
  /* wrong trailing dims */
  expect_mut("arrays.foot_contacts.shape", "[2,150,2]", KX_E_BAD_SHAPE,
             "foot_contacts: expected [B,T,4|6], got [2,150,2]");
  expect_mut("arrays.posed_joints.shape", "[2,150,30,4]", KX_E_BAD_SHAPE, "posed_joints");
  /* B and T at least 1 */
  char *j = mutate(BASE, "arrays.posed_joints.shape", "[0,150,30,3]");
  char *k = mutate(j, "arrays.global_rot_mats.shape", "[0,150,30,3,3]");
  char *l = mutate(k, "arrays.foot_contacts.shape", "[0,150,4]");
  expect_err(l, PAYLOAD, KX_E_BAD_SHAPE, "B must be at least 1");
  free(j), free(k), free(l);
  j = mutate(BASE, "arrays.posed_joints.shape", "[2,0,30,3]");
  k = mutate(j, "arrays.global_rot_mats.shape", "[2,0,30,3,3]");
  l = mutate(k, "arrays.foot_contacts.shape", "[2,0,4]");
  expect_err(l, PAYLOAD, KX_E_BAD_SHAPE, "T must be at least 1");
  free(j), free(k), free(l);
  /* batched and unbatched mixed */
  expect_mut("arrays.foot_contacts.shape", "[150,4]", KX_E_BAD_SHAPE,
             "foot_contacts: shape [150,4] is unbatched");
  /* T and B disagreeing */
  expect_mut("arrays.foot_contacts.shape", "[2,100,4]", KX_E_BAD_SHAPE, "foot_contacts: T=100");
  expect_mut("arrays.foot_contacts.shape", "[1,150,4]", KX_E_BAD_SHAPE, "foot_contacts: B=1");
  /* dimension values */
  expect_mut("arrays.posed_joints.shape", "[]", KX_E_BAD_SHAPE, "posed_joints: shape must have");
  expect_mut("arrays.posed_joints.shape", "[1,1,1,1,1,1,1,1,1]", KX_E_BAD_SHAPE,
             "posed_joints: shape must have");
  expect_mut("arrays.posed_joints.shape", "[2,-150,30,3]", KX_E_BAD_SHAPE, "posed_joints.shape[1]");
  expect_mut("arrays.posed_joints.shape", "[2,1.5,30,3]", KX_E_BAD_SHAPE, "posed_joints.shape[1]");
  expect_mut("arrays.posed_joints.shape", "[2,9007199254740994,30,3]", KX_E_BAD_SHAPE,
             "posed_joints.shape[1]");
  /* byte size overflow */
  expect_mut("arrays.x", "{\"dtype\":\"<f8\",\"shape\":[2,9007199254740992,4096],\"offset\":0}",
             KX_E_BAD_SHAPE, "x: shape too large");
  /* extras in a batch are split along B */
  expect_mut("arrays.x", "{\"dtype\":\"<f4\",\"shape\":[3,5],\"offset\":433200}", KX_E_BAD_SHAPE,
             "x: leading dimension");
  expect_mut_ok("arrays.x", "{\"dtype\":\"<f4\",\"shape\":[2],\"offset\":433200}");
  assert_int_equal(kx_request_array(&req, "x")->nbytes, 8);
  /* a single wrong array with nothing to compare against lists both layouts */
  const char *one =
      "{\"op\":\"export\",\"skeleton\":\"smplx22\",\"output\":\"o\","
      "\"arrays\":{\"local_rot_mats\":{\"dtype\":\"<f4\",\"shape\":[9,22,9],\"offset\":0}}}";
  expect_err(one, 9 * 22 * 36, KX_E_BAD_SHAPE,
             "local_rot_mats: expected [B,T,22,3,3] or [T,22,3,3], got [9,22,9]");
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_arrays_layout),
      cmocka_unit_test(test_dtypes),
      cmocka_unit_test(test_shapes),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
