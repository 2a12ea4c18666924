/* recycle.c through the local store with kx_store_reuse_replaced: a replaced version is
 * written over as a later temporary of its folder (its inode comes back with exactly the
 * new bytes), but never while a reader has it open, never when it has another link or
 * other attributes than a new file's, and a failed request leaves nothing of it. Kept
 * versions go at close and after a second unused. Every test in its own mkdtemp root. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmocka.h>

#include "fsutil.h"
#include "store/path.h"
#include "store/recycle.h"
#include "store/store.h"

/* One overwriting transaction writing each of rels with content (fail_last: the last file
 * fails, so the transaction aborts); the commit's result. */
static int write_txn(kx_store *store, const char *const *rels, int n, const char *content,
                     int fail_last) {
  kx_store_txn *t;
  kx_error err;
  assert_int_equal(kx_store_begin(store, 1, &t, &err), 0);
  for (int i = 0; i < n; i++) {
    kx_store_file *f;
    assert_int_equal(kx_store_open(t, rels[i], &f, &err), 0);
    assert_int_equal(kx_sink_write(kx_store_sink(f), content, strlen(content), &err), 0);
    int ok = !(fail_last && i == n - 1);
    assert_int_equal(kx_store_finish(t, f, ok, &err), ok ? 0 : -1);
    if (!ok) {
      kx_store_abort(t);
      kx_store_txn_free(t);
      return -1;
    }
  }
  int rc = kx_store_commit(t, &err);
  kx_store_txn_free(t);
  return rc;
}

static ino_t ino_of(const kx_test_root *r, const char *rel) {
  char p[600];
  snprintf(p, sizeof p, "%s/%s", r->path, rel);
  struct stat sb;
  assert_int_equal(stat(p, &sb), 0);
  return sb.st_ino;
}

static void assert_content(const kx_test_root *r, const char *rel, const char *want) {
  char *got = kx_test_get_file(r->path, rel);
  assert_non_null(got);
  assert_string_equal(got, want);
  free(got);
}

static kx_store *open_reusing(const kx_test_root *r) {
  kx_store *store;
  kx_error err;
  assert_int_equal(kx_store_local_open(r->path, 0, &store, &err), 0);
  kx_store_defer_release(store, 1); /* as the daemon runs it */
  kx_store_reuse_replaced(store, 1);
  return store;
}

/* The version a commit replaced comes back as the next temporary of its folder, cut to the
 * new (shorter) bytes; at close nothing is left but the targets. */
static void test_reused_and_cut(void **state) {
  kx_test_root *r = *state;
  kx_store *store = open_reusing(r);
  const char *a[] = {"runs/a.npz"}, *b[] = {"runs/b.npz"};
  assert_int_equal(write_txn(store, a, 1, "first version, long", 0), 0);
  const ino_t first = ino_of(r, "runs/a.npz");
  assert_int_equal(write_txn(store, a, 1, "second", 0), 0);
  assert_true(ino_of(r, "runs/a.npz") != first);
  assert_true(kx_test_snapshot_has(r->path, KX_TMP_PREFIX)); /* the first, kept */
  assert_int_equal(write_txn(store, b, 1, "b", 0), 0);
  assert_true(ino_of(r, "runs/b.npz") == first); /* written over */
  assert_content(r, "runs/b.npz", "b");
  assert_content(r, "runs/a.npz", "second");
  assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX)); /* nothing else replaced */
  assert_int_equal(write_txn(store, a, 1, "third", 0), 0);
  assert_true(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
  kx_store_close(store);
  assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
  assert_content(r, "runs/a.npz", "third");
}

/* A reader that had the old version open keeps its bytes: that version is not written
 * over (a new file is made instead). */
static void test_open_reader_keeps_bytes(void **state) {
  kx_test_root *r = *state;
  kx_store *store = open_reusing(r);
  const char *a[] = {"a.npz"}, *b[] = {"b.npz"};
  assert_int_equal(write_txn(store, a, 1, "old bytes", 0), 0);
  const ino_t old = ino_of(r, "a.npz");
  char p[600];
  snprintf(p, sizeof p, "%s/a.npz", r->path);
  int reader = open(p, O_RDONLY);
  assert_true(reader >= 0);
  assert_int_equal(write_txn(store, a, 1, "new", 0), 0);
  assert_int_equal(write_txn(store, b, 1, "other", 0), 0);
  assert_true(ino_of(r, "b.npz") != old);
  char buf[32] = {0};
  assert_int_equal(pread(reader, buf, sizeof buf - 1, 0), 9);
  assert_string_equal(buf, "old bytes");
  close(reader);
  assert_content(r, "b.npz", "other");
  kx_store_close(store);
}

