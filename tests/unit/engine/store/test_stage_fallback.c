/* stage.c on a file system without RENAME_EXCHANGE (and without hard links): an
 * overwritten target kept under a backup temporary until the request commits, put back
 * when the commit fails. Every test works in its own mkdtemp root under /tmp. */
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
#include "storetest.h"

/* ---- overwrite without RENAME_EXCHANGE ---------------------------------------------
 * kx_stage_test_fallback makes the stage act as on a file system without RENAME_EXCHANGE
 * (and, in the second mode, without hard links), where the old target is kept under a
 * backup temporary until the request commits. */

static const int fallback_modes[] = {KX_PATHS_NO_EXCHANGE, KX_PATHS_NO_LINK};

static int fallback_teardown(void **state) {
  kx_stage_test_fallback(KX_PATHS_REAL); /* even when an assertion left the test early */
  return kx_test_root_teardown(state);
}

/* The second of two overwritten targets turns into a non-empty folder before commit: the
 * first must keep its old content, and no temporary or backup may remain. */
static void test_fallback_failure_restores(void **state) {
  kx_test_root *r = *state;
  for (size_t m = 0; m < sizeof fallback_modes / sizeof fallback_modes[0]; m++) {
    kx_test_put_file(r->path, "a.npz", "old a");
    kx_test_put_file(r->path, "b.npz", "old b");
    kx_stage_test_fallback(fallback_modes[m]);
    kx_stage st;
    kx_stage_init(&st, r->fd, 1, (int)m);
    kx_error err;
    assert_int_equal(kx_stage_check(&st, "a.npz", &err), 0);
    assert_int_equal(kx_stage_check(&st, "b.npz", &err), 0);
    assert_int_equal(stage_write(&st, "a.npz", "new a", &err), 0);
    assert_int_equal(stage_write(&st, "b.npz", "new b", &err), 0);
    char p[8192];
    kx_test_path(p, sizeof p, r, "b.npz");
    assert_int_equal(unlink(p), 0);
    kx_test_put_dir(r->path, "b.npz");
    kx_test_put_file(r->path, "b.npz/inside", "x");
    kx_error_clear(&err);
    assert_int_equal(kx_stage_commit(&st, &err), -1);
    assert_non_null(strstr(err.message, "'b.npz'"));
    kx_stage_abort(&st);
    kx_stage_free(&st);
    kx_stage_test_fallback(KX_PATHS_REAL);
    char *got = kx_test_get_file(r->path, "a.npz");
    assert_non_null(got);
    assert_string_equal(got, "old a");
    free(got);
    char *after = kx_test_snapshot(r->path, 0);
    assert_string_equal(after, "d b.npz 0\nf a.npz 5\nf b.npz/inside 1\n");
    free(after);
    kx_test_rm_rf(p);
  }
}

/* A successful overwrite places the new content and leaves no backup; a hard link to the
 * old file keeps the old content (the old inode is set aside, never written), and a
 * symbolic link target is replaced itself, its target untouched. */
static void test_fallback_overwrite_replaces(void **state) {
  kx_test_root *r = *state;
  kx_test_put_dir(r->path, "runs");
  kx_test_put_file(r->path, "victim", "untouched");
  for (size_t m = 0; m < sizeof fallback_modes / sizeof fallback_modes[0]; m++) {
    char a[8192], keep[8192], lnk[8192];
    kx_test_path(a, sizeof a, r, "a.npz");
    kx_test_path(keep, sizeof keep, r, "keep");
    kx_test_path(lnk, sizeof lnk, r, "runs/b.bvh");
    unlink(a);
    unlink(keep);
    unlink(lnk);
    kx_test_put_file(r->path, "a.npz", "old a");
    assert_int_equal(link(a, keep), 0);
    kx_test_put_file(r->path, "runs/b.npz", "old b");
    kx_test_put_link(r->path, "runs/b.bvh", "../victim");
    kx_stage_test_fallback(fallback_modes[m]);
    kx_stage st;
    kx_stage_init(&st, r->fd, 1, (int)m);
    kx_error err;
    const char *rels[] = {"a.npz", "runs/b.npz", "runs/b.bvh", "runs/c.csv"};
    const char *news[] = {"new a", "new b", "BVH", "CSV"};
    for (int i = 0; i < 4; i++) assert_int_equal(kx_stage_check(&st, rels[i], &err), 0);
    for (int i = 0; i < 4; i++) assert_int_equal(stage_write(&st, rels[i], news[i], &err), 0);
    assert_int_equal(kx_stage_commit(&st, &err), 0);
    kx_stage_free(&st);
    kx_stage_test_fallback(KX_PATHS_REAL);
    for (int i = 0; i < 4; i++) {
      assert_true(kx_test_is_regular(r->path, rels[i]));
      char *got = kx_test_get_file(r->path, rels[i]);
      assert_non_null(got);
      assert_string_equal(got, news[i]);
      free(got);
    }
    char *got = kx_test_get_file(r->path, "keep");
    assert_string_equal(got, "old a");
    free(got);
    got = kx_test_get_file(r->path, "victim");
    assert_string_equal(got, "untouched");
    free(got);
    assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
    kx_test_path(a, sizeof a, r, "runs/c.csv");
    assert_int_equal(unlink(a), 0);
  }
}

/* Run 0 writes new files; run 1 overwrites them with fsync on. */

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test_setup_teardown(test_fallback_failure_restores, kx_test_root_setup,
                                      fallback_teardown),
      cmocka_unit_test_setup_teardown(test_fallback_overwrite_replaces, kx_test_root_setup,
                                      fallback_teardown),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
