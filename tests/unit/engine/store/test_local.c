/* local.c's start-up sweep: kx_store_recover removes the temporaries a crash left below
 * the root (never through a link, never a look-alike name), and only those. Every test
 * works in its own mkdtemp root under /tmp. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmocka.h>

#include "fsutil.h"
#include "store/path.h"
#include "store/stage.h"
#include "store/store.h"
#include "storetest.h"

/* ---- start-up sweep ------------------------------------------------------------------ */

/* The local store's start-up recovery on the root (what the daemon runs before serving). */
static int recover(const kx_test_root *r) {
  kx_store *store;
  kx_error err;
  assert_int_equal(kx_store_local_open(r->path, 0, &store, &err), 0);
  int n = kx_store_recover(store, &err);
  kx_store_close(store);
  return n;
}

static void test_remove_temporaries(void **state) {
  kx_test_root *r = *state;
  char outside[256];
  snprintf(outside, sizeof outside, "/tmp/kx-outside-XXXXXX");
  assert_non_null(mkdtemp(outside));
  char p[512];
  snprintf(p, sizeof p, "%s/" KX_TMP_PREFIX "outside", outside);
  FILE *f = fopen(p, "w");
  assert_non_null(f);
  fclose(f);

  kx_test_put_dir(r->path, "a");
  kx_test_put_dir(r->path, "a/b");
  kx_test_put_dir(r->path, "a/b/c");
  kx_test_put_dir(r->path, KX_TMP_PREFIX "dir");
  kx_test_put_file(r->path, KX_TMP_PREFIX "1-0-top.npz", "t");
  kx_test_put_file(r->path, "a/" KX_TMP_PREFIX "1-1-x.npz", "t");
  kx_test_put_file(r->path, "a/b/c/" KX_TMP_PREFIX "2-9-y.bvh", "t");
  kx_test_put_file(r->path, KX_TMP_PREFIX "dir/" KX_TMP_PREFIX "inner", "t");
  kx_test_put_file(r->path, "keep.npz", "k");
  kx_test_put_file(r->path, "a/b/x" KX_TMP_PREFIX "not-a-prefix", "k");
  kx_test_put_file(r->path, "a/b/c/.kxtmp", "k"); /* prefix without its dash */
  kx_test_put_link(r->path, KX_TMP_PREFIX "link", "keep.npz");
  kx_test_put_link(r->path, "a/out", outside);
  assert_int_equal(recover(r), 4);
  char *after = kx_test_snapshot(r->path, 0);
  assert_string_equal(after, "d " KX_TMP_PREFIX "dir 0\n"
                             "d a 0\n"
                             "d a/b 0\n"
                             "d a/b/c 0\n"
                             "f a/b/c/.kxtmp 1\n"
                             "f a/b/x" KX_TMP_PREFIX "not-a-prefix 1\n"
                             "f keep.npz 1\n"
                             "l " KX_TMP_PREFIX "link 0\n"
                             "l a/out 0\n");
  free(after);
  assert_true(kx_test_exists(p)); /* the link was not followed */
  assert_int_equal(recover(r), 0);
  kx_test_rm_rf(outside);
}

/* Removes what a crashed stage left: staged but never committed. */
static void test_remove_temporaries_after_crash(void **state) {
  kx_test_root *r = *state;
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  assert_int_equal(stage_write(&st, "runs/w/w_00.npz", "x", &err), 0);
  assert_int_equal(stage_write(&st, "runs/w/w_01.npz", "x", &err), 0);
  assert_int_equal(stage_write(&st, "top.npz", "x", &err), 0);
  kx_stage_free(&st); /* "crash": no commit, no abort */
  assert_int_equal(recover(r), 3);
  assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test_setup_teardown(test_remove_temporaries, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_remove_temporaries_after_crash, kx_test_root_setup,
                                      kx_test_root_teardown),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
