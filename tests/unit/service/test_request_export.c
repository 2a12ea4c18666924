/* kx_request_export (request -> job -> local store) end to end on a temporary output root: the paths it reports and writes
 * for one and several samples, and that every refusal (existing target, unsupported or
 * unknown format, a bad value in a later sample) leaves the root exactly as it was. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>
#include <dirent.h>
#include <fcntl.h>
#include <ftw.h>
#include <math.h>
#include <sys/stat.h>
#include <unistd.h>

#include "job/job.h"
#include "kxp.h"
#include "request.h"
#include "store/confine.h"
#include "store/naming.h"
#include "store/stage.h"
#include "store/store.h"

#define T_FRAMES 4

typedef struct fixture {
  char dir[64];
  kx_store *store;
  int root_fd; /* the store's */
} fixture;

static int setup(void **state) {
  fixture *fx = calloc(1, sizeof *fx);
  assert_non_null(fx);
  snprintf(fx->dir, sizeof fx->dir, "/tmp/kx-test-job-XXXXXX");
  assert_non_null(mkdtemp(fx->dir));
  kx_error err;
  assert_int_equal(kx_store_local_open(fx->dir, 0, &fx->store, &err), 0);
  fx->root_fd = kx_store_local_root_fd(fx->store);
  *state = fx;
  return 0;
}

static int rm_one(const char *path, const struct stat *st, int type, struct FTW *ftw) {
  (void)st, (void)type, (void)ftw;
  return remove(path);
}

static int teardown(void **state) {
  fixture *fx = *state;
  kx_store_close(fx->store);
  nftw(fx->dir, rm_one, 16, FTW_DEPTH | FTW_PHYS);
  free(fx);
  return 0;
}

/* ---- helpers ----------------------------------------------------------- */

/* Every entry below the root (hidden ones too) with its type, size and first bytes, one
 * line each, sorted: two equal snapshots mean nothing was created, removed or changed. */
typedef struct snap {
  char *text;
  size_t len;
} snap;

static int cmp_str(const void *a, const void *b) {
  return strcmp(*(char *const *)a, *(char *const *)b);
}

static void walk(const char *base, const char *rel, char ***lines, int *n) {
  char path[4096];
  assert_true(snprintf(path, sizeof path, "%s%s%s", base, *rel ? "/" : "", rel) < (int)sizeof path);
  DIR *d = opendir(path);
  assert_non_null(d);
  struct dirent *e;
  while ((e = readdir(d)) != NULL) {
    if (strcmp(e->d_name, ".") == 0 || strcmp(e->d_name, "..") == 0)
      continue;
    char sub[4096], full[4096];
    assert_true(snprintf(sub, sizeof sub, "%s%s%s", rel, *rel ? "/" : "", e->d_name) <
                (int)sizeof sub);
    assert_true(snprintf(full, sizeof full, "%s/%s", base, sub) < (int)sizeof full);
    struct stat st;
    assert_int_equal(lstat(full, &st), 0);
    char head[17] = {0};
    if (S_ISREG(st.st_mode)) {
      FILE *f = fopen(full, "rb");
      assert_non_null(f);
      size_t got = fread(head, 1, 16, f);
      fclose(f);
      for (size_t i = 0; i < got; i++)
        if (head[i] < 32 || head[i] > 126)
          head[i] = '.';
    }
    char *line = NULL;
    assert_true(asprintf(&line, "%s %c %lld %s", sub, S_ISDIR(st.st_mode) ? 'd' : 'f',
                         (long long)st.st_size, head) > 0);
    *lines = realloc(*lines, (size_t)(*n + 1) * sizeof **lines);
    (*lines)[(*n)++] = line;
    if (S_ISDIR(st.st_mode))
      walk(base, sub, lines, n);
  }
  closedir(d);
}

static char *snapshot(const fixture *fx) {
  char **lines = NULL;
  int n = 0;
  walk(fx->dir, "", &lines, &n);
  if (n > 0)
    qsort(lines, (size_t)n, sizeof *lines, cmp_str);
  size_t cap = 1;
  for (int i = 0; i < n; i++) cap += strlen(lines[i]) + 1;
  char *out = calloc(1, cap);
  for (int i = 0; i < n; i++) {
    strcat(out, lines[i]);
    strcat(out, "\n");
    free(lines[i]);
  }
  free(lines);
  return out;
}

