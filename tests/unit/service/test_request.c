/* request.c, request validation: a valid export parses with every field, and each error it
 * produces comes with its code and a message naming the field. Requests are built as cJSON
 * trees from one valid template and mutated one field at a time (requesttest.h; the arrays:
 * test_request_arrays.c, the strings: test_request_strings.c). */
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

static void test_valid_export(void **state) {
  (void)state;
  expect_ok(BASE, PAYLOAD);
  assert_int_equal(req.op, KX_OP_EXPORT);
  assert_true(req.has_id);
  assert_string_equal(req.id, "gen-42");
  assert_true(req.has_token);
  assert_string_equal(req.token, "s3cret");
  assert_int_equal(req.skeleton, KX_SKEL_SOMA30);
  assert_true(req.reqopts.fps == 30.0);
  assert_string_equal(req.output, "runs/walk");
  assert_true(req.formats_given);
  assert_int_equal(req.n_formats, 2);
  assert_string_equal(req.formats[0]->name, "npz"); /* their table rows */
  assert_string_equal(req.formats[1]->name, "bvh");
  assert_int_equal(req.reqopts.overwrite, 0);
  assert_int_equal(kx_options_bool(&req.options, "compress"), 0);
  assert_true(req.batched);
  assert_int_equal(req.B, 2);
  assert_int_equal(req.T, 150);
  assert_int_equal(req.J, 30);
  assert_int_equal(req.n_arrays, 3);
  /* defaults of the format options */
  assert_int_equal(kx_options_choice(&req.options, "g1_projection"), 0);
  assert_int_equal(kx_options_bool(&req.options, "csv_header"), 0);
  assert_int_equal(kx_options_bool(&req.options, "amass_z_up"), 1);
  int n_betas;
  assert_null(kx_options_floats(&req.options, "betas", &n_betas));
  assert_int_equal(n_betas, 0);

  const kx_array_desc *g = kx_request_array(&req, "global_rot_mats");
  assert_non_null(g);
  assert_int_equal(g->dtype, KX_DT_F4);
  assert_int_equal(g->ndim, 5);
  assert_int_equal(g->shape[0], 2);
  assert_int_equal(g->shape[4], 3);
  assert_int_equal(g->offset, 108000);
  assert_int_equal(g->nbytes, GROT_BYTES);
  const kx_array_desc *fc = kx_request_array(&req, "foot_contacts");
  assert_non_null(fc);
  assert_int_equal(fc->dtype, KX_DT_B1);
  assert_int_equal(fc->nbytes, FC_BYTES);
  assert_null(kx_request_array(&req, "local_rot_mats"));

  /* a larger payload than the arrays need is fine */
  expect_ok(BASE, PAYLOAD + 100);
}

