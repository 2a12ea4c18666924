/* fsutil.h: file-system helpers of the tests (a scratch root, entries, snapshots). */
#include "fsutil.h"

#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <dirent.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmocka.h>

int kx_test_root_setup(void **state) {
  kx_test_root *r = calloc(1, sizeof *r);
  assert_non_null(r);
  snprintf(r->path, sizeof r->path, "/tmp/kx-paths-XXXXXX");
  assert_non_null(mkdtemp(r->path));
  r->fd = open(r->path, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  assert_true(r->fd >= 0);
  *state = r;
  return 0;
}

int kx_test_root_teardown(void **state) {
  kx_test_root *r = *state;
  close(r->fd);
  kx_test_rm_rf(r->path);
  free(r);
  return 0;
}

static int is_dot(const char *name) { return !strcmp(name, ".") || !strcmp(name, ".."); }

void kx_test_empty_dir(const char *dir) {
  DIR *d = opendir(dir);
  if (!d)
    return;
  struct dirent *e;
  while ((e = readdir(d))) {
    if (is_dot(e->d_name))
      continue;
    char sub[4096 + 300];
    snprintf(sub, sizeof sub, "%s/%s", dir, e->d_name);
    kx_test_rm_rf(sub);
  }
  closedir(d);
}

void kx_test_rm_rf(const char *path) {
  struct stat sb;
  if (lstat(path, &sb) < 0)
    return;
  if (S_ISDIR(sb.st_mode)) {
    kx_test_empty_dir(path);
    rmdir(path);
  } else {
    unlink(path);
  }
}

static void pathf(char *out, size_t cap, const char *root, const char *rel) {
  assert_true(snprintf(out, cap, "%s/%s", root, rel) < (int)cap);
}

void kx_test_put_file(const char *root, const char *rel, const char *content) {
  char p[8192];
  pathf(p, sizeof p, root, rel);
  FILE *f = fopen(p, "wb");
  assert_non_null(f);
  fputs(content, f);
  fclose(f);
}

void kx_test_put_dir(const char *root, const char *rel) {
  char p[8192];
  pathf(p, sizeof p, root, rel);
  assert_int_equal(mkdir(p, 0755), 0);
}

void kx_test_put_link(const char *root, const char *rel, const char *target) {
  char p[8192];
  pathf(p, sizeof p, root, rel);
  assert_int_equal(symlink(target, p), 0);
}

char *kx_test_get_file(const char *root, const char *rel) {
  char p[8192];
  pathf(p, sizeof p, root, rel);
  FILE *f = fopen(p, "rb");
  if (!f)
    return NULL;
  char *buf = calloc(1, 65536);
  assert_non_null(buf);
  size_t n = fread(buf, 1, 65535, f);
  buf[n] = '\0';
  fclose(f);
  return buf;
}

int kx_test_is_regular(const char *root, const char *rel) {
  char p[8192];
  struct stat sb;
  pathf(p, sizeof p, root, rel);
  return lstat(p, &sb) == 0 && S_ISREG(sb.st_mode);
}

int kx_test_exists(const char *abs) {
  struct stat sb;
  return lstat(abs, &sb) == 0;
}

void kx_test_strlist_add(kx_test_strlist *l, const char *s) {
  if (l->n == l->cap) {
    l->cap = l->cap ? l->cap * 2 : 16;
    l->v = realloc(l->v, l->cap * sizeof *l->v);
    assert_non_null(l->v);
  }
  l->v[l->n] = strdup(s);
  assert_non_null(l->v[l->n]);
  l->n++;
}

static int cmp_str(const void *a, const void *b) {
  return strcmp(*(char *const *)a, *(char *const *)b);
}

void kx_test_strlist_sort(kx_test_strlist *l) {
  if (l->n)
    qsort(l->v, l->n, sizeof *l->v, cmp_str);
}

void kx_test_strlist_free(kx_test_strlist *l) {
  for (size_t i = 0; i < l->n; i++) free(l->v[i]);
  free(l->v);
  memset(l, 0, sizeof *l);
}

/* The first 16 bytes of a regular file, printable. */
static void file_head(const char *abs, char head[17]) {
  memset(head, 0, 17);
  FILE *f = fopen(abs, "rb");
  assert_non_null(f);
  size_t got = fread(head, 1, 16, f);
  fclose(f);
  for (size_t i = 0; i < got; i++)
    if (head[i] < 32 || head[i] > 126)
      head[i] = '.';
}

static void snap_walk(const char *abs, const char *rel, int heads, kx_test_strlist *l) {
  DIR *d = opendir(abs);
  assert_non_null(d);
  struct dirent *e;
  while ((e = readdir(d))) {
    if (is_dot(e->d_name))
      continue;
    char a[8192], rl[8192], line[8450], head[17] = {0};
    pathf(a, sizeof a, abs, e->d_name);
    assert_true(snprintf(rl, sizeof rl, "%s%s%s", rel, *rel ? "/" : "", e->d_name) <
                (int)sizeof rl);
    struct stat sb;
    assert_int_equal(lstat(a, &sb), 0);
    char kind = S_ISDIR(sb.st_mode)   ? 'd'
                : S_ISLNK(sb.st_mode) ? 'l'
                : S_ISREG(sb.st_mode) ? 'f'
                                      : '?';
    if (heads && S_ISREG(sb.st_mode))
      file_head(a, head);
    snprintf(line, sizeof line, "%c %s %lld%s%s", kind, rl,
             S_ISREG(sb.st_mode) ? (long long)sb.st_size : 0LL, heads ? " " : "", head);
    kx_test_strlist_add(l, line);
    if (S_ISDIR(sb.st_mode))
      snap_walk(a, rl, heads, l);
  }
  closedir(d);
}

char *kx_test_snapshot(const char *abs, int heads) {
  kx_test_strlist l = {0};
  snap_walk(abs, "", heads, &l);
  kx_test_strlist_sort(&l);
  size_t len = 1;
  for (size_t i = 0; i < l.n; i++) len += strlen(l.v[i]) + 1;
  char *out = malloc(len);
  assert_non_null(out);
  out[0] = '\0';
  for (size_t i = 0; i < l.n; i++) {
    strcat(out, l.v[i]);
    strcat(out, "\n");
  }
  kx_test_strlist_free(&l);
  return out;
}

int kx_test_snapshot_has(const char *abs, const char *part) {
  char *s = kx_test_snapshot(abs, 0);
  int found = strstr(s, part) != NULL;
  free(s);
  return found;
}