static int exists_in(const fixture *fx, const char *rel) {
  struct stat st;
  return fstatat(fx->root_fd, rel, &st, AT_SYMLINK_NOFOLLOW) == 0 && S_ISREG(st.st_mode) &&
         st.st_size > 0;
}

/* A request for B samples of T_FRAMES identity rotations on `skel` (B == 0: unbatched
 * shape), parsed by the protocol's own parser. `extra` is spliced into the JSON object
 * (e.g. ",\"formats\":[\"npz\"]"). */
typedef struct built {
  kx_request req;
  uint8_t *payload;
} built;

static void build(built *b, const char *skel, int J, int B, const char *output, const char *extra) {
  int nb = B == 0 ? 1 : B;
  size_t n = (size_t)nb * T_FRAMES * (size_t)J * 9;
  float *rot = calloc(n, sizeof *rot);
  assert_non_null(rot);
  for (size_t m = 0; m < n / 9; m++) rot[m * 9 + 0] = rot[m * 9 + 4] = rot[m * 9 + 8] = 1.0f;
  char shape[64];
  if (B == 0)
    snprintf(shape, sizeof shape, "[%d,%d,3,3]", T_FRAMES, J);
  else
    snprintf(shape, sizeof shape, "[%d,%d,%d,3,3]", B, T_FRAMES, J);
  char json[2048];
  snprintf(json, sizeof json,
           "{\"op\":\"export\",\"id\":\"t\",\"skeleton\":\"%s\",\"output\":\"%s\"%s,"
           "\"arrays\":{\"global_rot_mats\":{\"dtype\":\"<f4\",\"shape\":%s,\"offset\":0}}}",
           skel, output, extra ? extra : "", shape);
  kx_error err;
  kx_error_clear(&err);
  memset(&b->req, 0, sizeof b->req);
  int rc = kx_request_parse(json, strlen(json), n * sizeof *rot, &b->req, &err);
  if (rc != 0)
    fail_msg("kx_request_parse: %s: %s (%s)", kx_code_name(err.code), err.message, json);
  b->payload = (uint8_t *)rot;
}

static void unbuild(built *b) { free(b->payload); }

static int run(const fixture *fx, const built *b, kx_job_result *res, kx_error *err) {
  kx_error_clear(err);
  return kx_request_export(fx->store, &b->req, b->payload, NULL, res, err);
}

static void assert_paths(const kx_job_result *res, const char *const *want, int n) {
  assert_int_equal(res->n_paths, n);
  for (int i = 0; i < n; i++) assert_string_equal(res->paths[i], want[i]);
}

static void write_file(const fixture *fx, const char *rel, const char *text) {
  int fd = openat(fx->root_fd, rel, O_WRONLY | O_CREAT | O_TRUNC, 0644);
  assert_true(fd >= 0);
  assert_int_equal(write(fd, text, strlen(text)), (ssize_t)strlen(text));
  close(fd);
}

/* ---- tests ------------------------------------------------------------- */

/* One G1 sample with default formats: the Kimodo NPZ and the MuJoCo CSV, no folder. */
static void test_one_sample_g1_defaults(void **state) {
  fixture *fx = *state;
  built b;
  build(&b, "g1skel34", 34, 0, "walk", NULL);
  kx_job_result res;
  kx_error err;
  int rc = run(fx, &b, &res, &err);
  if (rc != 0)
    fail_msg("%s: %s", kx_code_name(err.code), err.message);
  const char *want[] = {"walk.npz", "walk.csv"};
  assert_paths(&res, want, 2);
  assert_int_equal(res.samples, 1);
  assert_int_equal(res.frames, T_FRAMES);
  assert_true(exists_in(fx, "walk.npz"));
  assert_true(exists_in(fx, "walk.csv"));
  char *s = snapshot(fx);
  /* nothing else: no folder, no temporaries */
  assert_int_equal(strncmp(s, "walk.csv f ", 11), 0);
  assert_non_null(strstr(s, "\nwalk.npz f "));
  assert_null(strstr(s, KX_TMP_PREFIX));
  assert_int_equal(strchr(strchr(s, '\n') + 1, '\n')[1], '\0'); /* two lines */
  free(s);
  kx_job_result_free(&res);
  unbuild(&b);
}