static void test_options_and_defaults(void **state) {
  (void)state;
  char *j = mutate(BASE, "formats", NULL);
  expect_ok(j, PAYLOAD);
  free(j);
  assert_int_equal(req.formats_given, 0);
  assert_int_equal(req.n_formats, 1); /* somaskel30's defaults: npz */
  assert_string_equal(req.formats[0]->name, "npz");

  const char *opts =
      "{\"op\":\"export\",\"skeleton\":\"g1skel34\",\"fps\":59.94,\"output\":\"g/x\","
      "\"formats\":[\"csv\",\"npz\",\"csv\"],\"overwrite\":true,\"compress\":true,"
      "\"csv_header\":true,\"amass_z_up\":false,\"g1_projection\":\"exact\","
      "\"betas\":[0.5,-1.25,3],"
      "\"arrays\":{\"local_rot_mats\":{\"dtype\":\"<f8\",\"shape\":[10,34,3,3],\"offset\":0},"
      "\"root_positions\":{\"dtype\":\"<f4\",\"shape\":[10,3],\"offset\":24480},"
      "\"smooth_root_pos\":{\"dtype\":\"<f8\",\"shape\":[10,3],\"offset\":24600},"
      "\"global_root_heading\":{\"dtype\":\"<f4\",\"shape\":[10,2],\"offset\":24840},"
      "\"foot_contacts\":{\"dtype\":\"|u1\",\"shape\":[10,4],\"offset\":24920},"
      "\"my.extra-1\":{\"dtype\":\"|u1\",\"shape\":[7],\"offset\":24960},"
      "\"empty\":{\"dtype\":\"<f4\",\"shape\":[0,5],\"offset\":24967}}}";
  expect_ok(opts, 24967);
  assert_int_equal(req.skeleton, KX_SKEL_G1SKEL34);
  assert_true(req.reqopts.fps == 59.94);
  assert_false(req.has_id);
  assert_false(req.has_token);
  assert_int_equal(req.n_formats, 2); /* deduplicated, in table order */
  assert_string_equal(req.formats[0]->name, "npz");
  assert_string_equal(req.formats[1]->name, "csv");
  assert_int_equal(req.reqopts.overwrite, 1);
  assert_int_equal(kx_options_bool(&req.options, "compress"), 1);
  assert_int_equal(kx_options_bool(&req.options, "csv_header"), 1);
  assert_int_equal(kx_options_bool(&req.options, "amass_z_up"), 0);
  assert_int_equal(kx_options_choice(&req.options, "g1_projection"), 1);
  int n_betas;
  const float *betas = kx_options_floats(&req.options, "betas", &n_betas);
  assert_int_equal(n_betas, 3);
  assert_true(betas[1] == -1.25f);
  assert_false(req.batched);
  assert_int_equal(req.B, 1);
  assert_int_equal(req.T, 10);
  assert_int_equal(req.J, 34);
  assert_int_equal(req.n_arrays, 7);
  assert_int_equal(kx_request_array(&req, "local_rot_mats")->nbytes, 10 * 34 * 9 * 8);
  assert_int_equal(kx_request_array(&req, "my.extra-1")->nbytes, 7);
  assert_int_equal(kx_request_array(&req, "empty")->nbytes, 0);

  expect_mut_ok("g1_projection", "\"kimodo\"");
  assert_int_equal(kx_options_choice(&req.options, "g1_projection"), 0);
  expect_mut_ok("fps", "1000");
  expect_mut_ok("fps", "0.5");
  /* a key this daemon does not know is refused, not left at a default: named, with the
   * nearest known key suggested and every known one listed, nearest first */
  expect_mut("bvh_eular", "\"continuous\"", KX_E_BAD_REQUEST,
             "bvh_eular: unknown key; did you mean bvh_euler? (known, nearest first: bvh_euler, "
             "bvh_rest");
  expect_mut("future_key", "{\"x\":[1,2]}", KX_E_BAD_REQUEST, "future_key: unknown key (known");
  expect_mut("Overwrite", "true", KX_E_BAD_REQUEST, "did you mean overwrite?");
}

static void test_ping_stats(void **state) {
  (void)state;
  expect_ok("{\"op\":\"ping\"}", 0);
  assert_int_equal(req.op, KX_OP_PING);
  assert_false(req.has_id);
  /* export fields are not looked at for ping */
  expect_ok("{\"op\":\"ping\",\"id\":\"p1\",\"skeleton\":5,\"arrays\":[]}", 0);
  assert_int_equal(req.op, KX_OP_PING);
  assert_string_equal(req.id, "p1");
  expect_ok(" {\"op\" : \"stats\", \"token\":\"t\"}\r\n", 0);
  assert_int_equal(req.op, KX_OP_STATS);
  assert_true(req.has_token);
  assert_string_equal(req.token, "t");
}

