/* paths: the stem rule (hostile stems, tests/data/naming_cases.json), duplicate detection,
 * confinement through symbolic links, and staging (check creates nothing, commit places all,
 * abort leaves the root as it was, no-replace races, overwrite), and the start-up sweep.
 * Every test works in its own mkdtemp root under /tmp. */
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
#include <cJSON.h>

#include "store/confine.h"
#include "store/naming.h"
#include "store/stage.h"
#include "store/store.h"

/* Mirrors of the format table's naming columns, so these tests do not depend on it. */
static const kx_format_desc fmt_npz = {.name = "npz", .single_suffix = ".npz", .multi_ext = ".npz"};
static const kx_format_desc fmt_bvh = {.name = "bvh", .single_suffix = ".bvh", .multi_ext = ".bvh"};
static const kx_format_desc fmt_csv = {.name = "csv", .single_suffix = ".csv", .multi_ext = ".csv"};
static const kx_format_desc fmt_amass = {
    .name = "amass", .single_suffix = "_amass.npz", .multi_prefix = "amass_", .multi_ext = ".npz"};

static const kx_format_desc *my_format(const char *name) {
  const kx_format_desc *all[] = {&fmt_npz, &fmt_bvh, &fmt_csv, &fmt_amass};
  for (size_t i = 0; i < 4; i++)
    if (strcmp(all[i]->name, name) == 0)
      return all[i];
  return NULL;
}

/* ---- file-system helpers ---------------------------------------------------- */

typedef struct root {
  char path[256];
  int fd;
} root;

static int root_setup(void **state) {
  root *r = calloc(1, sizeof *r);
  assert_non_null(r);
  snprintf(r->path, sizeof r->path, "/tmp/kx-paths-XXXXXX");
  assert_non_null(mkdtemp(r->path));
  kx_error err;
  r->fd = kx_confine_open_root(r->path, &err);
  assert_true(r->fd >= 0);
  *state = r;
  return 0;
}

static void rm_rf(const char *path) {
  struct stat sb;
  if (lstat(path, &sb) < 0)
    return;
  if (S_ISDIR(sb.st_mode)) {
    DIR *d = opendir(path);
    if (d) {
      struct dirent *e;
      while ((e = readdir(d))) {
        if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, ".."))
          continue;
        char sub[4096 + 300];
        snprintf(sub, sizeof sub, "%s/%s", path, e->d_name);
        rm_rf(sub);
      }
      closedir(d);
    }
    rmdir(path);
  } else {
    unlink(path);
  }
}

static int root_teardown(void **state) {
  root *r = *state;
  close(r->fd);
  rm_rf(r->path);
  free(r);
  return 0;
}

static void pathf(char *out, size_t cap, const root *r, const char *rel) {
  snprintf(out, cap, "%s/%s", r->path, rel);
}

static void put_file(const root *r, const char *rel, const char *content) {
  char p[8192];
  pathf(p, sizeof p, r, rel);
  FILE *f = fopen(p, "wb");
  assert_non_null(f);
  fputs(content, f);
  fclose(f);
}

static void put_dir(const root *r, const char *rel) {
  char p[8192];
  pathf(p, sizeof p, r, rel);
  assert_int_equal(mkdir(p, 0755), 0);
}

static void put_link(const root *r, const char *rel, const char *target) {
  char p[8192];
  pathf(p, sizeof p, r, rel);
  assert_int_equal(symlink(target, p), 0);
}

/* Contents of a file below the root (malloc'd), or NULL when it cannot be read. */
static char *get_file(const root *r, const char *rel) {
  char p[8192];
  pathf(p, sizeof p, r, rel);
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

static int is_regular(const root *r, const char *rel) {
  char p[8192];
  struct stat sb;
  pathf(p, sizeof p, r, rel);
  return lstat(p, &sb) == 0 && S_ISREG(sb.st_mode);
}

static int exists_at(const char *abs) {
  struct stat sb;
  return lstat(abs, &sb) == 0;
}

typedef struct strlist {
  char **v;
  size_t n, cap;
} strlist;

static void strlist_add(strlist *l, const char *s) {
  if (l->n == l->cap) {
    l->cap = l->cap ? l->cap * 2 : 16;
    l->v = realloc(l->v, l->cap * sizeof *l->v);
    assert_non_null(l->v);
  }
  l->v[l->n] = strdup(s);
  assert_non_null(l->v[l->n]);
  l->n++;
}

static void snap_walk(const char *abs, const char *rel, strlist *l) {
  DIR *d = opendir(abs);
  assert_non_null(d);
  struct dirent *e;
  while ((e = readdir(d))) {
    if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, ".."))
      continue;
    char a[8192], rl[8192], line[8400];
    snprintf(a, sizeof a, "%s/%s", abs, e->d_name);
    snprintf(rl, sizeof rl, "%s%s%s", rel, *rel ? "/" : "", e->d_name);
    struct stat sb;
    assert_int_equal(lstat(a, &sb), 0);
    char kind = S_ISDIR(sb.st_mode)   ? 'd'
                : S_ISLNK(sb.st_mode) ? 'l'
                : S_ISREG(sb.st_mode) ? 'f'
                                      : '?';
    snprintf(line, sizeof line, "%c %s %lld", kind, rl,
             S_ISREG(sb.st_mode) ? (long long)sb.st_size : 0LL);
    strlist_add(l, line);
    if (S_ISDIR(sb.st_mode))
      snap_walk(a, rl, l);
  }
  closedir(d);
}

static int cmp_str(const void *a, const void *b) {
  return strcmp(*(char *const *)a, *(char *const *)b);
}