/* Two samples: a folder named after the stem (a trailing .npz stripped), sample 0's formats before sample 1's,
 * formats in table order whatever order the request lists them in. */
static void test_two_samples_folder(void **state) {
  fixture *fx = *state;
  built b;
  build(&b, "g1skel34", 34, 2, "runs/walk.npz", ",\"formats\":[\"csv\",\"npz\"]");
  kx_job_result res;
  kx_error err;
  int rc = run(fx, &b, &res, &err);
  if (rc != 0)
    fail_msg("%s: %s", kx_code_name(err.code), err.message);
  const char *want[] = {"runs/walk/walk_00.npz", "runs/walk/walk_00.csv", "runs/walk/walk_01.npz",
                        "runs/walk/walk_01.csv"};
  assert_paths(&res, want, 4);
  assert_int_equal(res.samples, 2);
  for (int i = 0; i < 4; i++) assert_true(exists_in(fx, want[i]));
  kx_job_result_free(&res);
  unbuild(&b);

  build(&b, "somaskel77", 77, 2, "soma", NULL);
  rc = run(fx, &b, &res, &err);
  if (rc != 0)
    fail_msg("%s: %s", kx_code_name(err.code), err.message);
  const char *want2[] = {"soma/soma_00.npz", "soma/soma_01.npz"};
  assert_paths(&res, want2, 2);
  assert_true(exists_in(fx, want2[0]));
  assert_true(exists_in(fx, want2[1]));
  kx_job_result_free(&res);
  unbuild(&b);
}

/* An existing target without overwrite: `exists`, the old file untouched and no sibling
 * of the request written; with overwrite the file is replaced. */
static void test_exists_and_overwrite(void **state) {
  fixture *fx = *state;
  write_file(fx, "walk.csv", "old contents\n");
  char *before = snapshot(fx);
  built b;
  build(&b, "g1skel34", 34, 0, "walk", NULL);
  kx_job_result res;
  kx_error err;
  assert_int_equal(run(fx, &b, &res, &err), -1);
  assert_int_equal(err.code, KX_E_EXISTS);
  assert_non_null(strstr(err.message, "walk.csv"));
  assert_int_equal(res.n_paths, 0);
  char *after = snapshot(fx);
  assert_string_equal(before, after); /* walk.npz was not written either */
  free(after);
  unbuild(&b);

  build(&b, "g1skel34", 34, 0, "walk", ",\"overwrite\":true");
  int rc = run(fx, &b, &res, &err);
  if (rc != 0)
    fail_msg("%s: %s", kx_code_name(err.code), err.message);
  after = snapshot(fx);
  assert_string_not_equal(before, after);
  assert_null(strstr(after, "old contents"));
  assert_non_null(strstr(after, "walk.npz f "));
  assert_null(strstr(after, KX_TMP_PREFIX));
  free(after);
  free(before);
  kx_job_result_free(&res);
  unbuild(&b);
}

/* `exists` names every existing target, the first three and then a count, and says
 * overwrite. */
static void test_exists_lists_targets(void **state) {
  fixture *fx = *state;
  assert_int_equal(mkdirat(fx->root_fd, "batch", 0755), 0);
  const char *old[] = {"batch/batch_00.npz", "batch/batch_00.csv", "batch/batch_01.npz",
                       "batch/batch_02.csv", "batch/batch_03.npz"};
  built b;
  kx_job_result res;
  kx_error err;
  write_file(fx, old[0], "x");
  build(&b, "g1skel34", 34, 4, "batch", NULL);
  assert_int_equal(run(fx, &b, &res, &err), -1);
  assert_string_equal(err.message, "output: 'batch/batch_00.npz' already exists; send "
                                   "overwrite: true to replace it");
  for (int i = 1; i < 5; i++) write_file(fx, old[i], "x");
  assert_int_equal(run(fx, &b, &res, &err), -1);
  assert_int_equal(err.code, KX_E_EXISTS);
  assert_string_equal(err.message, "output: 5 targets already exist ('batch/batch_00.npz', "
                                   "'batch/batch_00.csv', 'batch/batch_01.npz' and 2 more); send "
                                   "overwrite: true to replace them");
  unbuild(&b);
}