static void test_bad_json(void **state) {
  (void)state;
  expect_err("{", 0, KX_E_BAD_JSON, "header");
  expect_err("{\"op\":\"ping\",}", 0, KX_E_BAD_JSON, "not valid JSON");
  expect_err("{\"op\":\"ping\"} {}", 0, KX_E_BAD_JSON, "trailing");
  expect_err("", 0, KX_E_BAD_JSON, "header");
  kx_error err;
  const char nul[] = "{\"op\":\"ping\"}\0";
  assert_int_equal(kx_request_parse(nul, sizeof nul - 1, 0, &req, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_JSON);
  assert_non_null(strstr(err.message, "NUL byte"));
  /* control characters cJSON lets through but JSON forbids: raw inside a string, and
   * between tokens anything but space, tab, CR, LF */
  expect_err("{\x01\"op\":\"ping\"}", 0, KX_E_BAD_JSON, "control character 0x01 at byte 1");
  expect_err("\x0b{\"op\":\"ping\"}", 0, KX_E_BAD_JSON, "0x0b at byte 0 is not JSON whitespace");
  expect_err("{\"op\":\"ping\",\"id\":\"a\x1f\"}", 0, KX_E_BAD_JSON,
             "id: raw control character 0x1f at byte 20 of the header (JSON strings need \\u001f)");
  expect_err("{\"op\":\"ping\",\"a\tb\":1}", 0, KX_E_BAD_JSON, "header: a key holds a raw control");
  expect_err("[\"\n\"]", 0, KX_E_BAD_JSON, "[0]: raw control character 0x0a");
  expect_ok("{\"op\":\"ping\",\"id\":\"a\\u0001\\t\\n\"}\r\n\t ", 0); /* escaped, they are fine */
  assert_string_equal(req.id, "a\x01\t\n");
  expect_ok(" \t\r\n{ \"op\" :\n\t\"ping\" }", 0);
  /* bytes past json_len are not read: a valid prefix of a longer buffer parses */
  const char longer[] = "{\"op\":\"ping\"}garbage";
  assert_int_equal(kx_request_parse(longer, 13, 0, &req, &err), 0);
}

static void test_structure(void **state) {
  (void)state;
  expect_err("[1,2]", 0, KX_E_BAD_REQUEST, "must be a JSON object");
  expect_err("\"op\"", 0, KX_E_BAD_REQUEST, "must be a JSON object");
  expect_err("{}", 0, KX_E_BAD_REQUEST, "op: required");
  expect_err("{\"op\":\"frobnicate\",\"id\":\"x1\"}", 0, KX_E_UNKNOWN_OP, "frobnicate");
  assert_true(req.has_id); /* the id survives a failure, for the error reply */
  assert_string_equal(req.id, "x1");
  expect_err("{\"op\":\"Ping\"}", 0, KX_E_UNKNOWN_OP, "op");
  expect_err("{\"op\":\"ping\",\"op\":\"export\"}", 0, KX_E_BAD_REQUEST,
             "op: given more than once");
  expect_err("{\"op\":\"ping\",\"id\":\"a\\u0000b\"}", 0, KX_E_BAD_REQUEST, "\\u0000");
  /* an escaped backslash before u0000 is no NUL */
  expect_ok("{\"op\":\"ping\",\"id\":\"a\\\\u0000b\"}", 0);
  assert_string_equal(req.id, "a\\u0000b");
  char id[300];
  memset(id, 'i', sizeof id);
  id[0] = '"';
  strcpy(id + 257, "\"");
  char *j = mutate("{\"op\":\"ping\"}", "id", id);
  expect_err(j, 0, KX_E_BAD_REQUEST, "id: longer than 255");
  free(j);
  id[256] = '"';
  id[257] = '\0';
  j = mutate("{\"op\":\"ping\"}", "id", id); /* 255 bytes: fits */
  expect_ok(j, 0);
  assert_int_equal(strlen(req.id), 255);
  free(j);

  expect_mut("output", NULL, KX_E_BAD_REQUEST, "output: required");
  expect_mut("arrays", NULL, KX_E_BAD_REQUEST, "arrays: required");
  expect_mut("arrays.posed_joints.dtype", NULL, KX_E_BAD_REQUEST, "posed_joints.dtype: required");
  expect_mut("arrays.posed_joints.shape", NULL, KX_E_BAD_REQUEST, "posed_joints.shape: required");
  expect_mut("arrays.posed_joints.offset", NULL, KX_E_BAD_REQUEST, "posed_joints.offset: required");
  expect_mut("skeleton", NULL, KX_E_BAD_REQUEST, "skeleton: required (or model)");
  expect_err("{\"op\":\"export\",\"output\":\"x\",\"skeleton\":\"g1skel34\","
             "\"arrays\":{\"posed_joints\":{\"dtype\":\"<f4\",\"shape\":[10,34,3],\"offset\":0}}}",
             4080, KX_E_BAD_REQUEST, "local_rot_mats or global_rot_mats");
  expect_err("{\"op\":\"export\",\"output\":\"x\",\"skeleton\":\"g1skel34\",\"arrays\":{}}", 0,
             KX_E_BAD_REQUEST, "local_rot_mats or global_rot_mats");
}

/* A wrong JSON type for every field is bad_request naming the field. */
static void test_wrong_types(void **state) {
  (void)state;
  static const struct {
    const char *path, *value, *needle;
  } cases[] = {
      {"id", "5", "id:"},
      {"token", "true", "token:"},
      {"op", "1", "op:"},
      {"op", "null", "op:"},
      {"skeleton", "30", "skeleton:"},
      {"model", "[]", "model:"},
      {"fps", "\"30\"", "fps:"},
      {"output", "1", "output:"},
      {"output", "{}", "output:"},
      {"formats", "\"npz\"", "formats:"},
      {"formats", "[\"npz\",1]", "formats[1]"},
      {"overwrite", "1", "overwrite:"},
      {"compress", "\"yes\"", "compress:"},
      {"csv_header", "null", "csv_header:"},
      {"amass_z_up", "0", "amass_z_up:"},
      {"g1_projection", "true", "g1_projection:"},
      {"betas", "1", "betas:"},
      {"betas", "[1,\"2\"]", "betas[1]"},
      {"arrays", "[]", "arrays:"},
      {"arrays.posed_joints", "3", "posed_joints:"},
      {"arrays.posed_joints.dtype", "4", "posed_joints.dtype"},
      {"arrays.posed_joints.shape", "\"x\"", "posed_joints.shape"},
      {"arrays.posed_joints.shape", "[2,\"150\",30,3]", "posed_joints.shape[1]"},
      {"arrays.posed_joints.offset", "\"0\"", "posed_joints.offset"},
  };
  for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++)
    expect_mut(cases[i].path, cases[i].value, KX_E_BAD_REQUEST, cases[i].needle);
}

