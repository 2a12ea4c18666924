/* s3_list.c and s3_get.c against a real Ceph RADOS Gateway (tests/s3/rgw_server.sh): a
 * listing in pages of 7 keys follows its continuation tokens to every object under the
 * prefix once, in key order, with their sizes, and nothing beside it; a GET returns the
 * object's bytes when they fit the bound, is too_large naming the key one byte over it (also
 * for an object far over, refused from its Content-Length), and a missing key is io_error
 * naming it. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>
#include <unistd.h>

#include "rgwtest.h"
#include "store/s3_read.h"

#define OK(call)                              \
  do {                                        \
    if ((call) < 0)                           \
      fail_msg("%s: %s", #call, err.message); \
  } while (0)

#define N_OBJECTS 25

static char g_dir[64];
static kx_s3_config g_cfg;

static void fill(uint8_t *p, size_t n, unsigned seed) {
  for (size_t i = 0; i < n; i++) p[i] = (uint8_t)((i * 131 + seed * 7) ^ (i >> 8));
}

static size_t size_of(int i) { return 100 + (size_t)i * 37; }

static int put(const char *key, const void *data, size_t n) {
  CURL *h = kx_s3_handle_new();
  kx_s3_request r = {.method = "PUT", .key = key, .body = data, .body_len = n};
  kx_s3_response resp;
  kx_error err;
  int rc = kx_s3_http(h, &g_cfg, &g_cfg.cred, &r, &resp, &err) == 0 && resp.status == 200 ? 0 : -1;
  kx_s3_response_free(&resp);
  curl_easy_cleanup(h);
  return rc;
}

static int group_setup(void **state) {
  (void)state;
  if (rgw_start_config(g_dir, "s3://kxtest/", &g_cfg) < 0)
    return -1;
  g_cfg.retries = 1;
  uint8_t buf[2048];
  for (int i = 0; i < N_OBJECTS; i++) {
    char key[64];
    snprintf(key, sizeof key, "read/k%02d.npz", N_OBJECTS - 1 - i); /* not sent in order */
    fill(buf, size_of(N_OBJECTS - 1 - i), (unsigned)(N_OBJECTS - 1 - i));
    if (put(key, buf, size_of(N_OBJECTS - 1 - i)) < 0)
      return -1;
  }
  /* beside the prefix: a sibling folder and a key that only starts like it */
  if (put("reading/x.npz", "x", 1) < 0 || put("read", "y", 1) < 0)
    return -1;
  uint8_t *big = calloc(1, 3u << 20);
  int rc = big ? put("big/large.npz", big, 3u << 20) : -1;
  free(big);
  return rc;
}

static int group_teardown(void **state) {
  (void)state;
  rgw_gateway(g_dir, "stop");
  return 0;
}

typedef struct seen {
  int n, stop_at;
  char keys[N_OBJECTS + 4][64];
  uint64_t sizes[N_OBJECTS + 4];
} seen;

static int on_object(void *ctx, const char *key, uint64_t size, kx_error *err) {
  seen *s = ctx;
  if (s->n == s->stop_at)
    return kx_fail(err, KX_E_INTERNAL, "stopped at %s", key);
  if (s->n < N_OBJECTS + 4) {
    snprintf(s->keys[s->n], sizeof s->keys[0], "%s", key);
    s->sizes[s->n] = size;
  }
  s->n++;
  return 0;
}

static void test_list_pages(void **state) {
  (void)state;
  kx_s3_reader *r;
  kx_error err;
  OK(kx_s3_reader_open(&g_cfg, &r, &err));
  for (int page = 0; page <= 7; page += 7) { /* 7 a page, then the server's default */
    seen s = {.stop_at = -1};
    OK(kx_s3_list(r, "read/", page, on_object, &s, &err));
    assert_int_equal(s.n, N_OBJECTS);
    for (int i = 0; i < N_OBJECTS; i++) {
      char want[64];
      snprintf(want, sizeof want, "read/k%02d.npz", i);
      assert_string_equal(s.keys[i], want);
      assert_int_equal(s.sizes[i], size_of(i));
    }
  }
  seen s = {.stop_at = 10};
  assert_int_equal(kx_s3_list(r, "read/", 7, on_object, &s, &err), -1);
  assert_int_equal(s.n, 10);
  assert_non_null(strstr(err.message, "stopped at read/k10.npz"));
  seen none = {.stop_at = -1};
  OK(kx_s3_list(r, "nothing-here/", 7, on_object, &none, &err));
  assert_int_equal(none.n, 0);
  kx_s3_reader_close(r);
}

static void test_get_bounded(void **state) {
  (void)state;
  kx_s3_reader *r;
  kx_error err;
  OK(kx_s3_reader_open(&g_cfg, &r, &err));
  uint8_t want[2048], *buf;
  size_t len, n = size_of(12);
  fill(want, n, 12);
  OK(kx_s3_get(r, "read/k12.npz", n, &buf, &len, &err)); /* exactly the bound */
  assert_int_equal(len, n);
  assert_memory_equal(buf, want, n);
  assert_int_equal(buf[len], 0);
  free(buf);
  assert_int_equal(kx_s3_get(r, "read/k12.npz", n - 1, &buf, &len, &err), -1);
  assert_int_equal(err.code, KX_E_TOO_LARGE);
  assert_non_null(strstr(err.message, "s3://kxtest/read/k12.npz"));
  assert_null(buf);
  assert_int_equal(kx_s3_get(r, "read", 0, &buf, &len, &err), -1); /* 1 byte, none left */
  assert_int_equal(err.code, KX_E_TOO_LARGE);
  OK(kx_s3_get(r, "read", 1, &buf, &len, &err));
  assert_int_equal(len, 1);
  assert_int_equal(buf[0], 'y');
  free(buf);
  assert_int_equal(kx_s3_get(r, "big/large.npz", 1u << 20, &buf, &len, &err), -1);
  assert_int_equal(err.code, KX_E_TOO_LARGE);
  assert_non_null(strstr(err.message, "big/large.npz"));
  assert_int_equal(kx_s3_get(r, "read/missing.npz", 1u << 20, &buf, &len, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "read/missing.npz"));
  assert_non_null(strstr(err.message, "404"));
  kx_s3_reader_close(r);
}

static void test_no_credentials(void **state) {
  (void)state;
  kx_s3_config cfg = g_cfg;
  memset(&cfg.cred, 0, sizeof cfg.cred);
  kx_s3_reader *r = (kx_s3_reader *)&cfg;
  kx_error err;
  assert_int_equal(kx_s3_reader_open(&cfg, &r, &err), -1);
  assert_null(r);
  assert_int_equal(err.code, KX_E_UNAUTHORIZED);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_list_pages),
      cmocka_unit_test(test_get_bounded),
      cmocka_unit_test(test_no_credentials),
  };
  return cmocka_run_group_tests(tests, group_setup, group_teardown);
}