/* A mapping of the old version (numpy's mmap_mode) whose descriptor was closed still keeps
 * its bytes: the mapping holds the file open. */
static void test_mapped_reader_keeps_bytes(void **state) {
  kx_test_root *r = *state;
  kx_store *store = open_reusing(r);
  const char *a[] = {"m.npz"}, *b[] = {"n.npz"};
  assert_int_equal(write_txn(store, a, 1, "mapped bytes", 0), 0);
  char p[600];
  snprintf(p, sizeof p, "%s/m.npz", r->path);
  int fd = open(p, O_RDONLY);
  assert_true(fd >= 0);
  char *map = mmap(NULL, 12, PROT_READ, MAP_SHARED, fd, 0);
  assert_true(map != MAP_FAILED);
  close(fd);
  assert_int_equal(write_txn(store, a, 1, "new", 0), 0);
  assert_int_equal(write_txn(store, b, 1, "XXXXXXXXXXXX", 0), 0);
  assert_memory_equal(map, "mapped bytes", 12);
  munmap(map, 12);
  assert_content(r, "n.npz", "XXXXXXXXXXXX");
  kx_store_close(store);
}

/* A version with a second link (a user's hard link) or a mode of its own is never kept. */
static void test_linked_or_changed_not_kept(void **state) {
  kx_test_root *r = *state;
  kx_store *store = open_reusing(r);
  const char *a[] = {"a.bvh"}, *b[] = {"b.bvh"}, *c[] = {"c.bvh"};
  assert_int_equal(write_txn(store, a, 1, "linked", 0), 0);
  char p[600], q[600];
  snprintf(p, sizeof p, "%s/a.bvh", r->path);
  snprintf(q, sizeof q, "%s/archive.bvh", r->path);
  assert_int_equal(link(p, q), 0);
  assert_int_equal(write_txn(store, a, 1, "new a", 0), 0);
  assert_int_equal(write_txn(store, b, 1, "b", 0), 0);
  assert_content(r, "archive.bvh", "linked");
  assert_true(ino_of(r, "b.bvh") != ino_of(r, "archive.bvh"));

  assert_int_equal(chmod(p, 0600), 0);
  assert_int_equal(write_txn(store, a, 1, "newer a", 0), 0);
  assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX)); /* not kept: removed */
  assert_int_equal(write_txn(store, c, 1, "c", 0), 0);
  char cp[600];
  snprintf(cp, sizeof cp, "%s/c.bvh", r->path);
  struct stat sb;
  assert_int_equal(stat(cp, &sb), 0);
  assert_int_not_equal(sb.st_mode & 0777, 0600);
  kx_store_close(store);
}

/* A request that fails while writing over a kept version leaves nothing of it, and the
 * targets it was replacing keep their bytes. */
static void test_failed_request_leaves_nothing(void **state) {
  kx_test_root *r = *state;
  kx_store *store = open_reusing(r);
  const char *a[] = {"w/a.npz"}, *two[] = {"w/x.npz", "w/y.npz"};
  assert_int_equal(write_txn(store, a, 1, "one", 0), 0);
  assert_int_equal(write_txn(store, a, 1, "two", 0), 0); /* "one" kept */
  assert_int_equal(write_txn(store, two, 2, "partial", 1), -1);
  assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
  assert_false(kx_test_snapshot_has(r->path, "x.npz"));
  assert_content(r, "w/a.npz", "two");
  kx_store_close(store);
}

/* Unused for KX_RECYCLE_AGE_NS, a kept version goes at the next release; turning reuse
 * off removes every kept one at once. */
static void test_expiry(void **state) {
  kx_test_root *r = *state;
  kx_store *store = open_reusing(r);
  const char *a[] = {"a.npz"};
  assert_int_equal(write_txn(store, a, 1, "1", 0), 0);
  assert_int_equal(write_txn(store, a, 1, "2", 0), 0);
  kx_store_release_replaced(store); /* young: stays */
  assert_true(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
  usleep((useconds_t)(KX_RECYCLE_AGE_NS / 1000 + 50000));
  kx_store_release_replaced(store);
  assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
  assert_int_equal(write_txn(store, a, 1, "3", 0), 0);
  assert_true(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
  kx_store_reuse_replaced(store, 0);
  assert_false(kx_test_snapshot_has(r->path, KX_TMP_PREFIX));
  assert_content(r, "a.npz", "3");
  kx_store_close(store);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test_setup_teardown(test_reused_and_cut, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_open_reader_keeps_bytes, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_mapped_reader_keeps_bytes, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_linked_or_changed_not_kept, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_failed_request_leaves_nothing, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_expiry, kx_test_root_setup, kx_test_root_teardown),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