static void expect_refused(fixture *fx, built *b, kx_code code, const char *msg1,
                           const char *msg2) {
  char *before = snapshot(fx);
  kx_job_result res;
  kx_error err;
  assert_int_equal(run(fx, b, &res, &err), -1);
  if (err.code != code)
    fail_msg("expected %s, got %s: %s", kx_code_name(code), kx_code_name(err.code), err.message);
  if (msg1 != NULL && strstr(err.message, msg1) == NULL)
    fail_msg("message '%s' lacks '%s'", err.message, msg1);
  if (msg2 != NULL && strstr(err.message, msg2) == NULL)
    fail_msg("message '%s' lacks '%s'", err.message, msg2);
  assert_int_equal(res.n_paths, 0);
  assert_null(res.paths);
  char *after = snapshot(fx);
  assert_string_equal(before, after);
  free(before);
  free(after);
}

/* BVH exists for SOMA only, CSV for G1 only; unknown names are refused too. */
static void test_unsupported_formats(void **state) {
  fixture *fx = *state;
  write_file(fx, "marker", "x"); /* a non-empty root, so a snapshot has something in it */
  built b;
  build(&b, "g1skel34", 34, 2, "runs/g1", ",\"formats\":[\"npz\",\"bvh\"]");
  expect_refused(fx, &b, KX_E_UNSUPPORTED_FORMAT, "'bvh'", "g1skel34");
  unbuild(&b);
  build(&b, "g1skel34", 34, 0, "g1", ",\"formats\":[\"foo\"]");
  expect_refused(fx, &b, KX_E_UNSUPPORTED_FORMAT, "'foo'", NULL);
  unbuild(&b);
  build(&b, "somaskel77", 77, 0, "soma", ",\"formats\":[\"npz\",\"csv\"]");
  expect_refused(fx, &b, KX_E_UNSUPPORTED_FORMAT, "'csv'", "somaskel77");
  unbuild(&b);
  build(&b, "somaskel77", 77, 0, "soma", ",\"formats\":[\"amass\"]");
  expect_refused(fx, &b, KX_E_UNSUPPORTED_FORMAT, "'amass'", "somaskel77");
  unbuild(&b);
}

/* Sample 0 is fine and gets written to temporaries in new folders; sample 1 has a NaN:
 * bad_values, and the temporaries and the folders are gone again. */
static void test_nan_in_second_sample(void **state) {
  fixture *fx = *state;
  write_file(fx, "marker", "x");
  built b;
  build(&b, "somaskel77", 77, 2, "deep/new/walk", NULL);
  float *rot = (float *)b.payload;
  size_t per_sample = (size_t)T_FRAMES * 77 * 9;
  rot[per_sample + 2 * 77 * 9 + 5 * 9 + 4] = NAN; /* sample 1, frame 2, joint 5 */
  expect_refused(fx, &b, KX_E_BAD_VALUES, NULL, NULL);
  struct stat st;
  assert_int_equal(fstatat(fx->root_fd, "deep", &st, 0), -1);
  unbuild(&b);
}

/* Bad stems are refused before anything is looked at on disk. */
static void test_bad_stem(void **state) {
  fixture *fx = *state;
  built b;
  build(&b, "g1skel34", 34, 0, "../escape", NULL);
  expect_refused(fx, &b, KX_E_BAD_PATH, "output", NULL);
  unbuild(&b);
}

