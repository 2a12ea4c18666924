/* The S3 root lease against a real Ceph RADOS Gateway (tests/s3/rgw_server.sh): a prefix
 * equal to, inside or around a held one is refused naming it, a sibling is not; a lease
 * of a process gone from this host (in our pid namespace) is taken over at once, one from
 * another pid namespace or another host is not while fresh; release deletes the lease. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>
#include <sys/wait.h>
#include <unistd.h>

#include "store/s3_http.h"
#include "store/s3_lock.h"
#include "rgwtest.h"
#include "testutil.h"

static char g_dir[64];
static kx_s3_config g_cfg;

static int group_setup(void **state) {
  (void)state;
  if (rgw_start_config(g_dir, "s3://kxtest/x", &g_cfg) < 0)
    return -1;
  return 0;
}

static int group_teardown(void **state) {
  (void)state;
  rgw_gateway(g_dir, "stop");
  return 0;
}

/* kx_s3_lock_take on prefix; its result, *err's message in msg. */
static int take(const char *prefix, kx_s3_lock **l, char *msg, size_t cap) {
  kx_s3_config cfg = g_cfg;
  snprintf(cfg.prefix, sizeof cfg.prefix, "%s", prefix);
  kx_error err;
  kx_error_clear(&err);
  *l = NULL;
  int rc = kx_s3_lock_take(&cfg, l, &err);
  snprintf(msg, cap, "%s", err.message);
  return rc;
}

static long request(const char *method, const char *key, const char *body) {
  CURL *h = kx_s3_handle_new();
  kx_s3_request r = {
      .method = method, .key = key, .body = body, .body_len = body ? strlen(body) : 0};
  kx_s3_response resp;
  kx_error err;
  assert_int_equal(kx_s3_http(h, &g_cfg, &g_cfg.cred, &r, &resp, &err), 0);
  long status = resp.status;
  kx_s3_response_free(&resp);
  curl_easy_cleanup(h);
  return status;
}

static void test_nested_refused_both_ways(void **state) {
  (void)state;
  char msg[512];
  kx_s3_lock *a, *other;
  assert_int_equal(take("lk/a/", &a, msg, sizeof msg), 0);
  assert_int_equal(take("lk/a/b/", &other, msg, sizeof msg), -1);
  assert_non_null(strstr(msg, "'s3://kxtest/lk/a/b/' lies inside 's3://kxtest/lk/a/'"));
  assert_int_equal(take("lk/", &other, msg, sizeof msg), -1);
  assert_non_null(strstr(msg, "'s3://kxtest/lk/' lies around 's3://kxtest/lk/a/'"));
  assert_int_equal(take("", &other, msg, sizeof msg), -1);
  assert_int_equal(take("lk/a/", &other, msg, sizeof msg), -1);
  assert_non_null(strstr(msg, "already using output root 's3://kxtest/lk/a/'"));
  kx_s3_lock *sibling;
  assert_int_equal(take("lk/ab/", &sibling, msg, sizeof msg), 0);
  kx_s3_lock_release(sibling);
  kx_s3_lock_release(a);
  assert_int_equal(request("GET", KX_S3_LOCK_AREA "lk/a/.lock", NULL), 404);
  assert_int_equal(take("lk/a/b/", &a, msg, sizeof msg), 0); /* released: free again */
  assert_int_equal(kx_s3_lock_lost(a), 0);
  kx_s3_lock_release(a);
}

/* A lease body as a holder writes it. */
static void lease(const char *key, const char *host, const char *boot, long pid) {
  char body[512];
  snprintf(body, sizeof body,
           "root=s3://kxtest/x\nowner=0123\nhost=%s\nboot=%s\npid=%ld\nstart=1\n", host, boot, pid);
  assert_int_equal(request("PUT", key, body), 200);
}

static void test_dead_holder_here_taken_over(void **state) {
  (void)state;
  char host[128] = "", id[64] = "", ns[64] = "", boot[160], msg[512];
  gethostname(host, sizeof host);
  FILE *f = fopen("/proc/sys/kernel/random/boot_id", "r");
  assert_non_null(f);
  assert_non_null(fgets(id, sizeof id, f));
  fclose(f);
  id[strcspn(id, "\n")] = 0;
  assert_true(readlink("/proc/self/ns/pid", ns, sizeof ns - 1) > 0);
  snprintf(boot, sizeof boot, "%s %s", id, ns); /* as the lease says where its pid lives */
  pid_t child = fork();
  if (child == 0)
    _exit(0);
  waitpid(child, NULL, 0); /* gone: its pid names no process (or another one) */
  lease(KX_S3_LOCK_AREA "dead/.lock", host, boot, (long)child);
  lease(KX_S3_LOCK_AREA "ns/.lock", host, id, (long)child); /* another pid namespace */
  kx_s3_lock *fresh;
  assert_int_equal(take("ns/", &fresh, msg, sizeof msg), -1); /* not judged by its pid */
  kx_s3_lock *l;
  assert_int_equal(take("dead/", &l, msg, sizeof msg), 0);
  kx_s3_lock_release(l);

  lease(KX_S3_LOCK_AREA "far/.lock", "another-host", "another-boot", 1);
  assert_int_equal(take("far/sub/", &l, msg, sizeof msg), -1); /* fresh: live */
  assert_non_null(strstr(msg, "host another-host, pid 1"));
  assert_int_equal(request("GET", KX_S3_LOCK_AREA "far/.lock", NULL), 200); /* untouched */
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_nested_refused_both_ways),
      cmocka_unit_test(test_dead_holder_here_taken_over),
  };
  return cmocka_run_group_tests(tests, group_setup, group_teardown);
}
