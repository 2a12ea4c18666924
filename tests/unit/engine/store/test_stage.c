/* stage.c: check creates nothing, commit places all, abort leaves the root as it was,
 * no-replace races, overwrite, temporaries' names and the folders a stage keeps open.
 * (Overwrite without RENAME_EXCHANGE: test_stage_fallback.c.) Every test works in its own
 * mkdtemp root under /tmp. */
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

/* ---- staging -------------------------------------------------------------------- */

static void test_check_creates_nothing(void **state) {
  kx_test_root *r = *state;
  kx_test_put_dir(r->path, "runs");
  char *before = kx_test_snapshot(r->path, 0);
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  assert_int_equal(kx_stage_check(&st, "runs/a/b/c/x.npz", &err), 0);
  assert_int_equal(kx_stage_check(&st, "new/x.npz", &err), 0);
  assert_int_equal(kx_stage_check(&st, "top.npz", &err), 0);
  assert_int_equal(st.n_files, 0);
  assert_int_equal(st.n_dirs, 0);
  kx_stage_free(&st);
  char *after = kx_test_snapshot(r->path, 0);
  assert_string_equal(before, after);
  free(before);
  free(after);
  /* rel must be a clean relative path */
  kx_stage_init(&st, r->fd, 0, 0);
  const char *bad[] = {"", "/abs", "a/../b", "a//b", "./a", "a/"};
  for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
    assert_int_equal(kx_stage_check(&st, bad[i], &err), -1);
    assert_int_equal(err.code, KX_E_BAD_PATH);
    assert_int_equal(kx_stage_open(&st, bad[i], &err), -1);
    assert_int_equal(err.code, KX_E_BAD_PATH);
  }
  kx_stage_free(&st);
}