static void test_field_values(void **state) {
  (void)state;
  expect_mut("fps", "0", KX_E_BAD_REQUEST, "fps");
  expect_mut("fps", "-30", KX_E_BAD_REQUEST, "fps");
  expect_mut("fps", "1000.5", KX_E_BAD_REQUEST, "fps");
  /* regressions/fuzz_motion/fps_denormal: an fps this small passed, and the BVH exporter
   * then answered internal (1/fps is infinite) */
  expect_mut("fps", "5e-324", KX_E_BAD_REQUEST, "fps: must be >= 0.001");
  expect_mut("fps", "1e-310", KX_E_BAD_REQUEST, "fps");
  expect_mut("fps", "0.000999", KX_E_BAD_REQUEST, "fps");
  expect_mut_ok("fps", "0.001");
  expect_mut("fps", "1e999", KX_E_BAD_REQUEST, "fps");
  expect_mut("output", "\"\"", KX_E_BAD_PATH, "output");
  char out[KX_STEM_MAX + 3];
  memset(out, 'a', sizeof out);
  out[0] = '"';
  strcpy(out + KX_STEM_MAX + 1, "\""); /* 1024 characters: one too many */
  expect_mut("output", out, KX_E_BAD_PATH, "output: longer than 1023");
  out[KX_STEM_MAX] = '"';
  out[KX_STEM_MAX + 1] = '\0';
  expect_mut_ok("output", out);
  expect_mut("formats", "[]", KX_E_BAD_REQUEST, "formats: must not be empty");
  expect_mut("formats", "[\"a\",\"b\",\"c\",\"d\",\"e\",\"f\",\"g\",\"h\",\"i\"]", KX_E_BAD_REQUEST,
             "formats: more than 8");
  expect_mut("formats", "[\"npz\",\"averyveryverylongformatname\"]", KX_E_UNSUPPORTED_FORMAT,
             "formats[1]");
  /* the format table judges the names, here at the header: unknown, or not the skeleton's */
  expect_mut("formats", "[\"npz\",\"npz\",\"gltf\"]", KX_E_UNSUPPORTED_FORMAT,
             "formats: 'gltf' is not a known format (somaskel30 supports npz, bvh, glb, fbx)");
  expect_mut("formats", "[\"nope\"]", KX_E_UNSUPPORTED_FORMAT, "'nope' is not a known format");
  expect_mut("formats", "[\"NPZ\"]", KX_E_UNSUPPORTED_FORMAT, "names are lower case: 'npz'?");
  expect_mut("formats", "[\"npz\",\"csv\"]", KX_E_UNSUPPORTED_FORMAT,
             "formats: 'csv' is not supported for somaskel30");
  expect_mut_ok("formats", "[\"npz\",\"npz\",\"glb\"]");
  assert_int_equal(req.n_formats, 2);
  assert_string_equal(req.formats[1]->name, "glb");
  expect_mut("g1_projection", "\"fast\"", KX_E_BAD_REQUEST, "g1_projection");
  expect_mut("betas", "[]", KX_E_BAD_REQUEST, "betas");
  expect_mut("betas", "[1e999]", KX_E_BAD_VALUES, "betas[0]");
  expect_mut("betas", "[1e39]", KX_E_BAD_VALUES, "betas[0]"); /* not a float32 */
  char betas[301 * 2 + 3], *p = betas;
  *p++ = '[';
  for (int i = 0; i < 301; i++) p += sprintf(p, "%s1", i ? "," : "");
  strcpy(p, "]");
  expect_mut("betas", betas, KX_E_BAD_REQUEST, "betas");
  strcpy(p - 2, "]"); /* 300: the limit */
  expect_mut_ok("betas", betas);
  int n_betas;
  kx_options_floats(&req.options, "betas", &n_betas);
  assert_int_equal(n_betas, 300);
}