/* Every entry below abs ("kind path size"), sorted, one a line (malloc'd). */
static char *snapshot_abs(const char *abs) {
  strlist l = {0};
  snap_walk(abs, "", &l);
  if (l.n)
    qsort(l.v, l.n, sizeof *l.v, cmp_str);
  size_t len = 1;
  for (size_t i = 0; i < l.n; i++) len += strlen(l.v[i]) + 1;
  char *out = malloc(len);
  assert_non_null(out);
  out[0] = '\0';
  for (size_t i = 0; i < l.n; i++) {
    strcat(out, l.v[i]);
    strcat(out, "\n");
    free(l.v[i]);
  }
  free(l.v);
  return out;
}

static char *snapshot(const root *r) { return snapshot_abs(r->path); }

static int has_temporaries(const root *r) {
  char *s = snapshot(r);
  int found = strstr(s, KX_TMP_PREFIX) != NULL;
  free(s);
  return found;
}

/* Stages rel with the given content; returns 0 or -1 with err. */
static int stage_write(kx_stage *st, const char *rel, const char *content, kx_error *err) {
  int fd = kx_stage_open(st, rel, err);
  if (fd < 0)
    return -1;
  size_t n = strlen(content);
  assert_int_equal(write(fd, content, n), (ssize_t)n);
  assert_int_equal(close(fd), 0);
  return 0;
}

/* ---- naming --------------------------------------------------------------------- */

static void test_hostile_stems(void **state) {
  (void)state;
  char longstem[KX_STEM_MAX + 10], longcomp[300];
  memset(longstem, 'a', sizeof longstem - 1);
  longstem[sizeof longstem - 1] = '\0';
  for (size_t i = 10; i < sizeof longstem - 1; i += 10) longstem[i] = '/';
  memset(longcomp, 'b', 256);
  longcomp[256] = '\0';
  const char *bad[] = {
      "",        "/",      "/etc/passwd", "/abs/walk",   "..",           "../x",
      "a/..",    "a/../b", "a/../../b",   ".",           "./a",          "a/./b",
      "a/.",     "a//b",   "//a",         "a/",          "runs/walk/",   ".npz",
      ".bvh",    ".csv",   "a/.npz",      "a/.csv",      "..npz",        "a/..bvh",
      "a\nb",    "a\tb",   "a\x01z",      "a\x7f",       "\x1b[31m",     "a\rb",
      "..\\..",  "a\\b",   "\\abs",       "..\\..\\etc", ".kxtmp-1-2-x", "a/.kxtmp-b/c",
      ".kxtmp-", longstem, longcomp,
  };
  for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
    char clean[KX_STEM_MAX], base[KX_STEM_MAX];
    kx_error err;
    kx_error_clear(&err);
    int rc = kx_name_clean_stem(bad[i], clean, sizeof clean, base, sizeof base, &err);
    if (rc != -1 || err.code != KX_E_BAD_PATH)
      fail_msg("stem #%zu '%s' was accepted", i, bad[i]);
    assert_memory_equal(err.message, "output: ", 8);
  }
  /* NULL is refused too */
  char clean[16], base[16];
  kx_error err;
  assert_int_equal(kx_name_clean_stem(NULL, clean, sizeof clean, base, sizeof base, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
}

static void test_stem_messages(void **state) {
  (void)state;
  char clean[KX_STEM_MAX], base[KX_STEM_MAX];
  kx_error err;
  kx_name_clean_stem("a/.npz", clean, sizeof clean, base, sizeof base, &err);
  assert_non_null(strstr(err.message, "empty last component"));
  kx_name_clean_stem("/x", clean, sizeof clean, base, sizeof base, &err);
  assert_non_null(strstr(err.message, "absolute"));
  kx_name_clean_stem("a/../b", clean, sizeof clean, base, sizeof base, &err);
  assert_non_null(strstr(err.message, "'..'"));
  kx_name_clean_stem("ab\x01", clean, sizeof clean, base, sizeof base, &err);
  assert_non_null(strstr(err.message, "0x01 at byte 2"));
  kx_name_clean_stem("a\\b", clean, sizeof clean, base, sizeof base, &err);
  assert_non_null(strstr(err.message, "backslash"));
  kx_name_clean_stem("x/.kxtmp-1", clean, sizeof clean, base, sizeof base, &err);
  assert_non_null(strstr(err.message, "reserved"));
}

static void test_clean_stem_ok(void **state) {
  (void)state;
  struct {
    const char *in, *clean, *base;
  } cases[] = {
      {"walk", "walk", "walk"},
      {"runs/walk.npz", "runs/walk", "walk"},
      {"x.bvh", "x", "x"},
      {"x.csv", "x", "x"},
      {"x.NPZ", "x.NPZ", "x.NPZ"},
      {"run.v2", "run.v2", "run.v2"},
      {"a.npz.npz", "a.npz", "a.npz"},
      {"a/b/c", "a/b/c", "c"},
      {"...", "...", "..."},
      {".hidden", ".hidden", ".hidden"},
      {"x.kxtmp-", "x.kxtmp-", "x.kxtmp-"},
  };
  for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
    char clean[KX_STEM_MAX], base[KX_STEM_MAX];
    kx_error err;
    assert_int_equal(kx_name_clean_stem(cases[i].in, clean, sizeof clean, base, sizeof base, &err),
                     0);
    assert_string_equal(clean, cases[i].clean);
    assert_string_equal(base, cases[i].base);
  }
  /* exactly KX_STEM_MAX-1 bytes fits; too small buffers are refused, not overrun */
  char stem[KX_STEM_MAX];
  memset(stem, 'a', sizeof stem - 1);
  stem[sizeof stem - 1] = '\0';
  for (size_t i = 200; i < sizeof stem - 1; i += 200) stem[i] = '/';
  char clean[KX_STEM_MAX], base[KX_STEM_MAX], tiny[4];
  kx_error err;
  assert_int_equal(kx_name_clean_stem(stem, clean, sizeof clean, base, sizeof base, &err), 0);
  assert_int_equal(kx_name_clean_stem("walk", tiny, sizeof tiny, base, sizeof base, &err), -1);
  assert_int_equal(kx_name_clean_stem("walk", clean, sizeof clean, tiny, sizeof tiny, &err), -1);
}

