/* Request validation: a valid export parses with every field, and each error this module
 * produces comes with its code and a message naming the field. Requests are built as
 * cJSON trees from one valid template and mutated one field at a time. */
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
#include "request.h"

/* The protocol example, with consistent offsets: [2,150,30,...] float32 + bool contacts. */
#define POSED_BYTES (2u * 150 * 30 * 3 * 4) /* 108000 */
#define GROT_BYTES (2u * 150 * 30 * 9 * 4)  /* 324000 */
#define FC_BYTES (2u * 150 * 4)             /* 1200 */
#define PAYLOAD (POSED_BYTES + GROT_BYTES + FC_BYTES)

static const char *const BASE =
    "{\"op\":\"export\",\"id\":\"gen-42\",\"skeleton\":\"somaskel30\","
    "\"fps\":30,\"output\":\"runs/walk\",\"formats\":[\"npz\",\"bvh\"],"
    "\"overwrite\":false,\"compress\":false,\"token\":\"s3cret\","
    "\"arrays\":{"
    "\"posed_joints\":{\"dtype\":\"<f4\",\"shape\":[2,150,30,3],\"offset\":0},"
    "\"global_rot_mats\":{\"dtype\":\"<f4\",\"shape\":[2,150,30,3,3],\"offset\":108000},"
    "\"foot_contacts\":{\"dtype\":\"|b1\",\"shape\":[2,150,4],\"offset\":432000}}}";

/* Where the raw value text goes: cJSON cannot print 1e999 or -0 as written. */
#define MARK "@@RAW@@"

/* Parses the template, sets (value != NULL) or deletes the dotted path, prints it with
 * the raw value text spliced in. */
static char *mutate(const char *base, const char *path, const char *value) {
  cJSON *root = cJSON_Parse(base);
  assert_non_null(root);
  if (path != NULL) {
    char buf[256];
    snprintf(buf, sizeof buf, "%s", path);
    cJSON *obj = root;
    char *key = buf, *dot;
    while ((dot = strchr(key, '.')) != NULL) {
      *dot = '\0';
      cJSON *next = cJSON_GetObjectItemCaseSensitive(obj, key);
      if (next == NULL)
        next = cJSON_AddObjectToObject(obj, key);
      obj = next;
      key = dot + 1;
    }
    cJSON_DeleteItemFromObjectCaseSensitive(obj, key);
    if (value != NULL)
      cJSON_AddStringToObject(obj, key, MARK);
  }
  char *text = cJSON_PrintUnformatted(root);
  cJSON_Delete(root);
  if (value != NULL && path != NULL) {
    char *m = strstr(text, "\"" MARK "\"");
    assert_non_null(m);
    size_t pre = (size_t)(m - text), ml = strlen(MARK) + 2;
    char *out = malloc(strlen(text) - ml + strlen(value) + 1);
    memcpy(out, text, pre);
    strcpy(out + pre, value);
    strcat(out, m + ml);
    cJSON_free(text);
    return out;
  }
  char *out = strdup(text);
  cJSON_free(text);
  return out;
}

/* Parses exactly strlen(json) bytes from a buffer with no NUL after them (ASan catches an
 * over-read). */
static int parse(const char *json, uint64_t payload, kx_request *req, kx_error *err) {
  size_t n = strlen(json);
  char *exact = malloc(n ? n : 1);
  memcpy(exact, json, n);
  kx_error_clear(err);
  int rc = kx_request_parse(exact, n, payload, req, err);
  free(exact);
  return rc;
}

static kx_request req; /* large; one per test program is enough */

static void expect_ok(const char *json, uint64_t payload) {
  kx_error err;
  int rc = parse(json, payload, &req, &err);
  if (rc != 0)
    fail_msg("unexpected %s: %s\n  for %s", kx_code_name(err.code), err.message, json);
}

static void expect_err(const char *json, uint64_t payload, kx_code code, const char *needle) {
  kx_error err;
  int rc = parse(json, payload, &req, &err);
  if (rc != -1 || err.code != code || strstr(err.message, needle) == NULL)
    fail_msg("want %s containing '%s', got rc %d %s: '%s'\n  for %s", kx_code_name(code), needle,
             rc, kx_code_name(err.code), err.message, json);
}

/* Mutates BASE at path and expects the given error. */
static void expect_mut(const char *path, const char *value, kx_code code, const char *needle) {
  char *j = mutate(BASE, path, value);
  expect_err(j, PAYLOAD, code, needle);
  free(j);
}