/* The format resolution on its own: defaults per skeleton, in table order. */
static void test_default_formats(void **state) {
  (void)state;
  kx_request req;
  memset(&req, 0, sizeof req);
  req.op = KX_OP_EXPORT;
  const kx_format_desc *f[KX_MAX_FORMATS];
  int n = 0;
  kx_error err;
  req.skeleton = KX_SKEL_G1SKEL34;
  assert_int_equal(kx_request_formats(&req, f, &n, &err), 0);
  assert_int_equal(n, 2);
  assert_string_equal(f[0]->name, "npz");
  assert_string_equal(f[1]->name, "csv");
  req.skeleton = KX_SKEL_SOMA30;
  assert_int_equal(kx_request_formats(&req, f, &n, &err), 0);
  assert_int_equal(n, 1); /* bvh only when asked */
  assert_string_equal(f[0]->name, "npz");
}

/* Requested formats come back in table order; unknown and unsupported names are refused. */
static void test_requested_formats(void **state) {
  (void)state;
  kx_request req;
  memset(&req, 0, sizeof req);
  req.op = KX_OP_EXPORT;
  req.formats_given = 1;
  const kx_format_desc *f[KX_MAX_FORMATS];
  int n = 0;
  kx_error err;
  req.skeleton = KX_SKEL_SMPLX22;
  req.n_formats = 2;
  strcpy(req.formats[0], "amass");
  strcpy(req.formats[1], "npz");
  assert_int_equal(kx_request_formats(&req, f, &n, &err), 0);
  assert_int_equal(n, 2);
  assert_string_equal(f[0]->name, "npz");
  assert_string_equal(f[1]->name, "amass");
  req.n_formats = 1; /* only what was asked: no npz */
  assert_int_equal(kx_request_formats(&req, f, &n, &err), 0);
  assert_int_equal(n, 1);
  assert_string_equal(f[0]->name, "amass");

  req.skeleton = KX_SKEL_SOMA30;
  req.n_formats = 3;
  strcpy(req.formats[0], "bvh");
  strcpy(req.formats[1], "npz");
  strcpy(req.formats[2], "nope");
  kx_error_clear(&err);
  assert_int_equal(kx_request_formats(&req, f, &n, &err), -1);
  assert_int_equal(err.code, KX_E_UNSUPPORTED_FORMAT);
  assert_non_null(strstr(err.message, "'nope' is not a known format"));
  strcpy(req.formats[2], "csv");
  kx_error_clear(&err);
  assert_int_equal(kx_request_formats(&req, f, &n, &err), -1);
  assert_int_equal(err.code, KX_E_UNSUPPORTED_FORMAT);
  assert_non_null(strstr(err.message, "'csv' is not supported for somaskel30"));
  req.n_formats = 2;
  assert_int_equal(kx_request_formats(&req, f, &n, &err), 0);
  assert_int_equal(n, 2);
  assert_string_equal(f[0]->name, "npz");
  assert_string_equal(f[1]->name, "bvh");
}

/* A sample count whose file count does not fit an int is bad_shape, before any path is
 * named or anything touched on disk (the payload is never read). */
static void test_too_many_samples(void **state) {
  fixture *fx = *state;
  write_file(fx, "marker", "x");
  built b;
  build(&b, "g1skel34", 34, 2, "huge", NULL); /* npz + csv */
  b.req.B = 0x7fffffffu;
  expect_refused(fx, &b, KX_E_BAD_SHAPE, "B=2147483647", "too many files");
  b.req.B = 0x40000000u; /* x2 formats = 2^31, one past INT_MAX */
  expect_refused(fx, &b, KX_E_BAD_SHAPE, "B=1073741824", NULL);
  unbuild(&b);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_default_formats),
      cmocka_unit_test_setup_teardown(test_one_sample_g1_defaults, setup, teardown),
      cmocka_unit_test_setup_teardown(test_two_samples_folder, setup, teardown),
      cmocka_unit_test_setup_teardown(test_exists_and_overwrite, setup, teardown),
      cmocka_unit_test_setup_teardown(test_exists_lists_targets, setup, teardown),
      cmocka_unit_test_setup_teardown(test_unsupported_formats, setup, teardown),
      cmocka_unit_test_setup_teardown(test_nan_in_second_sample, setup, teardown),
      cmocka_unit_test_setup_teardown(test_bad_stem, setup, teardown),
      cmocka_unit_test(test_requested_formats),
      cmocka_unit_test_setup_teardown(test_too_many_samples, setup, teardown),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