static void test_output_names(void **state) {
  (void)state;
  char out[KX_PATH_MAX];
  kx_error err;
  assert_int_equal(kx_name_output("runs/walk", "walk", 1, 0, &fmt_amass, out, sizeof out, &err), 0);
  assert_string_equal(out, "runs/walk_amass.npz");
  assert_int_equal(kx_name_output("runs/walk", "walk", 2, 1, &fmt_amass, out, sizeof out, &err), 0);
  assert_string_equal(out, "runs/walk/amass_01.npz");
  assert_int_equal(kx_name_output("runs/walk", "walk", 2, 1, &fmt_csv, out, sizeof out, &err), 0);
  assert_string_equal(out, "runs/walk/walk_01.csv");
  assert_int_equal(kx_name_output("w", "w", 150, 100, &fmt_bvh, out, sizeof out, &err), 0);
  assert_string_equal(out, "w/w_100.bvh");
  assert_int_equal(kx_name_output("w", "w", 150, 149, &fmt_npz, out, sizeof out, &err), 0);
  assert_string_equal(out, "w/w_149.npz");
  /* sample out of range, small buffer */
  assert_int_equal(kx_name_output("w", "w", 2, 2, &fmt_npz, out, sizeof out, &err), -1);
  assert_int_equal(kx_name_output("w", "w", 0, 0, &fmt_npz, out, sizeof out, &err), -1);
  char small[8];
  assert_int_equal(kx_name_output("walking", "walking", 1, 0, &fmt_npz, small, sizeof small, &err),
                   -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  /* a 250-byte base fits alone but not as <base>_00.npz */
  char base[251];
  memset(base, 'q', 250);
  base[250] = '\0';
  assert_int_equal(kx_name_output(base, base, 1, 0, &fmt_npz, out, sizeof out, &err), 0);
  assert_int_equal(kx_name_output(base, base, 2, 0, &fmt_npz, out, sizeof out, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
}

/* The real table must name files as the mirrors above do. */
static void test_format_table_naming(void **state) {
  (void)state;
  const char *names[] = {"npz", "bvh", "csv", "amass"};
  for (size_t i = 0; i < 4; i++) {
    const kx_format_desc *real = kx_format_find(names[i]), *mine = my_format(names[i]);
    assert_non_null(real);
    assert_string_equal(real->single_suffix, mine->single_suffix);
    assert_string_equal(real->multi_ext, mine->multi_ext);
    if (mine->multi_prefix) {
      assert_non_null(real->multi_prefix);
      assert_string_equal(real->multi_prefix, mine->multi_prefix);
    } else {
      assert_null(real->multi_prefix);
    }
  }
}

static void test_check_unique(void **state) {
  (void)state;
  kx_error err;
  const char *ok[] = {"a/a_00.npz", "a/amass_00.npz", "a/a_01.npz", "a/amass_01.npz"};
  assert_int_equal(kx_name_check_unique(ok, 4, &err), 0);
  assert_int_equal(kx_name_check_unique(ok, 0, &err), 0);
  assert_int_equal(kx_name_check_unique(ok, 1, &err), 0);
  const char *dup[] = {"z/1", "amass/amass_00.npz", "amass/amass_01.npz", "q",
                       "amass/amass_00.npz"};
  kx_error_clear(&err);
  assert_int_equal(kx_name_check_unique(dup, 5, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_non_null(strstr(err.message, "'amass/amass_00.npz'"));
  /* the input order is untouched */
  assert_string_equal(dup[0], "z/1");
  assert_string_equal(dup[4], "amass/amass_00.npz");
}

static char *data_path(const char *rel) {
  const char *d = getenv("KX_TEST_DATA");
  if (!d)
    d = "tests/data";
  char *p = malloc(strlen(d) + strlen(rel) + 2);
  assert_non_null(p);
  sprintf(p, "%s/%s", d, rel);
  return p;
}

static cJSON *load_cases(void) {
  char *p = data_path("naming_cases.json");
  FILE *f = fopen(p, "rb");
  if (!f)
    fail_msg("cannot open %s", p);
  free(p);
  fseek(f, 0, SEEK_END);
  long n = ftell(f);
  fseek(f, 0, SEEK_SET);
  char *buf = malloc((size_t)n + 1);
  assert_non_null(buf);
  assert_int_equal(fread(buf, 1, (size_t)n, f), (size_t)n);
  buf[n] = '\0';
  fclose(f);
  cJSON *j = cJSON_Parse(buf);
  free(buf);
  assert_non_null(j);
  assert_true(cJSON_IsArray(j));
  return j;
}

/* Names one case's files (sample-major, formats in request order) as a job would:
 * clean the stem, name each file, refuse duplicates. Returns the count or -1. */
static int name_case(const cJSON *c, char (*out)[KX_PATH_MAX], int cap, kx_error *err) {
  const char *stem = cJSON_GetObjectItem(c, "stem")->valuestring;
  int samples = cJSON_GetObjectItem(c, "samples")->valueint;
  const cJSON *formats = cJSON_GetObjectItem(c, "formats");
  char clean[KX_STEM_MAX], base[KX_STEM_MAX];
  if (kx_name_clean_stem(stem, clean, sizeof clean, base, sizeof base, err) < 0)
    return -1;
  int n = 0;
  for (int s = 0; s < samples; s++) {
    const cJSON *fj;
    cJSON_ArrayForEach(fj, formats) {
      const kx_format_desc *fmt = my_format(fj->valuestring);
      assert_non_null(fmt);
      assert_true(n < cap);
      if (kx_name_output(clean, base, samples, s, fmt, out[n], KX_PATH_MAX, err) < 0)
        return -1;
      n++;
    }
  }
  const char **ptrs = malloc((size_t)n * sizeof *ptrs);
  assert_non_null(ptrs);
  for (int i = 0; i < n; i++) ptrs[i] = out[i];
  int rc = kx_name_check_unique(ptrs, n, err);
  free(ptrs);
  return rc < 0 ? -1 : n;
}

static void test_naming_cases(void **state) {
  root *r = *state;
  cJSON *cases = load_cases();
  enum { CAP = 512 };
  char(*paths)[KX_PATH_MAX] = malloc(CAP * sizeof *paths);
  assert_non_null(paths);
  int n_ok = 0, n_bad = 0, idx = 0;
  const cJSON *c;
  cJSON_ArrayForEach(c, cases) {
    const char *stem = cJSON_GetObjectItem(c, "stem")->valuestring;
    const cJSON *expect = cJSON_GetObjectItem(c, "paths");
    const cJSON *error = cJSON_GetObjectItem(c, "error");
    kx_error err;
    kx_error_clear(&err);
    int n = name_case(c, paths, CAP, &err);
    if (error) {
      if (n >= 0)
        fail_msg("case %d '%s': accepted, expected %s", idx, stem, error->valuestring);
      assert_string_equal(kx_code_name(err.code), error->valuestring);
      n_bad++;
    } else {
      if (n < 0)
        fail_msg("case %d '%s': %s", idx, stem, err.message);
      assert_int_equal(n, cJSON_GetArraySize(expect));
      for (int i = 0; i < n; i++) {
        if (strcmp(paths[i], cJSON_GetArrayItem(expect, i)->valuestring) != 0)
          fail_msg("case %d '%s': path %d is '%s', expected '%s'", idx, stem, i, paths[i],
                   cJSON_GetArrayItem(expect, i)->valuestring);
      }
      /* and they really can be written: stage, commit, find each as a regular file */
      kx_stage st;
      kx_stage_init(&st, r->fd, 0, 0);
      for (int i = 0; i < n; i++) {
        if (kx_stage_check(&st, paths[i], &err) < 0)
          fail_msg("check %s: %s", paths[i], err.message);
      }
      for (int i = 0; i < n; i++) {
        if (stage_write(&st, paths[i], paths[i], &err) < 0)
          fail_msg("open %s: %s", paths[i], err.message);
      }
      if (kx_stage_commit(&st, &err) < 0)
        fail_msg("commit '%s': %s", stem, err.message);
      kx_stage_free(&st);
      for (int i = 0; i < n; i++) {
        char *got = get_file(r, paths[i]);
        if (!got)
          fail_msg("case %d: %s was not written", idx, paths[i]);
        assert_string_equal(got, paths[i]);
        free(got);
      }
      /* the next case starts from an empty root */
      char *snap = snapshot(r);
      assert_null(strstr(snap, KX_TMP_PREFIX));
      free(snap);
      DIR *d = opendir(r->path);
      struct dirent *e;
      while ((e = readdir(d))) {
        if (strcmp(e->d_name, ".") && strcmp(e->d_name, "..")) {
          char sub[8192];
          pathf(sub, sizeof sub, r, e->d_name);
          rm_rf(sub);
        }
      }
      closedir(d);
      n_ok++;
    }
    idx++;
  }
  assert_true(n_ok >= 20);
  assert_true(n_bad >= 20);
  free(paths);
  cJSON_Delete(cases);
}

/* ---- confinement -------------------------------------------------------------- */

static void test_open_root_creates(void **state) {
  root *r = *state;
  char nested[512];
  snprintf(nested, sizeof nested, "%s/x/y/z", r->path);
  kx_error err;
  int fd = kx_confine_open_root(nested, &err);
  assert_true(fd >= 0);
  struct stat sb;
  assert_int_equal(fstat(fd, &sb), 0);
  assert_true(S_ISDIR(sb.st_mode));
  close(fd);
  /* again: it exists now */
  fd = kx_confine_open_root(nested, &err);
  assert_true(fd >= 0);
  close(fd);
  /* a root below a regular file cannot be made */
  put_file(r, "plain", "x");
  snprintf(nested, sizeof nested, "%s/plain/sub", r->path);
  kx_error_clear(&err);
  assert_int_equal(kx_confine_open_root(nested, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
}

static void test_symlink_escape(void **state) {
  root *r = *state;
  char outside[256];
  snprintf(outside, sizeof outside, "/tmp/kx-outside-XXXXXX");
  assert_non_null(mkdtemp(outside));
  put_dir(r, "runs");
  put_link(r, "esc", outside);      /* absolute, outside */
  put_link(r, "runs/up", "../../"); /* relative, climbs out */
  char rel_out[300];
  snprintf(rel_out, sizeof rel_out, "../..%s", outside);
  put_link(r, "runs/rel", rel_out); /* relative, lands in the outside folder */
  char *before = snapshot(r);
  const char *targets[] = {"esc/x.npz", "esc/new/x.npz", "runs/up/x.npz", "runs/rel/x.npz",
                           "runs/rel/deeper/x.npz"};
  for (int ow = 0; ow < 2; ow++) {
    for (size_t i = 0; i < sizeof targets / sizeof targets[0]; i++) {
      kx_stage st;
      kx_stage_init(&st, r->fd, ow, 0);
      kx_error err;
      kx_error_clear(&err);
      assert_int_equal(kx_stage_check(&st, targets[i], &err), -1);
      assert_int_equal(err.code, KX_E_BAD_PATH);
      assert_non_null(strstr(err.message, "leaves the output root through a symbolic link"));
      kx_error_clear(&err);
      assert_int_equal(kx_stage_open(&st, targets[i], &err), -1);
      assert_int_equal(err.code, KX_E_BAD_PATH);
      kx_stage_abort(&st);
      kx_stage_free(&st);
    }
  }
  /* the folder named in the message is the link */
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  kx_stage_check(&st, "esc/new/x.npz", &err);
  assert_non_null(strstr(err.message, "'esc'"));
  kx_stage_free(&st);
  /* nothing appeared outside, nothing changed inside */
  char *out_snap = snapshot_abs(outside);
  assert_string_equal(out_snap, "");
  char *after = snapshot(r);
  assert_string_equal(before, after);
  /* kx_confine_open_dir refuses them in both modes */
  assert_int_equal(kx_confine_open_dir(r->fd, "esc", 0, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_int_equal(kx_confine_open_dir(r->fd, "runs/up", 0, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_int_equal(kx_confine_open_dir(r->fd, "esc", 1, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_int_equal(kx_confine_open_dir(r->fd, "..", 1, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_int_equal(kx_confine_open_dir(r->fd, "..", 0, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  free(before);
  free(after);
  free(out_snap);
  rm_rf(outside);
}

static void test_symlink_inside(void **state) {
  root *r = *state;
  put_dir(r, "real");
  put_dir(r, "other");
  put_link(r, "link", "real");          /* relative, stays inside */
  put_link(r, "other/back", "../real"); /* climbs up but stays inside */
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  assert_int_equal(kx_stage_check(&st, "link/a.npz", &err), 0);
  assert_int_equal(kx_stage_check(&st, "other/back/sub/b.npz", &err), 0);
  assert_int_equal(stage_write(&st, "link/a.npz", "A", &err), 0);
  assert_int_equal(stage_write(&st, "other/back/sub/b.npz", "B", &err), 0);
  assert_int_equal(kx_stage_commit(&st, &err), 0);
  kx_stage_free(&st);
  assert_true(is_regular(r, "real/a.npz"));
  assert_true(is_regular(r, "real/sub/b.npz"));
  /* the links are still links */
  char p[512];
  struct stat sb;
  pathf(p, sizeof p, r, "link");
  assert_int_equal(lstat(p, &sb), 0);
  assert_true(S_ISLNK(sb.st_mode));
  /* openat2 follows it; the fallback walk refuses every link */
  int fd = kx_confine_open_dir(r->fd, "link", 0, &err);
  assert_true(fd >= 0);
  close(fd);
  fd = kx_confine_open_dir(r->fd, "real/sub", 1, &err);
  assert_true(fd >= 0);
  close(fd);
  fd = kx_confine_open_dir(r->fd, "", 1, &err);
  assert_true(fd >= 0);
  close(fd);
  kx_error_clear(&err);
  assert_int_equal(kx_confine_open_dir(r->fd, "link", 1, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_non_null(strstr(err.message, "symbolic link"));
  assert_int_equal(kx_confine_open_dir(r->fd, "other/back", 1, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  put_file(r, "file", "x");
  assert_int_equal(kx_confine_open_dir(r->fd, "file", 1, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_non_null(strstr(err.message, "not a folder"));
  assert_int_equal(kx_confine_open_dir(r->fd, "nope", 1, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
}

static void test_component_is_file(void **state) {
  root *r = *state;
  put_file(r, "file", "content");
  put_dir(r, "d");
  put_file(r, "d/f", "content");
  put_link(r, "tofile", "file");
  char *before = snapshot(r);
  const char *targets[] = {"file/x.npz", "file/sub/x.npz", "d/f/x.npz", "tofile/x.npz"};
  for (size_t i = 0; i < sizeof targets / sizeof targets[0]; i++) {
    kx_stage st;
    kx_stage_init(&st, r->fd, 1, 0);
    kx_error err;
    kx_error_clear(&err);
    assert_int_equal(kx_stage_check(&st, targets[i], &err), -1);
    assert_int_equal(err.code, KX_E_BAD_PATH);
    assert_non_null(strstr(err.message, "not a folder"));
    kx_error_clear(&err);
    assert_int_equal(kx_stage_open(&st, targets[i], &err), -1);
    assert_int_equal(err.code, KX_E_BAD_PATH);
    kx_stage_abort(&st);
    kx_stage_free(&st);
  }
  char *after = snapshot(r);
  assert_string_equal(before, after);
  free(before);
  free(after);
}

static void test_dangling_link_folder(void **state) {
  root *r = *state;
  put_link(r, "dang", "missing");
  char *before = snapshot(r);
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  assert_int_equal(kx_stage_check(&st, "dang/x.npz", &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_int_equal(kx_stage_open(&st, "dang/x.npz", &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  kx_stage_abort(&st);
  kx_stage_free(&st);
  char *after = snapshot(r);
  assert_string_equal(before, after);
  free(before);
  free(after);
}

/* ---- staging -------------------------------------------------------------------- */

static void test_check_creates_nothing(void **state) {
  root *r = *state;
  put_dir(r, "runs");
  char *before = snapshot(r);
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  assert_int_equal(kx_stage_check(&st, "runs/a/b/c/x.npz", &err), 0);
  assert_int_equal(kx_stage_check(&st, "new/x.npz", &err), 0);
  assert_int_equal(kx_stage_check(&st, "top.npz", &err), 0);
  assert_int_equal(st.n_files, 0);
  assert_int_equal(st.n_dirs, 0);
  kx_stage_free(&st);
  char *after = snapshot(r);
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
  root *r = *state;
  put_dir(r, "runs");
  put_file(r, "runs/walk.npz", "old");
  put_link(r, "runs/link.npz", "nowhere");
  put_dir(r, "runs/dir.npz");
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
  char *got = get_file(r, "runs/walk.npz");
  assert_string_equal(got, "old");
  free(got);
  assert_false(has_temporaries(r));
}

static void test_overwrite_replaces(void **state) {
  root *r = *state;
  put_dir(r, "runs");
  put_file(r, "runs/walk.npz", "old contents");
  put_file(r, "victim", "untouched");
  put_link(r, "runs/walk.bvh", "../victim");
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
  char *got = get_file(r, "runs/walk.npz");
  assert_string_equal(got, "NEW");
  free(got);
  /* the link itself was replaced, its target left alone */
  assert_true(is_regular(r, "runs/walk.bvh"));
  got = get_file(r, "runs/walk.bvh");
  assert_string_equal(got, "BVH");
  free(got);
  got = get_file(r, "victim");
  assert_string_equal(got, "untouched");
  free(got);
  got = get_file(r, "runs/walk.csv");
  assert_string_equal(got, "CSV");
  free(got);
  /* the old versions set aside by the exchange are gone */
  assert_false(has_temporaries(r));
}

/* With overwrite, a failure during commit puts the old files back. */
static void test_overwrite_failure_restores(void **state) {
  root *r = *state;
  put_file(r, "a.npz", "old a");
  put_file(r, "b.npz", "old b");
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
  put_dir(r, "c.npz");
  char *before = snapshot(r);
  kx_error_clear(&err);
  assert_int_equal(kx_stage_commit(&st, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_non_null(strstr(err.message, "'c.npz'"));
  kx_stage_abort(&st);
  kx_stage_free(&st);
  char *got = get_file(r, "a.npz");
  assert_string_equal(got, "old a");
  free(got);
  got = get_file(r, "b.npz");
  assert_string_equal(got, "old b");
  free(got);
  assert_false(has_temporaries(r));
  char *after = snapshot(r);
  /* before had the three temporaries; after is before without them */
  assert_non_null(strstr(before, KX_TMP_PREFIX));
  assert_string_equal(after, "d c.npz 0\nf a.npz 5\nf b.npz 5\n");
  free(before);
  free(after);
}

/* ---- overwrite without RENAME_EXCHANGE ---------------------------------------------
 * kx_stage_test_fallback makes the stage act as on a file system without RENAME_EXCHANGE
 * (and, in the second mode, without hard links), where the old target is kept under a
 * backup temporary until the request commits. */

static const int fallback_modes[] = {KX_PATHS_NO_EXCHANGE, KX_PATHS_NO_LINK};

static int fallback_teardown(void **state) {
  kx_stage_test_fallback(KX_PATHS_REAL); /* even when an assertion left the test early */
  return root_teardown(state);
}

/* The second of two overwritten targets turns into a non-empty folder before commit: the
 * first must keep its old content, and no temporary or backup may remain. */
static void test_fallback_failure_restores(void **state) {
  root *r = *state;
  for (size_t m = 0; m < sizeof fallback_modes / sizeof fallback_modes[0]; m++) {
    put_file(r, "a.npz", "old a");
    put_file(r, "b.npz", "old b");
    kx_stage_test_fallback(fallback_modes[m]);
    kx_stage st;
    kx_stage_init(&st, r->fd, 1, (int)m);
    kx_error err;
    assert_int_equal(kx_stage_check(&st, "a.npz", &err), 0);
    assert_int_equal(kx_stage_check(&st, "b.npz", &err), 0);
    assert_int_equal(stage_write(&st, "a.npz", "new a", &err), 0);
    assert_int_equal(stage_write(&st, "b.npz", "new b", &err), 0);
    char p[8192];
    pathf(p, sizeof p, r, "b.npz");
    assert_int_equal(unlink(p), 0);
    put_dir(r, "b.npz");
    put_file(r, "b.npz/inside", "x");
    kx_error_clear(&err);
    assert_int_equal(kx_stage_commit(&st, &err), -1);
    assert_non_null(strstr(err.message, "'b.npz'"));
    kx_stage_abort(&st);
    kx_stage_free(&st);
    kx_stage_test_fallback(KX_PATHS_REAL);
    char *got = get_file(r, "a.npz");
    assert_non_null(got);
    assert_string_equal(got, "old a");
    free(got);
    char *after = snapshot(r);
    assert_string_equal(after, "d b.npz 0\nf a.npz 5\nf b.npz/inside 1\n");
    free(after);
    rm_rf(p);
  }
}

/* A successful overwrite places the new content and leaves no backup; a hard link to the
 * old file keeps the old content (the old inode is set aside, never written), and a
 * symbolic link target is replaced itself, its target untouched. */
static void test_fallback_overwrite_replaces(void **state) {
  root *r = *state;
  put_dir(r, "runs");
  put_file(r, "victim", "untouched");
  for (size_t m = 0; m < sizeof fallback_modes / sizeof fallback_modes[0]; m++) {
    char a[8192], keep[8192], lnk[8192];
    pathf(a, sizeof a, r, "a.npz");
    pathf(keep, sizeof keep, r, "keep");
    pathf(lnk, sizeof lnk, r, "runs/b.bvh");
    unlink(a);
    unlink(keep);
    unlink(lnk);
    put_file(r, "a.npz", "old a");
    assert_int_equal(link(a, keep), 0);
    put_file(r, "runs/b.npz", "old b");
    put_link(r, "runs/b.bvh", "../victim");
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
      assert_true(is_regular(r, rels[i]));
      char *got = get_file(r, rels[i]);
      assert_non_null(got);
      assert_string_equal(got, news[i]);
      free(got);
    }
    char *got = get_file(r, "keep");
    assert_string_equal(got, "old a");
    free(got);
    got = get_file(r, "victim");
    assert_string_equal(got, "untouched");
    free(got);
    assert_false(has_temporaries(r));
    pathf(a, sizeof a, r, "runs/c.csv");
    assert_int_equal(unlink(a), 0);
  }
}

/* Run 0 writes new files; run 1 overwrites them with fsync on. */
static void test_commit_places_all(void **state) {
  root *r = *state;
  put_dir(r, "runs");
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
      assert_true(is_regular(r, f->tmp));
    }
    if (run == 0) {
      assert_int_equal(st.n_dirs, 1);
      assert_string_equal(st.dirs[0], "runs/walk");
    } else {
      assert_int_equal(st.n_dirs, 0);
    }
    /* nothing of this run is visible before the commit */
    for (int i = 0; i < N; i++) {
      char *got = get_file(r, rels[i]);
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
      char *got = get_file(r, rels[i]);
      assert_non_null(got);
      assert_string_equal(got, content[i]);
      free(got);
    }
    assert_false(has_temporaries(r));
    /* abort after commit removes nothing */
    kx_stage_abort(&st);
    kx_stage_free(&st);
    for (int i = 0; i < N; i++) assert_true(is_regular(r, rels[i]));
  }
}

static void test_abort_restores_root(void **state) {
  root *r = *state;
  put_dir(r, "runs");
  put_file(r, "runs/keep.txt", "keep");
  char *before = snapshot(r);
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  const char *rels[] = {"runs/a/b/c/x_00.npz", "runs/a/b/c/x_01.npz", "runs/a/y.npz",
                        "new/deep/z.npz",      "runs/top.npz",        "top.npz"};
  for (size_t i = 0; i < 6; i++) assert_int_equal(stage_write(&st, rels[i], "data", &err), 0);
  assert_int_equal(st.n_dirs, 5); /* runs/a, runs/a/b, runs/a/b/c, new, new/deep */
  char *mid = snapshot(r);
  assert_string_not_equal(mid, before);
  kx_stage_abort(&st);
  kx_stage_abort(&st); /* twice is harmless */
  kx_stage_free(&st);
  char *after = snapshot(r);
  assert_string_equal(before, after);
  free(before);
  free(mid);
  free(after);
}

/* Abort keeps a folder it created when someone else put a file in it meanwhile. */
static void test_abort_keeps_filled_folder(void **state) {
  root *r = *state;
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  assert_int_equal(stage_write(&st, "shared/sub/x.npz", "data", &err), 0);
  put_file(r, "shared/theirs.npz", "theirs");
  kx_stage_abort(&st);
  kx_stage_free(&st);
  char *after = snapshot(r);
  assert_string_equal(after, "d shared 0\nf shared/theirs.npz 6\n");
  free(after);
}

static void test_noreplace_race(void **state) {
  root *r = *state;
  put_dir(r, "other");
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 1);
  kx_error err;
  const char *rels[] = {"fresh/x_00.npz", "fresh/x_01.npz", "other/y.npz", "fresh/x_02.npz"};
  for (int i = 0; i < 4; i++) assert_int_equal(kx_stage_check(&st, rels[i], &err), 0);
  for (int i = 0; i < 4; i++) assert_int_equal(stage_write(&st, rels[i], "ours", &err), 0);
  /* someone else writes other/y.npz between check and commit */
  put_file(r, "other/y.npz", "theirs");
  kx_error_clear(&err);
  assert_int_equal(kx_stage_commit(&st, &err), -1);
  assert_int_equal(err.code, KX_E_EXISTS);
  assert_non_null(strstr(err.message, "'other/y.npz'"));
  kx_stage_free(&st);
  /* the files placed before the clash were taken back, the folder we made removed,
   * their file left alone */
  char *after = snapshot(r);
  assert_string_equal(after, "d other 0\nf other/y.npz 6\n");
  free(after);
  char *got = get_file(r, "other/y.npz");
  assert_string_equal(got, "theirs");
  free(got);
}

/* Two stages racing for one name: exactly one wins, the loser leaves nothing. */
static void test_two_stages_one_name(void **state) {
  root *r = *state;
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
  char *after = snapshot(r);
  assert_string_equal(after, "d race 0\nf race/w.npz 1\n");
  free(after);
  char *got = get_file(r, "race/w.npz");
  assert_string_equal(got, "A");
  free(got);
}

static void test_temp_name_long(void **state) {
  root *r = *state;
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
  assert_true(is_regular(r, rel));
  assert_false(has_temporaries(r));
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
  root *r = *state;
  enum { W = 4 };
  worker_arg *args = calloc(W, sizeof *args);
  assert_non_null(args);
  pthread_t th[W];
  for (int i = 0; i < W; i++) {
    args[i].root_fd = r->fd;
    assert_int_equal(pthread_create(&th[i], NULL, worker, &args[i]), 0);
  }
  for (int i = 0; i < W; i++) pthread_join(th[i], NULL);
  strlist all = {0};
  for (int i = 0; i < W; i++) {
    assert_int_equal(args[i].failures, 0);
    for (int k = 0; k < 50; k++) strlist_add(&all, args[i].names[k]);
  }
  qsort(all.v, all.n, sizeof *all.v, cmp_str);
  for (size_t i = 1; i < all.n; i++) assert_string_not_equal(all.v[i - 1], all.v[i]);
  for (size_t i = 0; i < all.n; i++) free(all.v[i]);
  free(all.v);
  free(args);
  assert_false(has_temporaries(r));
}

/* The stage keeps the folder of the last file open between check, open and commit: when
 * that folder is removed meanwhile (another request's abort), open walks again and makes
 * it; when a link to outside the root takes its place, open refuses it. */
static void test_cached_folder_removed(void **state) {
  root *r = *state;
  char a[512], ab[512];
  pathf(a, sizeof a, r, "a");
  pathf(ab, sizeof ab, r, "a/b");
  put_dir(r, "a");
  put_dir(r, "a/b");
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
  char *got = get_file(r, "a/b/x_01.npz");
  assert_non_null(got);
  assert_string_equal(got, "one");
  free(got);

  char outside[256];
  snprintf(outside, sizeof outside, "/tmp/kx-outside-XXXXXX");
  assert_non_null(mkdtemp(outside));
  put_dir(r, "c");
  kx_stage_init(&st, r->fd, 0, 0);
  assert_int_equal(kx_stage_check(&st, "c/y.npz", &err), 0);
  char c[512];
  pathf(c, sizeof c, r, "c");
  assert_int_equal(rmdir(c), 0);
  put_link(r, "c", outside);
  kx_error_clear(&err);
  assert_int_equal(kx_stage_open(&st, "c/y.npz", &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  kx_stage_abort(&st);
  kx_stage_free(&st);
  char *out_snap = snapshot_abs(outside);
  assert_string_equal(out_snap, "");
  free(out_snap);
  rm_rf(outside);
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
  root *r = *state;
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
  put_file(r, "p/q/d.npz", "theirs");
  assert_int_equal(kx_stage_commit(&st, &err), -1);
  kx_stage_free(&st);
  /* refused checks */
  kx_stage_init(&st, r->fd, 0, 0);
  assert_int_equal(kx_stage_check(&st, "p/q/a.npz", &err), -1);
  assert_int_equal(kx_stage_check(&st, "p/b.npz/x.npz", &err), -1);
  kx_stage_free(&st);
  assert_int_equal(open_fds(), before);
  assert_false(has_temporaries(r));
}

/* ---- start-up sweep ------------------------------------------------------------------ */

/* The local store's start-up recovery on the root (what the daemon runs before serving). */
static int recover(const root *r) {
  kx_store *store;
  kx_error err;
  assert_int_equal(kx_store_local_open(r->path, 0, &store, &err), 0);
  int n = kx_store_recover(store, &err);
  kx_store_close(store);
  return n;
}

static void test_remove_temporaries(void **state) {
  root *r = *state;
  char outside[256];
  snprintf(outside, sizeof outside, "/tmp/kx-outside-XXXXXX");
  assert_non_null(mkdtemp(outside));
  char p[512];
  snprintf(p, sizeof p, "%s/" KX_TMP_PREFIX "outside", outside);
  FILE *f = fopen(p, "w");
  assert_non_null(f);
  fclose(f);

  put_dir(r, "a");
  put_dir(r, "a/b");
  put_dir(r, "a/b/c");
  put_dir(r, KX_TMP_PREFIX "dir");
  put_file(r, KX_TMP_PREFIX "1-0-top.npz", "t");
  put_file(r, "a/" KX_TMP_PREFIX "1-1-x.npz", "t");
  put_file(r, "a/b/c/" KX_TMP_PREFIX "2-9-y.bvh", "t");
  put_file(r, KX_TMP_PREFIX "dir/" KX_TMP_PREFIX "inner", "t");
  put_file(r, "keep.npz", "k");
  put_file(r, "a/b/x" KX_TMP_PREFIX "not-a-prefix", "k");
  put_file(r, "a/b/c/.kxtmp", "k"); /* prefix without its dash */
  put_link(r, KX_TMP_PREFIX "link", "keep.npz");
  put_link(r, "a/out", outside);
  assert_int_equal(recover(r), 4);
  char *after = snapshot(r);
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
  assert_true(exists_at(p)); /* the link was not followed */
  assert_int_equal(recover(r), 0);
  rm_rf(outside);
}

/* Removes what a crashed stage left: staged but never committed. */
static void test_remove_temporaries_after_crash(void **state) {
  root *r = *state;
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  assert_int_equal(stage_write(&st, "runs/w/w_00.npz", "x", &err), 0);
  assert_int_equal(stage_write(&st, "runs/w/w_01.npz", "x", &err), 0);
  assert_int_equal(stage_write(&st, "top.npz", "x", &err), 0);
  kx_stage_free(&st); /* "crash": no commit, no abort */
  assert_int_equal(recover(r), 3);
  assert_false(has_temporaries(r));
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_hostile_stems),
      cmocka_unit_test(test_stem_messages),
      cmocka_unit_test(test_clean_stem_ok),
      cmocka_unit_test(test_output_names),
      cmocka_unit_test(test_format_table_naming),
      cmocka_unit_test(test_check_unique),
      cmocka_unit_test_setup_teardown(test_naming_cases, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_open_root_creates, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_symlink_escape, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_symlink_inside, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_component_is_file, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_dangling_link_folder, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_check_creates_nothing, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_exists_without_overwrite, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_overwrite_replaces, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_overwrite_failure_restores, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_fallback_failure_restores, root_setup,
                                      fallback_teardown),
      cmocka_unit_test_setup_teardown(test_fallback_overwrite_replaces, root_setup,
                                      fallback_teardown),
      cmocka_unit_test_setup_teardown(test_commit_places_all, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_abort_restores_root, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_abort_keeps_filled_folder, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_noreplace_race, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_two_stages_one_name, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_temp_name_long, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_concurrent_temporaries, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_cached_folder_removed, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_stage_closes_folders, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_remove_temporaries, root_setup, root_teardown),
      cmocka_unit_test_setup_teardown(test_remove_temporaries_after_crash, root_setup,
                                      root_teardown),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