/* The payload has room after the template's arrays for an added one at offset PAYLOAD. */
static void expect_mut_ok(const char *path, const char *value) {
  char *j = mutate(BASE, path, value);
  expect_ok(j, PAYLOAD + 4096);
  free(j);
}

static void test_valid_export(void **state) {
  (void)state;
  expect_ok(BASE, PAYLOAD);
  assert_int_equal(req.op, KX_OP_EXPORT);
  assert_true(req.has_id);
  assert_string_equal(req.id, "gen-42");
  assert_true(req.has_token);
  assert_string_equal(req.token, "s3cret");
  assert_int_equal(req.skeleton, KX_SKEL_SOMA30);
  assert_true(req.fps == 30.0);
  assert_string_equal(req.output, "runs/walk");
  assert_true(req.formats_given);
  assert_int_equal(req.n_formats, 2);
  assert_string_equal(req.formats[0], "npz");
  assert_string_equal(req.formats[1], "bvh");
  assert_int_equal(req.overwrite, 0);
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
  assert_int_equal(req.n_formats, 0);

  const char *opts =
      "{\"op\":\"export\",\"skeleton\":\"g1skel34\",\"fps\":59.94,\"output\":\"g/x\","
      "\"formats\":[\"csv\",\"npz\",\"csv\"],\"overwrite\":true,\"compress\":true,"
      "\"csv_header\":true,\"amass_z_up\":false,\"g1_projection\":\"exact\","
      "\"betas\":[0.5,-1.25,3],\"future_key\":{\"ignored\":[1,2]},"
      "\"arrays\":{\"local_rot_mats\":{\"dtype\":\"<f8\",\"shape\":[10,34,3,3],\"offset\":0},"
      "\"root_positions\":{\"dtype\":\"<f4\",\"shape\":[10,3],\"offset\":24480},"
      "\"smooth_root_pos\":{\"dtype\":\"<f8\",\"shape\":[10,3],\"offset\":24600},"
      "\"global_root_heading\":{\"dtype\":\"<f4\",\"shape\":[10,2],\"offset\":24840},"
      "\"foot_contacts\":{\"dtype\":\"|u1\",\"shape\":[10,4],\"offset\":24920},"
      "\"my.extra-1\":{\"dtype\":\"|u1\",\"shape\":[7],\"offset\":24960},"
      "\"empty\":{\"dtype\":\"<f4\",\"shape\":[0,5],\"offset\":24967}}}";
  expect_ok(opts, 24967);
  assert_int_equal(req.skeleton, KX_SKEL_G1SKEL34);
  assert_true(req.fps == 59.94);
  assert_false(req.has_id);
  assert_false(req.has_token);
  assert_int_equal(req.n_formats, 2); /* deduplicated, order kept */
  assert_string_equal(req.formats[0], "csv");
  assert_string_equal(req.formats[1], "npz");
  assert_int_equal(req.overwrite, 1);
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
  /* names are only stored here: the daemon's format table judges them */
  expect_mut_ok("formats", "[\"npz\",\"npz\",\"gltf\"]");
  assert_int_equal(req.n_formats, 2);
  assert_string_equal(req.formats[1], "gltf");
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
             "foot_contacts: expected [B,T,4], got [2,150,2]");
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

/* complete and resample_fps are request options (not format options): typed, ranged, the
 * target bounded by the source rate, each key once. */
static void test_complete_resample(void **state) {
  (void)state;
  char *j = mutate(BASE, NULL, NULL);
  expect_ok(j, PAYLOAD);
  free(j);
  assert_int_equal(req.complete, 0);
  assert_true(req.resample_fps == 0.0);
  assert_true(req.fps == 30.0);

  j = mutate(BASE, "complete", "true");
  expect_ok(j, PAYLOAD);
  free(j);
  assert_int_equal(req.complete, 1);
  j = mutate(BASE, "resample_fps", "24");
  expect_ok(j, PAYLOAD);
  free(j);
  assert_true(req.resample_fps == 24.0);
  assert_true(req.fps == 30.0); /* fps stays the source rate */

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
      cmocka_unit_test(test_valid_export),
      cmocka_unit_test(test_options_and_defaults),
      cmocka_unit_test(test_ping_stats),
      cmocka_unit_test(test_bad_json),
      cmocka_unit_test(test_structure),
      cmocka_unit_test(test_wrong_types),
      cmocka_unit_test(test_field_values),
      cmocka_unit_test(test_skeleton_and_model),
      cmocka_unit_test(test_arrays_layout),
      cmocka_unit_test(test_dtypes),
      cmocka_unit_test(test_shapes),
      cmocka_unit_test(test_strings),
      cmocka_unit_test(test_complete_resample),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
