/* export_header.c: the export header libkxclient builds (fields, array offsets, what is
 * left out, extra options, refused arrays, the 2^53 limits of JSON numbers). */
#include <errno.h>
#include <netinet/in.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmocka.h>

#include <cjson/cJSON.h>

#include "kxclient.h"
#include "kxp.h"

static const char *const fmts[] = {"npz", "bvh"};

/* ---- header building --------------------------------------------------- */

static void check_array(const cJSON *arrays, const char *name, const char *dtype, const int *shape,
                        int ndim, double offset) {
  const cJSON *a = cJSON_GetObjectItemCaseSensitive(arrays, name);
  assert_non_null(a);
  assert_string_equal(cJSON_GetObjectItemCaseSensitive(a, "dtype")->valuestring, dtype);
  const cJSON *sh = cJSON_GetObjectItemCaseSensitive(a, "shape");
  assert_true(cJSON_IsArray(sh));
  assert_int_equal(cJSON_GetArraySize(sh), ndim);
  for (int d = 0; d < ndim; d++)
    assert_int_equal((int)cJSON_GetArrayItem(sh, d)->valuedouble, shape[d]);
  assert_true(cJSON_GetObjectItemCaseSensitive(a, "offset")->valuedouble == offset);
}

static void test_export_header_fields_and_offsets(void **state) {
  (void)state;
  /* Only the layout matters for the header; the data pointer is never read here. */
  static uint8_t dummy[1];
  kx_client_array arr[3] = {
      {.name = "posed_joints", .dtype = "<f4", .ndim = 4, .shape = {2, 150, 30, 3}, .data = dummy},
      {.name = "global_rot_mats",
       .dtype = "<f4",
       .ndim = 5,
       .shape = {2, 150, 30, 3, 3},
       .data = dummy},
      {.name = "foot_contacts", .dtype = "|b1", .ndim = 3, .shape = {2, 150, 4}, .data = dummy},
  };
  kx_export_opts o = {.skeleton = "somaskel30",
                      .fps = 30,
                      .output = "runs/walk",
                      .formats = fmts,
                      .n_formats = 2,
                      .overwrite = 1,
                      .compress = 0,
                      .token = "s3cret",
                      .id = "gen-42"};
  char *json;
  uint64_t plen;
  kx_error err;
  assert_int_equal(kx_client_export_header(arr, 3, &o, &json, &plen, &err), 0);
  uint64_t pj = 2 * 150 * 30 * 3 * 4, gr = 2 * 150 * 30 * 9 * 4, fc = 2 * 150 * 4;
  assert_true(plen == pj + gr + fc);

  cJSON *h = cJSON_Parse(json);
  assert_non_null(h);
  assert_string_equal(cJSON_GetObjectItemCaseSensitive(h, "op")->valuestring, "export");
  assert_string_equal(cJSON_GetObjectItemCaseSensitive(h, "id")->valuestring, "gen-42");
  assert_string_equal(cJSON_GetObjectItemCaseSensitive(h, "skeleton")->valuestring, "somaskel30");
  assert_null(cJSON_GetObjectItemCaseSensitive(h, "model"));
  assert_true(cJSON_GetObjectItemCaseSensitive(h, "fps")->valuedouble == 30);
  assert_string_equal(cJSON_GetObjectItemCaseSensitive(h, "output")->valuestring, "runs/walk");
  const cJSON *f = cJSON_GetObjectItemCaseSensitive(h, "formats");
  assert_int_equal(cJSON_GetArraySize(f), 2);
  assert_string_equal(cJSON_GetArrayItem(f, 0)->valuestring, "npz");
  assert_string_equal(cJSON_GetArrayItem(f, 1)->valuestring, "bvh");
  assert_true(cJSON_IsTrue(cJSON_GetObjectItemCaseSensitive(h, "overwrite")));
  assert_true(cJSON_IsFalse(cJSON_GetObjectItemCaseSensitive(h, "compress")));
  assert_string_equal(cJSON_GetObjectItemCaseSensitive(h, "token")->valuestring, "s3cret");
  const cJSON *arrays = cJSON_GetObjectItemCaseSensitive(h, "arrays");
  assert_int_equal(cJSON_GetArraySize(arrays), 3);
  check_array(arrays, "posed_joints", "<f4", (int[]){2, 150, 30, 3}, 4, 0);
  check_array(arrays, "global_rot_mats", "<f4", (int[]){2, 150, 30, 3, 3}, 5, (double)pj);
  check_array(arrays, "foot_contacts", "|b1", (int[]){2, 150, 4}, 3, (double)(pj + gr));

  /* that the daemon's parser accepts it as is: wire/test_client_header.c */
  cJSON_Delete(h);
  free(json);
}

