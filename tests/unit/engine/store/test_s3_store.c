/* The S3 store against a real Ceph RADOS Gateway (tests/s3/rgw_server.sh): nothing is
 * visible before commit, bytes round-trip (also across parts), exists/overwrite, abort and
 * recover leave no incomplete upload, a wrong secret is unauthorized, a stopped gateway is
 * an io_error and the next transaction works once it is back. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>
#include <unistd.h>

#include "store/s3_http.h"
#include "store/s3_sign.h"
#include "store/s3_xml.h"
#include "store/store.h"
#include "rgwtest.h"
#include "testutil.h"

/* A call that must succeed; on failure the store's message says why. */
#define OK(call)                              \
  do {                                        \
    if ((call) < 0)                           \
      fail_msg("%s: %s", #call, err.message); \
  } while (0)

static char g_dir[64];
static kx_s3_config g_cfg;
static int g_prefix_n;

static int group_setup(void **state) {
  (void)state;
  strcpy(g_dir, "/tmp/kx-rgw-XXXXXX");
  if (!mkdtemp(g_dir))
    return -1;
  if (rgw_gateway(g_dir, "start") != 0) {
    fprintf(stderr, "rgw_server.sh start failed (scripts/setup.sh installs radosgw)\n");
    return -1;
  }
  char endpoint[128], region[32];
  if (rgw_env(g_dir, "S3_ENDPOINT", endpoint, sizeof endpoint) < 0 ||
      rgw_env(g_dir, "S3_REGION", region, sizeof region) < 0)
    return -1;
  kx_error err;
  if (kx_s3_config_init(&g_cfg, "s3://kxtest/unit", endpoint, region, &err) < 0)
    return -1;
  g_cfg.retries = 1; /* the outage test waits through every retry */
  if (rgw_env(g_dir, "S3_ACCESS_KEY", g_cfg.cred.access_key, sizeof g_cfg.cred.access_key) < 0 ||
      rgw_env(g_dir, "S3_SECRET_KEY", g_cfg.cred.secret_key, sizeof g_cfg.cred.secret_key) < 0)
    return -1;
  return 0;
}

static int group_teardown(void **state) {
  (void)state;
  rgw_gateway(g_dir, "stop");
  return 0;
}

/* A store on a prefix of its own, so tests do not see each other's objects. */
static kx_store *open_store(kx_s3_config *cfg) {
  *cfg = g_cfg;
  snprintf(cfg->prefix, sizeof cfg->prefix, "unit/t%d/", ++g_prefix_n);
  kx_store *s;
  kx_error err;
  OK(kx_store_s3_open(cfg, &s, &err));
  return s;
}

/* GET of an object: its status, and its bytes in *resp. */
static long get(const kx_s3_config *cfg, const char *key, kx_s3_response *resp) {
  CURL *h = kx_s3_handle_new();
  kx_s3_request r = {.method = "GET", .key = key};
  kx_error err;
  assert_int_equal(kx_s3_http(h, cfg, &cfg->cred, &r, resp, &err), 0);
  curl_easy_cleanup(h);
  return resp->status;
}

/* Incomplete uploads under the config's prefix. */
static int uploads(const kx_s3_config *cfg) {
  CURL *h = kx_s3_handle_new();
  char q[2048];
  kx_s3_param p[] = {{"uploads", ""}, {"prefix", cfg->prefix}};
  assert_true(kx_s3_query(p, 2, q, sizeof q) > 0);
  kx_s3_request r = {.method = "GET", .query = q};
  kx_s3_response resp;
  kx_error err;
  assert_int_equal(kx_s3_http(h, cfg, &cfg->cred, &r, &resp, &err), 0);
  assert_int_equal(resp.status, 200);
  kx_s3_upload_page page;
  assert_int_equal(kx_s3_xml_upload_page(resp.body, resp.len, &page), 0);
  int n = page.n;
  kx_s3_upload_page_free(&page);
  kx_s3_response_free(&resp);
  curl_easy_cleanup(h);
  return n;
}

static void fill(uint8_t *p, size_t n, unsigned seed) {
  for (size_t i = 0; i < n; i++) p[i] = (uint8_t)((i * 2654435761u + seed) >> 13);
}

/* Writes one file of n bytes into the transaction. */
static int put_file(kx_store_txn *t, const char *rel, const uint8_t *data, size_t n,
                    kx_error *err) {
  kx_store_file *f;
  if (kx_store_open(t, rel, &f, err) < 0)
    return -1;
  int ok = 1;
  for (size_t off = 0; off < n && ok; off += 100000) /* in exporter-sized writes */
    ok = kx_sink_write(kx_store_sink(f), data + off, n - off < 100000 ? n - off : 100000, err) == 0;
  return kx_store_finish(t, f, ok, err);
}

static void key_of(const kx_s3_config *cfg, const char *rel, char *key) {
  int n = snprintf(key, KX_S3_KEY_MAX, "%s%s", cfg->prefix, rel);
  assert_true(n > 0 && n < KX_S3_KEY_MAX);
}

static void test_commit_publishes_all_bytes(void **state) {
  (void)state;
  kx_s3_config cfg;
  kx_store *s = open_store(&cfg);
  size_t big_n = (8u << 20) + 12345, small_n = 777; /* two parts, one part */
  uint8_t *big = malloc(big_n), small[777];
  fill(big, big_n, 1);
  fill(small, small_n, 2);
  kx_store_txn *t;
  kx_error err;
  OK(kx_store_begin(s, 0, &t, &err));
  OK(kx_store_check(t, "clip/a.npz", &err));
  OK(kx_store_check(t, "clip/b.bvh", &err));
  OK(put_file(t, "clip/a.npz", big, big_n, &err));
  OK(put_file(t, "clip/b.bvh", small, small_n, &err));
  char key[KX_S3_KEY_MAX];
  kx_s3_response resp;
  key_of(&cfg, "clip/a.npz", key);
  assert_int_equal(get(&cfg, key, &resp), 404); /* sent, but not visible */
  kx_s3_response_free(&resp);
  assert_int_equal(uploads(&cfg), 2);
  OK(kx_store_commit(t, &err));
  kx_store_txn_free(t);
  assert_int_equal(get(&cfg, key, &resp), 200);
  assert_int_equal(resp.len, big_n);
  assert_memory_equal(resp.body, big, big_n);
  kx_s3_response_free(&resp);
  key_of(&cfg, "clip/b.bvh", key);
  assert_int_equal(get(&cfg, key, &resp), 200);
  assert_int_equal(resp.len, small_n);
  assert_memory_equal(resp.body, small, small_n);
  kx_s3_response_free(&resp);
  assert_int_equal(uploads(&cfg), 0);
  char uri[KX_S3_KEY_MAX + 64], want[KX_S3_KEY_MAX + 64];
  snprintf(want, sizeof want, "s3://kxtest/%sclip/b.bvh", cfg.prefix);
  assert_true(kx_store_uri(s, "clip/b.bvh", uri, sizeof uri) > 0);
  assert_string_equal(uri, want);
  free(big);
  kx_store_close(s);
}

static void test_exists_and_overwrite(void **state) {
  (void)state;
  kx_s3_config cfg;
  kx_store *s = open_store(&cfg);
  uint8_t one[100], two[200];
  fill(one, sizeof one, 3);
  fill(two, sizeof two, 4);
  kx_store_txn *t;
  kx_error err;
  OK(kx_store_begin(s, 0, &t, &err));
  OK(put_file(t, "x.csv", one, sizeof one, &err));
  OK(kx_store_commit(t, &err));
  kx_store_txn_free(t);

  OK(kx_store_begin(s, 0, &t, &err));
  assert_int_equal(kx_store_check(t, "x.csv", &err), -1);
  assert_int_equal(err.code, KX_E_EXISTS);
  assert_non_null(strstr(err.message, "s3://kxtest/"));
  kx_store_abort(t);
  kx_store_txn_free(t);

  OK(kx_store_begin(s, 1, &t, &err));
  OK(kx_store_check(t, "x.csv", &err));
  OK(put_file(t, "x.csv", two, sizeof two, &err));
  OK(kx_store_commit(t, &err));
  kx_store_txn_free(t);
  char key[KX_S3_KEY_MAX];
  key_of(&cfg, "x.csv", key);
  kx_s3_response resp;
  assert_int_equal(get(&cfg, key, &resp), 200);
  assert_int_equal(resp.len, sizeof two);
  assert_memory_equal(resp.body, two, sizeof two);
  kx_s3_response_free(&resp);
  kx_store_close(s);
}

/* Another writer creates a key between our check and our commit: without overwrite the
 * commit must not replace it, and the request's other object must not stay published. */
static void test_key_created_meanwhile(void **state) {
  (void)state;
  kx_s3_config cfg;
  kx_store *s = open_store(&cfg);
  uint8_t ours[300], theirs[50];
  fill(ours, sizeof ours, 5);
  fill(theirs, sizeof theirs, 6);
  kx_store_txn *t, *u;
  kx_error err;
  OK(kx_store_begin(s, 0, &t, &err));
  OK(kx_store_check(t, "a.npz", &err));
  OK(kx_store_check(t, "b.npz", &err));
  OK(put_file(t, "a.npz", ours, sizeof ours, &err));
  OK(put_file(t, "b.npz", ours, sizeof ours, &err));
  OK(kx_store_begin(s, 0, &u, &err));
  OK(put_file(u, "b.npz", theirs, sizeof theirs, &err));
  OK(kx_store_commit(u, &err));
  kx_store_txn_free(u);
  assert_int_equal(kx_store_commit(t, &err), -1);
  assert_int_equal(err.code, KX_E_EXISTS);
  kx_store_txn_free(t);
  char key[KX_S3_KEY_MAX];
  kx_s3_response resp;
  key_of(&cfg, "b.npz", key);
  assert_int_equal(get(&cfg, key, &resp), 200);
  assert_int_equal(resp.len, sizeof theirs); /* theirs, not replaced */
  assert_memory_equal(resp.body, theirs, sizeof theirs);
  kx_s3_response_free(&resp);
  key_of(&cfg, "a.npz", key);
  assert_int_equal(get(&cfg, key, &resp), 404); /* ours, taken back */
  kx_s3_response_free(&resp);
  assert_int_equal(uploads(&cfg), 0);
  kx_store_close(s);
}

static void test_abort_and_recover_leave_no_upload(void **state) {
  (void)state;
  kx_s3_config cfg;
  kx_store *s = open_store(&cfg);
  uint8_t data[1000];
  fill(data, sizeof data, 7);
  kx_store_txn *t;
  kx_error err;
  OK(kx_store_begin(s, 0, &t, &err));
  OK(put_file(t, "gone.npz", data, sizeof data, &err));
  kx_store_abort(t);
  kx_store_txn_free(t);
  assert_int_equal(uploads(&cfg), 0);
  /* a crash: uploads started, never completed nor aborted */
  OK(kx_store_begin(s, 0, &t, &err));
  OK(put_file(t, "crash1.npz", data, sizeof data, &err));
  OK(put_file(t, "crash2.npz", data, sizeof data, &err));
  kx_store_txn_free(t);
  assert_int_equal(uploads(&cfg), 2);
  kx_store_close(s);
  kx_store *again;
  OK(kx_store_s3_open(&cfg, &again, &err));
  assert_int_equal(kx_store_recover(again, &err), 2);
  assert_int_equal(uploads(&cfg), 0);
  char key[KX_S3_KEY_MAX];
  kx_s3_response resp;
  key_of(&cfg, "crash1.npz", key);
  assert_int_equal(get(&cfg, key, &resp), 404);
  kx_s3_response_free(&resp);
  kx_store_close(again);
}

static void test_wrong_secret_is_unauthorized(void **state) {
  (void)state;
  kx_s3_config cfg;
  kx_store *s = open_store(&cfg);
  kx_s3_credentials bad = cfg.cred;
  bad.secret_key[0] = bad.secret_key[0] == 'x' ? 'y' : 'x';
  kx_store_s3_set_credentials(s, &bad);
  uint8_t data[10] = {0};
  kx_store_txn *t;
  kx_error err;
  OK(kx_store_begin(s, 0, &t, &err));
  assert_int_equal(kx_store_check(t, "no.npz", &err), -1);
  assert_int_equal(err.code, KX_E_UNAUTHORIZED);
  assert_non_null(strstr(err.message, "S3"));
  assert_int_equal(put_file(t, "no.npz", data, sizeof data, &err), -1);
  assert_int_equal(err.code, KX_E_UNAUTHORIZED);
  assert_non_null(strstr(err.message, "SignatureDoesNotMatch"));
  kx_store_abort(t);
  kx_store_txn_free(t);
  kx_store_s3_set_credentials(s, &cfg.cred); /* and back, as SIGHUP would */
  OK(kx_store_begin(s, 0, &t, &err));
  OK(put_file(t, "yes.npz", data, sizeof data, &err));
  OK(kx_store_commit(t, &err));
  kx_store_txn_free(t);
  assert_int_equal(uploads(&cfg), 0);
  kx_store_close(s);
}

static void test_gateway_down_then_back(void **state) {
  (void)state;
  kx_s3_config cfg;
  kx_store *s = open_store(&cfg);
  uint8_t data[500];
  fill(data, sizeof data, 8);
  kx_store_txn *t;
  kx_error err;
  OK(kx_store_begin(s, 0, &t, &err));
  OK(put_file(t, "mid.npz", data, sizeof data, &err));
  assert_int_equal(rgw_gateway(g_dir, "stop-rgw"), 0);
  assert_int_equal(kx_store_commit(t, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "S3"));
  kx_store_txn_free(t);
  assert_int_equal(rgw_gateway(g_dir, "start-rgw"), 0);
  char key[KX_S3_KEY_MAX];
  kx_s3_response resp;
  key_of(&cfg, "mid.npz", key);
  assert_int_equal(get(&cfg, key, &resp), 404);
  kx_s3_response_free(&resp);
  OK(kx_store_begin(s, 0, &t, &err));
  OK(put_file(t, "mid.npz", data, sizeof data, &err));
  OK(kx_store_commit(t, &err));
  kx_store_txn_free(t);
  assert_int_equal(kx_store_recover(s, &err), 1); /* the upload the outage stranded */
  assert_int_equal(get(&cfg, key, &resp), 200);
  assert_memory_equal(resp.body, data, sizeof data);
  kx_s3_response_free(&resp);
  kx_store_close(s);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_commit_publishes_all_bytes),
      cmocka_unit_test(test_exists_and_overwrite),
      cmocka_unit_test(test_key_created_meanwhile),
      cmocka_unit_test(test_abort_and_recover_leave_no_upload),
      cmocka_unit_test(test_wrong_secret_is_unauthorized),
      cmocka_unit_test(test_gateway_down_then_back),
  };
  return cmocka_run_group_tests(tests, group_setup, group_teardown);
}