static void test_exists_without_overwrite(void **state) {
  kx_test_root *r = *state;
  kx_test_put_dir(r->path, "runs");
  kx_test_put_file(r->path, "runs/walk.npz", "old");
  kx_test_put_link(r->path, "runs/link.npz", "nowhere");
  kx_test_put_dir(r->path, "runs/dir.npz");
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  kx_error_clear(&err);
  assert_int_equal(kx_stage_check(&st, "runs/walk.npz", &err), -1);
  assert_int_equal(err.code, KX_E_EXISTS);
  assert_non_null(strstr(err.message, "'runs/walk.npz'"));
  assert_memory_equal(err.message, "output: ", 8);
  /* a (dangling) link is an existing target */
  assert_int_equal(kx_stage_check(&st, "runs/link.npz", &err), -1);
  assert_int_equal(err.code, KX_E_EXISTS);
  /* a folder is never a target */
  assert_int_equal(kx_stage_check(&st, "runs/dir.npz", &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  kx_stage_free(&st);
  kx_stage_init(&st, r->fd, 1, 0);
  assert_int_equal(kx_stage_check(&st, "runs/walk.npz", &err), 0);
  assert_int_equal(kx_stage_check(&st, "runs/link.npz", &err), 0);
  assert_int_equal(kx_stage_check(&st, "runs/dir.npz", &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  kx_stage_free(&st);
  /* commit without overwrite refuses too (no check first), leaving the old file */
  kx_stage_init(&st, r->fd, 0, 0);
  assert_int_equal(stage_write(&st, "runs/walk.npz", "new", &err), 0);
  assert_int_equal(kx_stage_commit(&st, &err), -1);
  assert_int_equal(err.code, KX_E_EXISTS);
  kx_stage_free(&st);
  char *got = kx_test_get_file(r->path, "runs/walk.npz");
  assert_string_equal(got, "old");
  free(got);
  assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
}

static void test_overwrite_replaces(void **state) {
  kx_test_root *r = *state;
  kx_test_put_dir(r->path, "runs");
  kx_test_put_file(r->path, "runs/walk.npz", "old contents");
  kx_test_put_file(r->path, "victim", "untouched");
  kx_test_put_link(r->path, "runs/walk.bvh", "../victim");
  kx_stage st;
  kx_stage_init(&st, r->fd, 1, 1);
  kx_error err;
  assert_int_equal(kx_stage_check(&st, "runs/walk.npz", &err), 0);
  assert_int_equal(kx_stage_check(&st, "runs/walk.bvh", &err), 0);
  assert_int_equal(kx_stage_check(&st, "runs/walk.csv", &err), 0);
  assert_int_equal(stage_write(&st, "runs/walk.npz", "NEW", &err), 0);
  assert_int_equal(stage_write(&st, "runs/walk.bvh", "BVH", &err), 0);
  assert_int_equal(stage_write(&st, "runs/walk.csv", "CSV", &err), 0);
  assert_int_equal(kx_stage_commit(&st, &err), 0);
  kx_stage_free(&st);
  char *got = kx_test_get_file(r->path, "runs/walk.npz");
  assert_string_equal(got, "NEW");
  free(got);
  /* the link itself was replaced, its target left alone */
  assert_true(kx_test_is_regular(r->path, "runs/walk.bvh"));
  got = kx_test_get_file(r->path, "runs/walk.bvh");
  assert_string_equal(got, "BVH");
  free(got);
  got = kx_test_get_file(r->path, "victim");
  assert_string_equal(got, "untouched");
  free(got);
  got = kx_test_get_file(r->path, "runs/walk.csv");
  assert_string_equal(got, "CSV");
  free(got);
  /* the old versions set aside by the exchange are gone */
  assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
}

/* With overwrite, a failure during commit puts the old files back. */
static void test_overwrite_failure_restores(void **state) {
  kx_test_root *r = *state;
  kx_test_put_file(r->path, "a.npz", "old a");
  kx_test_put_file(r->path, "b.npz", "old b");
  kx_stage st;
  kx_stage_init(&st, r->fd, 1, 0);
  kx_error err;
  assert_int_equal(kx_stage_check(&st, "a.npz", &err), 0);
  assert_int_equal(kx_stage_check(&st, "b.npz", &err), 0);
  assert_int_equal(kx_stage_check(&st, "c.npz", &err), 0);
  assert_int_equal(stage_write(&st, "a.npz", "new a", &err), 0);
  assert_int_equal(stage_write(&st, "b.npz", "new b", &err), 0);
  assert_int_equal(stage_write(&st, "c.npz", "new c", &err), 0);
  /* between check and commit c.npz becomes a folder: overwrite cannot place it */
  kx_test_put_dir(r->path, "c.npz");
  char *before = kx_test_snapshot(r->path, 0);
  kx_error_clear(&err);
  assert_int_equal(kx_stage_commit(&st, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_non_null(strstr(err.message, "'c.npz'"));
  kx_stage_abort(&st);
  kx_stage_free(&st);
  char *got = kx_test_get_file(r->path, "a.npz");
  assert_string_equal(got, "old a");
  free(got);
  got = kx_test_get_file(r->path, "b.npz");
  assert_string_equal(got, "old b");
  free(got);
  assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
  char *after = kx_test_snapshot(r->path, 0);
  /* before had the three temporaries; after is before without them */
  assert_non_null(strstr(before, KX_TMP_PREFIX));
  assert_string_equal(after, "d c.npz 0\nf a.npz 5\nf b.npz 5\n");
  free(before);
  free(after);
}

static void test_commit_places_all(void **state) {
  kx_test_root *r = *state;
  kx_test_put_dir(r->path, "runs");
  const char *rels[] = {"runs/walk/walk_00.npz", "runs/walk/walk_00.bvh", "runs/walk/walk_01.npz",
                        "runs/walk/walk_01.bvh", "runs/other.npz"};
  enum { N = 5 };
  for (int run = 0; run < 2; run++) {
    kx_stage st;
    kx_stage_init(&st, r->fd, run, run);
    kx_error err;
    char content[N][64];
    for (int i = 0; i < N; i++) snprintf(content[i], sizeof content[i], "run %d file %d", run, i);
    for (int i = 0; i < N; i++) assert_int_equal(kx_stage_check(&st, rels[i], &err), 0);
    for (int i = 0; i < N; i++) {
      assert_int_equal(stage_write(&st, rels[i], content[i], &err), 0);
      /* the temporary sits beside its target */
      const kx_staged_file *f = &st.files[i];
      assert_string_equal(f->rel, rels[i]);
      const char *slash = strrchr(rels[i], '/');
      assert_memory_equal(f->tmp, rels[i], (size_t)(slash - rels[i] + 1));
      assert_memory_equal(f->tmp + (slash - rels[i] + 1), KX_TMP_PREFIX, strlen(KX_TMP_PREFIX));
      assert_true(kx_test_is_regular(r->path, f->tmp));
    }
    if (run == 0) {
      assert_int_equal(st.n_dirs, 1);
      assert_string_equal(st.dirs[0], "runs/walk");
    } else {
      assert_int_equal(st.n_dirs, 0);
    }
    /* nothing of this run is visible before the commit */
    for (int i = 0; i < N; i++) {
      char *got = kx_test_get_file(r->path, rels[i]);
      if (run == 0) {
        assert_null(got);
      } else {
        char old[64];
        snprintf(old, sizeof old, "run 0 file %d", i);
        assert_non_null(got);
        assert_string_equal(got, old);
      }
      free(got);
    }
    assert_int_equal(kx_stage_commit(&st, &err), 0);
    for (int i = 0; i < N; i++) {
      char *got = kx_test_get_file(r->path, rels[i]);
      assert_non_null(got);
      assert_string_equal(got, content[i]);
      free(got);
    }
    assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
    /* abort after commit removes nothing */
    kx_stage_abort(&st);
    kx_stage_free(&st);
    for (int i = 0; i < N; i++) assert_true(kx_test_is_regular(r->path, rels[i]));
  }
}

static void test_abort_restores_root(void **state) {
  kx_test_root *r = *state;
  kx_test_put_dir(r->path, "runs");
  kx_test_put_file(r->path, "runs/keep.txt", "keep");
  char *before = kx_test_snapshot(r->path, 0);
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  const char *rels[] = {"runs/a/b/c/x_00.npz", "runs/a/b/c/x_01.npz", "runs/a/y.npz",
                        "new/deep/z.npz",      "runs/top.npz",        "top.npz"};
  for (size_t i = 0; i < 6; i++) assert_int_equal(stage_write(&st, rels[i], "data", &err), 0);
  assert_int_equal(st.n_dirs, 5); /* runs/a, runs/a/b, runs/a/b/c, new, new/deep */
  char *mid = kx_test_snapshot(r->path, 0);
  assert_string_not_equal(mid, before);
  kx_stage_abort(&st);
  kx_stage_abort(&st); /* twice is harmless */
  kx_stage_free(&st);
  char *after = kx_test_snapshot(r->path, 0);
  assert_string_equal(before, after);
  free(before);
  free(mid);
  free(after);
}

/* Abort keeps a folder it created when someone else put a file in it meanwhile. */
static void test_abort_keeps_filled_folder(void **state) {
  kx_test_root *r = *state;
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  assert_int_equal(stage_write(&st, "shared/sub/x.npz", "data", &err), 0);
  kx_test_put_file(r->path, "shared/theirs.npz", "theirs");
  kx_stage_abort(&st);
  kx_stage_free(&st);
  char *after = kx_test_snapshot(r->path, 0);
  assert_string_equal(after, "d shared 0\nf shared/theirs.npz 6\n");
  free(after);
}

static void test_noreplace_race(void **state) {
  kx_test_root *r = *state;
  kx_test_put_dir(r->path, "other");
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 1);
  kx_error err;
  const char *rels[] = {"fresh/x_00.npz", "fresh/x_01.npz", "other/y.npz", "fresh/x_02.npz"};
  for (int i = 0; i < 4; i++) assert_int_equal(kx_stage_check(&st, rels[i], &err), 0);
  for (int i = 0; i < 4; i++) assert_int_equal(stage_write(&st, rels[i], "ours", &err), 0);
  /* someone else writes other/y.npz between check and commit */
  kx_test_put_file(r->path, "other/y.npz", "theirs");
  kx_error_clear(&err);
  assert_int_equal(kx_stage_commit(&st, &err), -1);
  assert_int_equal(err.code, KX_E_EXISTS);
  assert_non_null(strstr(err.message, "'other/y.npz'"));
  kx_stage_free(&st);
  /* the files placed before the clash were taken back, the folder we made removed,
   * their file left alone */
  char *after = kx_test_snapshot(r->path, 0);
  assert_string_equal(after, "d other 0\nf other/y.npz 6\n");
  free(after);
  char *got = kx_test_get_file(r->path, "other/y.npz");
  assert_string_equal(got, "theirs");
  free(got);
}

/* Two stages racing for one name: exactly one wins, the loser leaves nothing. */
static void test_two_stages_one_name(void **state) {
  kx_test_root *r = *state;
  kx_stage a, b;
  kx_error err;
  kx_stage_init(&a, r->fd, 0, 0);
  kx_stage_init(&b, r->fd, 0, 0);
  assert_int_equal(kx_stage_check(&a, "race/w.npz", &err), 0);
  assert_int_equal(kx_stage_check(&b, "race/w.npz", &err), 0);
  assert_int_equal(stage_write(&a, "race/w.npz", "A", &err), 0);
  assert_int_equal(stage_write(&b, "race/w.npz", "B", &err), 0);
  assert_int_equal(stage_write(&b, "race/v.npz", "B", &err), 0);
  assert_int_equal(a.n_dirs, 1);
  assert_int_equal(b.n_dirs, 0); /* a made the folder first */
  assert_string_not_equal(a.files[0].tmp, b.files[0].tmp);
  assert_int_equal(kx_stage_commit(&a, &err), 0);
  assert_int_equal(kx_stage_commit(&b, &err), -1);
  assert_int_equal(err.code, KX_E_EXISTS);
  kx_stage_free(&a);
  kx_stage_free(&b);
  char *after = kx_test_snapshot(r->path, 0);
  assert_string_equal(after, "d race 0\nf race/w.npz 1\n");
  free(after);
  char *got = kx_test_get_file(r->path, "race/w.npz");
  assert_string_equal(got, "A");
  free(got);
}

static void test_temp_name_long(void **state) {
  kx_test_root *r = *state;
  char rel[300];
  memset(rel, 'n', 251);
  strcpy(rel + 251, ".npz"); /* a 255-byte file name */
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  assert_int_equal(stage_write(&st, rel, "x", &err), 0);
  assert_true(strlen(st.files[0].tmp) <= 255);
  assert_memory_equal(st.files[0].tmp, KX_TMP_PREFIX, strlen(KX_TMP_PREFIX));
  assert_int_equal(kx_stage_commit(&st, &err), 0);
  kx_stage_free(&st);
  assert_true(kx_test_is_regular(r->path, rel));
  assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
}

typedef struct worker_arg {
  int root_fd;
  int failures;
  char names[50][KX_PATH_MAX];
} worker_arg;

static void *worker(void *p) {
  worker_arg *w = p;
  kx_stage st;
  kx_stage_init(&st, w->root_fd, 0, 0);
  for (int i = 0; i < 50; i++) {
    kx_error err;
    int fd = kx_stage_open(&st, "shared/deep/w.npz", &err);
    if (fd < 0) {
      w->failures++;
      continue;
    }
    close(fd);
    snprintf(w->names[i], KX_PATH_MAX, "%s", st.files[st.n_files - 1].tmp);
  }
  kx_stage_abort(&st);
  kx_stage_free(&st);
  return NULL;
}

/* Concurrent stages in one folder never pick the same temporary. */
static void test_concurrent_temporaries(void **state) {
  kx_test_root *r = *state;
  enum { W = 4 };
  worker_arg *args = calloc(W, sizeof *args);
  assert_non_null(args);
  pthread_t th[W];
  for (int i = 0; i < W; i++) {
    args[i].root_fd = r->fd;
    assert_int_equal(pthread_create(&th[i], NULL, worker, &args[i]), 0);
  }
  for (int i = 0; i < W; i++) pthread_join(th[i], NULL);
  kx_test_strlist all = {0};
  for (int i = 0; i < W; i++) {
    assert_int_equal(args[i].failures, 0);
    for (int k = 0; k < 50; k++) kx_test_strlist_add(&all, args[i].names[k]);
  }
  kx_test_strlist_sort(&all);
  for (size_t i = 1; i < all.n; i++) assert_string_not_equal(all.v[i - 1], all.v[i]);
  kx_test_strlist_free(&all);
  free(args);
  assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
}

/* The stage keeps the folder of the last file open between check, open and commit: when
 * that folder is removed meanwhile (another request's abort), open walks again and makes
 * it; when a link to outside the root takes its place, open refuses it. */
static void test_cached_folder_removed(void **state) {
  kx_test_root *r = *state;
  char a[512], ab[512];
  kx_test_path(a, sizeof a, r, "a");
  kx_test_path(ab, sizeof ab, r, "a/b");
  kx_test_put_dir(r->path, "a");
  kx_test_put_dir(r->path, "a/b");
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  assert_int_equal(kx_stage_check(&st, "a/b/x_00.npz", &err), 0);
  assert_int_equal(kx_stage_check(&st, "a/b/x_01.npz", &err), 0);
  assert_int_equal(rmdir(ab), 0);
  assert_int_equal(rmdir(a), 0);
  assert_int_equal(stage_write(&st, "a/b/x_00.npz", "zero", &err), 0);
  assert_int_equal(stage_write(&st, "a/b/x_01.npz", "one", &err), 0);
  assert_int_equal(st.n_dirs, 2); /* made again, so an abort would remove them */
  assert_int_equal(kx_stage_commit(&st, &err), 0);
  kx_stage_free(&st);
  char *got = kx_test_get_file(r->path, "a/b/x_01.npz");
  assert_non_null(got);
  assert_string_equal(got, "one");
  free(got);

  char outside[256];
  snprintf(outside, sizeof outside, "/tmp/kx-outside-XXXXXX");
  assert_non_null(mkdtemp(outside));
  kx_test_put_dir(r->path, "c");
  kx_stage_init(&st, r->fd, 0, 0);
  assert_int_equal(kx_stage_check(&st, "c/y.npz", &err), 0);
  char c[512];
  kx_test_path(c, sizeof c, r, "c");
  assert_int_equal(rmdir(c), 0);
  kx_test_put_link(r->path, "c", outside);
  kx_error_clear(&err);
  assert_int_equal(kx_stage_open(&st, "c/y.npz", &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  kx_stage_abort(&st);
  kx_stage_free(&st);
  char *out_snap = kx_test_snapshot(outside, 0);
  assert_string_equal(out_snap, "");
  free(out_snap);
  kx_test_rm_rf(outside);
}

static int open_fds(void) {
  DIR *d = opendir("/proc/self/fd");
  assert_non_null(d);
  int n = 0;
  while (readdir(d)) n++;
  closedir(d);
  return n;
}

/* Whatever way a stage ends, kx_stage_free leaves no folder open. */
static void test_stage_closes_folders(void **state) {
  kx_test_root *r = *state;
  int before = open_fds();
  kx_error err;
  kx_stage st;
  /* checked, written, committed */
  kx_stage_init(&st, r->fd, 0, 1);
  assert_int_equal(kx_stage_check(&st, "p/q/a.npz", &err), 0);
  assert_int_equal(stage_write(&st, "p/q/a.npz", "a", &err), 0);
  assert_int_equal(stage_write(&st, "p/b.npz", "b", &err), 0);
  assert_int_equal(kx_stage_commit(&st, &err), 0);
  kx_stage_free(&st);
  /* only checked */
  kx_stage_init(&st, r->fd, 0, 0);
  assert_int_equal(kx_stage_check(&st, "p/q/new.npz", &err), 0);
  kx_stage_free(&st);
  /* written, aborted */
  kx_stage_init(&st, r->fd, 0, 0);
  assert_int_equal(stage_write(&st, "p/q/c.npz", "c", &err), 0);
  kx_stage_abort(&st);
  kx_stage_free(&st);
  /* a failed commit (the target appeared), then only freed */
  kx_stage_init(&st, r->fd, 0, 0);
  assert_int_equal(stage_write(&st, "p/q/d.npz", "d", &err), 0);
  kx_test_put_file(r->path, "p/q/d.npz", "theirs");
  assert_int_equal(kx_stage_commit(&st, &err), -1);
  kx_stage_free(&st);
  /* refused checks */
  kx_stage_init(&st, r->fd, 0, 0);
  assert_int_equal(kx_stage_check(&st, "p/q/a.npz", &err), -1);
  assert_int_equal(kx_stage_check(&st, "p/b.npz/x.npz", &err), -1);
  kx_stage_free(&st);
  assert_int_equal(open_fds(), before);
  assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test_setup_teardown(test_check_creates_nothing, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_exists_without_overwrite, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_overwrite_replaces, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_overwrite_failure_restores, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_commit_places_all, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_abort_restores_root, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_abort_keeps_filled_folder, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_noreplace_race, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_two_stages_one_name, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_temp_name_long, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_concurrent_temporaries, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_cached_folder_removed, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_stage_closes_folders, kx_test_root_setup,
                                      kx_test_root_teardown),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