static void test_skeleton_and_model(void **state) {
  (void)state;
  expect_mut("skeleton", "\"somaskel31\"", KX_E_UNKNOWN_SKELETON, "skeleton");
  expect_mut("skeleton", "\"SOMASKEL30\"", KX_E_UNKNOWN_SKELETON, "skeleton");
  char *j = mutate(BASE, "skeleton", NULL);
  char *k = mutate(j, "model", "\"Kimodo-Foo-v1\"");
  expect_err(k, PAYLOAD, KX_E_UNKNOWN_SKELETON, "model");
  free(k);
  k = mutate(j, "model", "\"kimodo-soma-rp-v1.1\""); /* case-insensitive; J=30 picks soma30 */
  expect_ok(k, PAYLOAD);
  assert_int_equal(req.skeleton, KX_SKEL_SOMA30);
  assert_int_equal(req.J, 30);
  free(k);
  free(j);
  /* both given and agreeing */
  expect_mut_ok("model", "\"Kimodo-SOMA-RP-v1\"");
  assert_int_equal(req.skeleton, KX_SKEL_SOMA30);
  /* both given, disagreeing */
  expect_mut("model", "\"Kimodo-G1-SEED-v1\"", KX_E_BAD_REQUEST, "model");
  expect_mut("model", "\"Kimodo-SMPLX-RP-v1\"", KX_E_BAD_REQUEST, "skeleton \"somaskel30\"");

  /* SOMA model on 77 joints */
  const char *m77 =
      "{\"op\":\"export\",\"model\":\"Kimodo-SOMA-RP-v1\",\"output\":\"o\","
      "\"arrays\":{\"global_rot_mats\":{\"dtype\":\"<f4\",\"shape\":[5,77,3,3],\"offset\":0}}}";
  expect_ok(m77, 5 * 77 * 36);
  assert_int_equal(req.skeleton, KX_SKEL_SOMA77);
  assert_int_equal(req.J, 77);
  assert_false(req.batched);
  /* SOMA model, another joint count */
  const char *m50 =
      "{\"op\":\"export\",\"model\":\"Kimodo-SOMA-RP-v1\",\"output\":\"o\","
      "\"arrays\":{\"global_rot_mats\":{\"dtype\":\"<f4\",\"shape\":[5,50,3,3],\"offset\":0}}}";
  expect_err(m50, 5 * 50 * 36, KX_E_BAD_SHAPE, "global_rot_mats");
  /* SOMA model: the arrays must agree on the joint count they picked */
  const char *mix =
      "{\"op\":\"export\",\"model\":\"Kimodo-SOMA-RP-v1\",\"output\":\"o\","
      "\"arrays\":{\"global_rot_mats\":{\"dtype\":\"<f4\",\"shape\":[5,77,3,3],\"offset\":0},"
      "\"posed_joints\":{\"dtype\":\"<f4\",\"shape\":[5,30,3],\"offset\":13860}}}";
  expect_err(mix, 13860 + 1800, KX_E_BAD_SHAPE, "posed_joints");
  /* G1 and SMPL-X models fix the skeleton */
  const char *g1 =
      "{\"op\":\"export\",\"model\":\"Kimodo-G1-SEED-v1\",\"output\":\"o\","
      "\"arrays\":{\"local_rot_mats\":{\"dtype\":\"<f4\",\"shape\":[5,34,3,3],\"offset\":0}}}";
  expect_ok(g1, 5 * 34 * 36);
  assert_int_equal(req.skeleton, KX_SKEL_G1SKEL34);
  const char *sx =
      "{\"op\":\"export\",\"model\":\"Kimodo-SMPLX-RP-v1\",\"output\":\"o\","
      "\"arrays\":{\"local_rot_mats\":{\"dtype\":\"<f4\",\"shape\":[5,34,3,3],\"offset\":0}}}";
  expect_err(sx, 5 * 34 * 36, KX_E_BAD_SHAPE,
             "local_rot_mats: expected [T,22,3,3], got [5,34,3,3]; 34 joints fit g1skel34");
}

