/* naming.c: the stem rule (hostile stems, tests/data/naming_cases.json, each case's files
 * then written through a stage), output names per format and sample, duplicate detection.
 * The tests that write work in their own mkdtemp root under /tmp. */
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

#include "export/formats.h"
#include "fsutil.h"
#include "job/naming.h"
#include "store/stage.h"
#include "storetest.h"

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
      "",
      "/",
      "/etc/passwd",
      "/abs/walk",
      "..",
      "../x",
      "a/..",
      "a/../b",
      "a/../../b",
      ".",
      "./a",
      "a/./b",
      "a/.",
      "a//b",
      "//a",
      "a/",
      "runs/walk/",
      ".npz",
      ".bvh",
      ".csv",
      "a/.npz",
      "a/.csv",
      "..npz",
      "a/..bvh",
      "a\nb",
      "a\tb",
      "a\x01z",
      "a\x7f",
      "\x1b[31m",
      "a\rb",
      "..\\..",
      "a\\b",
      "\\abs",
      "..\\..\\etc",
      ".kxtmp-1-2-x",
      "a/.kxtmp-b/c",
      ".kxtmp-",
      longstem,
      longcomp,
      "a\xe2\x80\xa8"
      "b",
      "a\xe2\x80\xa9",
      "a\xc2\x85"
      "b",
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
  /* the separators U+2028/2029 and the C1 controls: named as characters */
  {
    char c[32], b[32];
    kx_error e;
    assert_int_equal(kx_name_clean_stem("a\xe2\x80\xa8"
                                        "b",
                                        c, sizeof c, b, sizeof b, &e),
                     -1);
    assert_string_equal(e.message, "output: control character U+2028 at byte 1");
    assert_int_equal(kx_name_clean_stem("\xc3\xa9"
                                        "t\xc3\xa9",
                                        c, sizeof c, b, sizeof b, &e),
                     0);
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

/* The tracker NPZ (PROTOCOL.md section 6): S_tracker.npz, S/b_00_tracker.npz; a stem
 * ending in _tracker.npz loses only its .npz, as Kimodo's rule does. */
static void test_tracker_naming(void **state) {
  (void)state;
  const kx_format_desc *t = kx_format_find("tracker");
  assert_non_null(t);
  char out[KX_PATH_MAX], clean[KX_STEM_MAX], base[KX_STEM_MAX];
  kx_error err;
  assert_int_equal(kx_name_output("runs/walk", "walk", 1, 0, t, out, sizeof out, &err), 0);
  assert_string_equal(out, "runs/walk_tracker.npz");
  assert_int_equal(kx_name_output("runs/walk", "walk", 12, 10, t, out, sizeof out, &err), 0);
  assert_string_equal(out, "runs/walk/walk_10_tracker.npz");
  assert_int_equal(
      kx_name_clean_stem("runs/walk_tracker.npz", clean, sizeof clean, base, sizeof base, &err), 0);
  assert_string_equal(clean, "runs/walk_tracker");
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
  kx_test_root *r = *state;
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
        char *got = kx_test_get_file(r->path, paths[i]);
        if (!got)
          fail_msg("case %d: %s was not written", idx, paths[i]);
        assert_string_equal(got, paths[i]);
        free(got);
      }
      /* the next case starts from an empty root */
      char *snap = kx_test_snapshot(r->path, 0);
      assert_null(strstr(snap, KX_TMP_PREFIX));
      free(snap);
      kx_test_empty_dir(r->path);
      n_ok++;
    }
    idx++;
  }
  assert_true(n_ok >= 20);
  assert_true(n_bad >= 20);
  free(paths);
  cJSON_Delete(cases);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_hostile_stems),
      cmocka_unit_test(test_stem_messages),
      cmocka_unit_test(test_clean_stem_ok),
      cmocka_unit_test(test_output_names),
      cmocka_unit_test(test_format_table_naming),
      cmocka_unit_test(test_tracker_naming),
      cmocka_unit_test(test_check_unique),
      cmocka_unit_test_setup_teardown(test_naming_cases, kx_test_root_setup, kx_test_root_teardown),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
