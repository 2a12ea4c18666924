/* The two ends of the wire together: the export header libkxclient builds is one the
 * daemon's own request parser accepts as is (the only unit test that links both kxclient
 * and kxservice; each alone is tested in client/ and service/). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "kxclient.h"
#include "request.h"

static const char *const fmts[] = {"npz", "bvh"};

static void test_export_header_parses(void **state) {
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
  uint64_t pj = 2 * 150 * 30 * 3 * 4, gr = 2 * 150 * 30 * 9 * 4;

  kx_request *req = calloc(1, sizeof *req);
  assert_non_null(req);
  int rc = kx_request_parse(json, strlen(json), plen, req, &err);
  if (rc != 0)
    fail_msg("kx_request_parse refused the client's header: %s: %s", kx_code_name(err.code),
             err.message);
  assert_int_equal(req->op, KX_OP_EXPORT);
  assert_int_equal(req->skeleton, KX_SKEL_SOMA30);
  assert_int_equal(req->B, 2);
  assert_int_equal(req->T, 150);
  assert_int_equal(req->n_arrays, 3);
  assert_true(kx_request_array(req, "foot_contacts")->offset == pj + gr);
  free(req);
  free(json);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_export_header_parses),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