/* complete and resample_fps are request options (not format options): typed, ranged, the
 * target bounded by the source rate, each key once. */
static void test_complete_resample(void **state) {
  (void)state;
  char *j = mutate(BASE, NULL, NULL);
  expect_ok(j, PAYLOAD);
  free(j);
  assert_int_equal(req.reqopts.complete, 0);
  assert_true(req.reqopts.resample_fps == 0.0);
  assert_true(req.reqopts.fps == 30.0);

  j = mutate(BASE, "complete", "true");
  expect_ok(j, PAYLOAD);
  free(j);
  assert_int_equal(req.reqopts.complete, 1);
  j = mutate(BASE, "resample_fps", "24");
  expect_ok(j, PAYLOAD);
  free(j);
  assert_true(req.reqopts.resample_fps == 24.0);
  assert_true(req.reqopts.fps == 30.0); /* fps stays the source rate */

  expect_mut("complete", "1", KX_E_BAD_REQUEST, "complete: must be true or false");
  expect_mut("resample_fps", "\"24\"", KX_E_BAD_REQUEST, "resample_fps: must be a number");
  expect_mut("resample_fps", "0", KX_E_BAD_REQUEST, "resample_fps: must be >= 0.001");
  expect_mut("resample_fps", "1001", KX_E_BAD_REQUEST,
             "resample_fps: must be >= 0.001 and <= 1000, got 1001");
  expect_mut("resample_fps", "241", KX_E_BAD_REQUEST,
             "resample_fps: 241 is more than 8 times fps (30)");
  expect_mut_ok("resample_fps", "240");
  expect_err("{\"op\":\"export\",\"complete\":true,\"complete\":false}", 0, KX_E_BAD_REQUEST,
             "complete: given more than once");
  expect_err("{\"op\":\"export\",\"resample_fps\":24,\"resample_fps\":24}", 0, KX_E_BAD_REQUEST,
             "resample_fps: given more than once");

  /* the account grows with the frames resampling makes, not with a rate that thins them */
  j = mutate(BASE, NULL, NULL);
  expect_ok(j, PAYLOAD);
  free(j);
  const uint64_t plain = kx_request_footprint(&req);
  j = mutate(BASE, "resample_fps", "240");
  expect_ok(j, PAYLOAD);
  free(j);
  const uint64_t up = kx_request_footprint(&req);
  j = mutate(BASE, "resample_fps", "15");
  expect_ok(j, PAYLOAD);
  free(j);
  const uint64_t down = kx_request_footprint(&req);
  if (!(up > 2 * plain && down >= plain && down < up))
    fail_msg("footprints: plain %llu, x8 %llu, /2 %llu", (unsigned long long)plain,
             (unsigned long long)up, (unsigned long long)down);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_valid_export),      cmocka_unit_test(test_options_and_defaults),
      cmocka_unit_test(test_ping_stats),        cmocka_unit_test(test_bad_json),
      cmocka_unit_test(test_structure),         cmocka_unit_test(test_wrong_types),
      cmocka_unit_test(test_field_values),      cmocka_unit_test(test_skeleton_and_model),
      cmocka_unit_test(test_complete_resample),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
