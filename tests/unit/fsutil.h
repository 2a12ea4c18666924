/* File-system helpers of the tests that work in a scratch root under /tmp (the store and
 * job tests): make, read and remove entries below it, and snapshot all of it. Plain POSIX,
 * no project code, so a test of any layer may link it (library kxtest_fs). */
#ifndef KX_TEST_FSUTIL_H
#define KX_TEST_FSUTIL_H

#include <stddef.h>

/* A mkdtemp root and a directory descriptor of it. */
typedef struct kx_test_root {
  char path[256];
  int fd;
} kx_test_root;

/* cmocka setup/teardown: *state is a new kx_test_root (/tmp/kx-paths-XXXXXX), removed with
 * everything below it afterwards. */
int kx_test_root_setup(void **state);
int kx_test_root_teardown(void **state);

/* Removes path and everything below it, never following a symbolic link. */
void kx_test_rm_rf(const char *path);
/* Removes everything below dir, keeping dir. */
void kx_test_empty_dir(const char *dir);

/* Entries below root (rel is relative to it); each fails the test when it cannot be made. */
void kx_test_put_file(const char *root, const char *rel, const char *content);
void kx_test_put_dir(const char *root, const char *rel);
void kx_test_put_link(const char *root, const char *rel, const char *target);
/* The contents of root/rel (malloc'd, at most 64 KiB), or NULL when it cannot be read. */
char *kx_test_get_file(const char *root, const char *rel);
/* root/rel is a regular file (not followed when a link). */
int kx_test_is_regular(const char *root, const char *rel);
/* Something (anything, a dangling link too) is at the absolute path. */
int kx_test_exists(const char *abs);

/* Every entry below abs (hidden ones too), one line each, sorted (malloc'd): "k rel size",
 * k one of d f l ?, size 0 but for regular files; with heads, then a space and the first
 * 16 bytes of each regular file (bytes outside printable ASCII as '.'). Two equal
 * snapshots mean nothing was created, removed or changed (in size, or in its head). */
char *kx_test_snapshot(const char *abs, int heads);
/* The snapshot has a name containing `part` (e.g. the stage's temporary prefix). */
int kx_test_snapshot_has(const char *abs, const char *part);

/* A growing list of strings (each strdup'd). */
typedef struct kx_test_strlist {
  char **v;
  size_t n, cap;
} kx_test_strlist;

void kx_test_strlist_add(kx_test_strlist *l, const char *s);
void kx_test_strlist_sort(kx_test_strlist *l);
void kx_test_strlist_free(kx_test_strlist *l);

#endif
