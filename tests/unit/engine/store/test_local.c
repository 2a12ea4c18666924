/* local.c's start-up sweep: kx_store_recover removes the temporaries a crash left below
 * the root (never through a link, never a look-alike name), and only those. Every test
 * works in its own mkdtemp root under /tmp. Also the deferred release of replaced files. */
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

/* ---- replaced files' release (kx_store_defer_release) ---------------------------------- */

/* One transaction writing each of rels with content; 0 or -1. */
static int write_txn(kx_store *store, int overwrite, const char *const *rels, int n,
                     const char *content) {
  kx_store_txn *t;
  kx_error err;
  assert_int_equal(kx_store_begin(store, overwrite, &t, &err), 0);
  for (int i = 0; i < n; i++) {
    kx_store_file *f;
    assert_int_equal(kx_store_open(t, rels[i], &f, &err), 0);
    assert_int_equal(kx_sink_write(kx_store_sink(f), content, strlen(content), &err), 0);
    assert_int_equal(kx_store_finish(t, f, 1, &err), 0);
  }
  int rc = kx_store_commit(t, &err);
  kx_store_txn_free(t);
  return rc;
}

/* This process's descriptors of files that have no name any more ("... (deleted)"). */
static int deleted_fds(void) {
  DIR *d = opendir("/proc/self/fd");
  assert_non_null(d);
  int n = 0;
  struct dirent *e;
  while ((e = readdir(d)) != NULL) {
    char link[300], target[4096];
    snprintf(link, sizeof link, "/proc/self/fd/%s", e->d_name);
    ssize_t len = readlink(link, target, sizeof target - 1);
    if (len <= 0)
      continue;
    target[len] = '\0';
    n += strstr(target, KX_TMP_PREFIX) != NULL && strstr(target, " (deleted)") != NULL;
  }
  closedir(d);
  return n;
}

/* With the release deferred, an overwriting commit still removes every old version's name
 * (no temporary is left to see), keeps its last descriptor (at most KX_STORE_HELD_MAX; the
 * rest are closed at once) until kx_store_release_replaced, and the targets hold the new
 * bytes. Without it nothing is kept. */
static void test_replaced_released_later(void **state) {
  kx_test_root *r = *state;
  enum { N = KX_STORE_HELD_MAX + 4 };
  char names[N][32];
  const char *rels[N];
  for (int i = 0; i < N; i++) {
    snprintf(names[i], sizeof names[i], "runs/f%02d.npz", i);
    rels[i] = names[i];
  }
  kx_store *store;
  kx_error err;
  assert_int_equal(kx_store_local_open(r->path, 0, &store, &err), 0);
  assert_int_equal(write_txn(store, 0, rels, N, "old"), 0);
  assert_int_equal(deleted_fds(), 0);

  kx_store_defer_release(store, 1);
  assert_int_equal(write_txn(store, 1, rels, 2, "new"), 0);
  assert_int_equal(deleted_fds(), 2);
  assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
  char *got = kx_test_get_file(r->path, "runs/f00.npz");
  assert_string_equal(got, "new");
  free(got);
  kx_store_release_replaced(store);
  assert_int_equal(deleted_fds(), 0);

  assert_int_equal(write_txn(store, 1, rels, N, "newer"), 0); /* more than are kept */
  assert_int_equal(deleted_fds(), KX_STORE_HELD_MAX);
  assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
  kx_store_release_replaced(store);
  assert_int_equal(deleted_fds(), 0);

  kx_store_defer_release(store, 0);
  assert_int_equal(write_txn(store, 1, rels, 2, "last"), 0);
  assert_int_equal(deleted_fds(), 0);
  got = kx_test_get_file(r->path, "runs/f01.npz");
  assert_string_equal(got, "last");
  free(got);

  kx_store_defer_release(store, 1); /* close releases what is still kept */
  assert_int_equal(write_txn(store, 1, rels, 1, "x"), 0);
  assert_int_equal(deleted_fds(), 1);
  kx_store_close(store);
  assert_int_equal(deleted_fds(), 0);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test_setup_teardown(test_remove_temporaries, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_remove_temporaries_after_crash, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_replaced_released_later, kx_test_root_setup,
                                      kx_test_root_teardown),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