static void test_export_header_omits_unset_fields(void **state) {
  (void)state;
  static float data[10 * 34 * 9];
  kx_client_array arr = {
      .name = "local_rot_mats", .dtype = "<f4", .ndim = 4, .shape = {10, 34, 3, 3}, .data = data};
  kx_export_opts o = {.model = "Kimodo-G1-SEED-v1", .output = "g1", .n_formats = -1};
  char *json;
  uint64_t plen;
  kx_error err;
  assert_int_equal(kx_client_export_header(&arr, 1, &o, &json, &plen, &err), 0);
  assert_true(plen == sizeof data);
  cJSON *h = cJSON_Parse(json);
  assert_non_null(h);
  assert_string_equal(cJSON_GetObjectItemCaseSensitive(h, "model")->valuestring,
                      "Kimodo-G1-SEED-v1");
  assert_null(cJSON_GetObjectItemCaseSensitive(h, "skeleton"));
  assert_null(cJSON_GetObjectItemCaseSensitive(h, "fps"));
  assert_null(cJSON_GetObjectItemCaseSensitive(h, "formats"));
  assert_null(cJSON_GetObjectItemCaseSensitive(h, "token"));
  assert_null(cJSON_GetObjectItemCaseSensitive(h, "id"));
  cJSON_Delete(h);
  free(json);

  /* n_formats 0 with a list pointer: an explicit empty list (which the daemon refuses). */
  o.formats = fmts;
  o.n_formats = 0;
  assert_int_equal(kx_client_export_header(&arr, 1, &o, &json, &plen, &err), 0);
  h = cJSON_Parse(json);
  const cJSON *f = cJSON_GetObjectItemCaseSensitive(h, "formats");
  assert_true(cJSON_IsArray(f));
  assert_int_equal(cJSON_GetArraySize(f), 0);
  cJSON_Delete(h);
  free(json);
}

static void test_export_header_extra_options(void **state) {
  (void)state;
  static float data[3 * 22 * 9];
  kx_client_array arr = {
      .name = "local_rot_mats", .dtype = "<f4", .ndim = 4, .shape = {3, 22, 3, 3}, .data = data};
  kx_export_opts o = {.skeleton = "smplx22",
                      .fps = 30,
                      .output = "s",
                      .n_formats = -1,
                      .extra_json = "{\"fps\": 60, \"amass_z_up\": false, \"betas\": [0.5, 1]}"};
  char *json;
  uint64_t plen;
  kx_error err;
  assert_int_equal(kx_client_export_header(&arr, 1, &o, &json, &plen, &err), 0);
  cJSON *h = cJSON_Parse(json);
  /* An extra key replaces the built one and appears once. */
  int n_fps = 0;
  for (const cJSON *it = h->child; it; it = it->next) n_fps += strcmp(it->string, "fps") == 0;
  assert_int_equal(n_fps, 1);
  assert_true(cJSON_GetObjectItemCaseSensitive(h, "fps")->valuedouble == 60);
  assert_true(cJSON_IsFalse(cJSON_GetObjectItemCaseSensitive(h, "amass_z_up")));
  assert_int_equal(cJSON_GetArraySize(cJSON_GetObjectItemCaseSensitive(h, "betas")), 2);
  assert_string_equal(cJSON_GetObjectItemCaseSensitive(h, "skeleton")->valuestring, "smplx22");
  cJSON_Delete(h);
  free(json);

  /* "arrays" cannot come from extra: it would no longer describe the payload. */
  o.extra_json = "{\"betas\": [1], \"arrays\": {}}";
  json = (char *)&json;
  assert_int_equal(kx_client_export_header(&arr, 1, &o, &json, &plen, &err), -1);
  assert_null(json);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  assert_non_null(strstr(err.message, "extra_json.arrays"));

  /* Text that is not JSON, or JSON that is not an object, names extra_json. */
  const char *bad[] = {"{\"fps\": ", "[1, 2]", "{} trailing", ""};
  kx_code want[] = {KX_E_BAD_JSON, KX_E_BAD_REQUEST, KX_E_BAD_JSON, KX_E_BAD_JSON};
  for (size_t i = 0; i < sizeof bad / sizeof *bad; i++) {
    o.extra_json = bad[i];
    assert_int_equal(kx_client_export_header(&arr, 1, &o, &json, &plen, &err), -1);
    assert_int_equal(err.code, want[i]);
    assert_non_null(strstr(err.message, "extra_json"));
  }
}

static void test_export_header_refuses_bad_arrays(void **state) {
  (void)state;
  static float data[4];
  kx_export_opts o = {.skeleton = "somaskel30", .output = "x", .n_formats = -1};
  char *json;
  uint64_t plen;
  kx_error err;

  kx_client_array bad_dtype = {
      .name = "posed_joints", .dtype = "float32", .ndim = 1, .shape = {4}, .data = data};
  assert_int_equal(kx_client_export_header(&bad_dtype, 1, &o, &json, &plen, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_DTYPE);
  assert_non_null(strstr(err.message, "posed_joints"));

  kx_client_array dup[2] = {
      {.name = "a", .dtype = "<f4", .ndim = 1, .shape = {2}, .data = data},
      {.name = "a", .dtype = "<f4", .ndim = 1, .shape = {2}, .data = data + 2},
  };
  assert_int_equal(kx_client_export_header(dup, 2, &o, &json, &plen, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  assert_non_null(strstr(err.message, "twice"));

  kx_client_array nodims = {.name = "a", .dtype = "<f4", .ndim = 0, .data = data};
  assert_int_equal(kx_client_export_header(&nodims, 1, &o, &json, &plen, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_SHAPE);

  kx_export_opts no_out = {.skeleton = "somaskel30", .n_formats = -1};
  assert_int_equal(kx_client_export_header(dup, 1, &no_out, &json, &plen, &err), -1);
  assert_non_null(strstr(err.message, "output"));
}

/* Shape entries and offsets are JSON numbers: above 2^53 they would be rounded, so the
 * client refuses them; a payload whose size wraps 64 bits is refused as well. */
static void test_export_header_limits_2_53(void **state) {
  (void)state;
  static uint8_t dummy[1];
  const uint64_t p53 = UINT64_C(1) << 53;
  kx_export_opts o = {.skeleton = "somaskel30", .output = "x", .n_formats = -1};
  char *json;
  uint64_t plen;
  kx_error err;

  /* Exactly 2^53 is allowed, as a dimension and as an offset, and written exactly. */
  kx_client_array edge[2] = {
      {.name = "a", .dtype = "|u1", .ndim = 1, .shape = {p53}, .data = dummy},
      {.name = "b", .dtype = "|u1", .ndim = 1, .shape = {1}, .data = dummy},
  };
  assert_int_equal(kx_client_export_header(edge, 2, &o, &json, &plen, &err), 0);
  assert_true(plen == p53 + 1);
  cJSON *h = cJSON_Parse(json);
  const cJSON *arrays = cJSON_GetObjectItemCaseSensitive(h, "arrays");
  const cJSON *b = cJSON_GetObjectItemCaseSensitive(arrays, "b");
  assert_true(cJSON_GetObjectItemCaseSensitive(b, "offset")->valuedouble == (double)p53);
  /* (cJSON's own number printing writes 2^53 as 9.00719925474099e+15) */
  assert_non_null(strstr(json, "9007199254740992"));
  cJSON_Delete(h);
  free(json);

  kx_client_array dim[1] = {
      {.name = "big", .dtype = "|u1", .ndim = 2, .shape = {1, p53 + 1}, .data = dummy},
  };
  assert_int_equal(kx_client_export_header(dim, 1, &o, &json, &plen, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_SHAPE);
  assert_non_null(strstr(err.message, "big"));
  assert_non_null(strstr(err.message, "2^53"));

  /* The third array would start at 2^53 + 1. */
  kx_client_array off[3] = {
      edge[0],
      edge[1],
      {.name = "c", .dtype = "|u1", .ndim = 1, .shape = {1}, .data = dummy},
  };
  assert_int_equal(kx_client_export_header(off, 3, &o, &json, &plen, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  assert_non_null(strstr(err.message, "arrays.c.offset"));

  /* Each array fits 64 bits, their sum does not: 2^53 + (2^32 - 1)^2 > 2^64 - 1. */
  kx_client_array wrap[2] = {
      edge[0],
      {.name = "w", .dtype = "|u1", .ndim = 2, .shape = {UINT32_MAX, UINT32_MAX}, .data = dummy},
  };
  assert_int_equal(kx_client_export_header(wrap, 2, &o, &json, &plen, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_SHAPE);
  assert_non_null(strstr(err.message, "arrays.w"));
  assert_non_null(strstr(err.message, "overflow"));
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_export_header_fields_and_offsets),
      cmocka_unit_test(test_export_header_omits_unset_fields),
      cmocka_unit_test(test_export_header_extra_options),
      cmocka_unit_test(test_export_header_refuses_bad_arrays),
      cmocka_unit_test(test_export_header_limits_2_53),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
