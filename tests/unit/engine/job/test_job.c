/* job.c: kx_job_run into the local store on a temporary output root, each sample built by
 * kx_motion_build from array views: the paths it reports and writes for one and several
 * samples, and that every refusal (existing target, unsupported or unknown format, a bad
 * value in a later sample, a bad stem, too many files) leaves the root exactly as it was. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <sys/stat.h>
#include <unistd.h>

#include "fsutil.h"
#include "job/job.h"
#include "store/path.h"
#include "store/store.h"

#define T_FRAMES 4

typedef struct fixture {
  kx_test_root *root;
  kx_store *store;
  int root_fd; /* the store's */
} fixture;

static int setup(void **state) {
  fixture *fx = calloc(1, sizeof *fx);
  assert_non_null(fx);
  void *r;
  kx_test_root_setup(&r);
  fx->root = r;
  kx_error err;
  assert_int_equal(kx_store_local_open(fx->root->path, 0, &fx->store, &err), 0);
  fx->root_fd = kx_store_local_root_fd(fx->store);
  *state = fx;
  return 0;
}

static int teardown(void **state) {
  fixture *fx = *state;
  kx_store_close(fx->store);
  void *r = fx->root;
  kx_test_root_teardown(&r);
  free(fx);
  return 0;
}

/* ---- helpers ----------------------------------------------------------- */

/* Every entry below the root with its first bytes (fsutil.h): two equal snapshots mean
 * nothing was created, removed or changed. */
static char *snapshot(const fixture *fx) { return kx_test_snapshot(fx->root->path, 1); }

static int exists_in(const fixture *fx, const char *rel) {
  struct stat st;
  return fstatat(fx->root_fd, rel, &st, AT_SYMLINK_NOFOLLOW) == 0 && S_ISREG(st.st_mode) &&
         st.st_size > 0;
}

/* B samples of T_FRAMES identity global rotations on `skel`, sample after sample in one
 * buffer, and the job that exports them (each sample built from a view into it). */
typedef struct built {
  kx_skel_id skel;
  int J, B;
  float *rot;
  const char *formats[KX_MAX_FORMATS];
  const kx_format_desc *rows[KX_MAX_FORMATS];
  int resolved; /* kx_formats_resolve's result: a job runs only after it */
  kx_error resolve_err;
  kx_job job;
} built;

static int build_sample(void *ctx, int s, kx_motion *out, kx_error *err) {
  const built *b = ctx;
  const uint64_t shape[4] = {T_FRAMES, (uint64_t)b->J, 3, 3};
  const kx_array_view view = {.name = "global_rot_mats",
                              .dtype = KX_DT_F4,
                              .ndim = 4,
                              .shape = shape,
                              .data = b->rot + (size_t)s * T_FRAMES * (size_t)b->J * 9};
  kx_motion_input in = {
      .skeleton = b->skel, .T = T_FRAMES, .fps = 30, .sample = s, .n_arrays = 1, .arrays = &view};
  return kx_motion_build(&in, out, err);
}

/* formats: a comma-separated list, or NULL for the skeleton's defaults. */
static void build(built *b, kx_skel_id skel, int B, const char *output, const char *formats) {
  memset(b, 0, sizeof *b);
  b->skel = skel;
  b->J = kx_skel_joints(skel);
  b->B = B;
  size_t n = (size_t)B * T_FRAMES * (size_t)b->J * 9;
  b->rot = calloc(n, sizeof *b->rot);
  assert_non_null(b->rot);
  for (size_t m = 0; m < n / 9; m++) b->rot[m * 9 + 0] = b->rot[m * 9 + 4] = b->rot[m * 9 + 8] = 1;
  b->job = (kx_job){.skeleton = skel, .output = output, .samples = B, .sample = build_sample};
  b->job.ctx = b;
  int k = 0;
  if (formats != NULL) {
    static char names[KX_MAX_FORMATS][16];
    for (const char *p = formats; *p && k < KX_MAX_FORMATS; k++) {
      size_t len = strcspn(p, ",");
      assert_true(len < sizeof names[k]);
      memcpy(names[k], p, len);
      names[k][len] = '\0';
      b->formats[k] = names[k];
      p += len + (p[len] == ',');
    }
  }
  /* the formats as the front ends hand them to a job: resolved to their table rows */
  b->resolved = kx_formats_resolve(skel, formats != NULL, b->formats, k, b->rows, &b->job.n_formats,
                                   &b->resolve_err);
  b->job.formats = b->rows;
}

static void unbuild(built *b) { free(b->rot); }

static int run(const fixture *fx, const built *b, kx_job_result *res, kx_error *err) {
  kx_error_clear(err);
  memset(res, 0, sizeof *res);
  if (b->resolved != 0) {
    *err = b->resolve_err;
    return -1;
  }
  return kx_job_run(fx->store, &b->job, res, err);
}

static void run_ok(const fixture *fx, const built *b, kx_job_result *res) {
  kx_error err;
  if (run(fx, b, res, &err) != 0)
    fail_msg("%s: %s", kx_code_name(err.code), err.message);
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
  build(&b, KX_SKEL_G1SKEL34, 1, "walk", NULL);
  kx_job_result res;
  run_ok(fx, &b, &res);
  const char *want[] = {"walk.npz", "walk.csv"};
  assert_paths(&res, want, 2);
  assert_int_equal(res.samples, 1);
  assert_int_equal(res.frames, T_FRAMES);
  assert_true(res.bytes > 0);
  assert_true(exists_in(fx, "walk.npz"));
  assert_true(exists_in(fx, "walk.csv"));
  char *s = snapshot(fx);
  /* nothing else: no folder, no temporaries */
  assert_int_equal(strncmp(s, "f walk.csv ", 11), 0);
  assert_non_null(strstr(s, "\nf walk.npz "));
  assert_null(strstr(s, KX_TMP_PREFIX));
  assert_int_equal(strchr(strchr(s, '\n') + 1, '\n')[1], '\0'); /* two lines */
  free(s);
  kx_job_result_free(&res);
  unbuild(&b);
}

/* Two samples: a folder named after the stem (a trailing .npz stripped), sample 0's formats
 * before sample 1's, formats in table order whatever order the job lists them in. */
static void test_two_samples_folder(void **state) {
  fixture *fx = *state;
  built b;
  build(&b, KX_SKEL_G1SKEL34, 2, "runs/walk.npz", "csv,npz");
  kx_job_result res;
  run_ok(fx, &b, &res);
  const char *want[] = {"runs/walk/walk_00.npz", "runs/walk/walk_00.csv", "runs/walk/walk_01.npz",
                        "runs/walk/walk_01.csv"};
  assert_paths(&res, want, 4);
  assert_int_equal(res.samples, 2);
  for (int i = 0; i < 4; i++) assert_true(exists_in(fx, want[i]));
  kx_job_result_free(&res);
  unbuild(&b);

  build(&b, KX_SKEL_SOMA77, 2, "soma", NULL);
  run_ok(fx, &b, &res);
  const char *want2[] = {"soma/soma_00.npz", "soma/soma_01.npz"};
  assert_paths(&res, want2, 2);
  assert_true(exists_in(fx, want2[0]));
  assert_true(exists_in(fx, want2[1]));
  kx_job_result_free(&res);
  unbuild(&b);
}

/* An existing target without overwrite: `exists`, the old file untouched and no sibling
 * of the job written; with overwrite the file is replaced. */
static void test_exists_and_overwrite(void **state) {
  fixture *fx = *state;
  write_file(fx, "walk.csv", "old contents\n");
  char *before = snapshot(fx);
  built b;
  build(&b, KX_SKEL_G1SKEL34, 1, "walk", NULL);
  kx_job_result res;
  kx_error err;
  assert_int_equal(run(fx, &b, &res, &err), -1);
  assert_int_equal(err.code, KX_E_EXISTS);
  assert_non_null(strstr(err.message, "walk.csv"));
  assert_int_equal(res.n_paths, 0);
  char *after = snapshot(fx);
  assert_string_equal(before, after); /* walk.npz was not written either */
  free(after);

  b.job.overwrite = 1;
  run_ok(fx, &b, &res);
  after = snapshot(fx);
  assert_string_not_equal(before, after);
  assert_null(strstr(after, "old contents"));
  assert_non_null(strstr(after, "f walk.npz "));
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
  build(&b, KX_SKEL_G1SKEL34, 4, "batch", NULL);
  assert_int_equal(run(fx, &b, &res, &err), -1);
  assert_string_equal(err.message, "output: 'batch/batch_00.npz' already exists");
  assert_int_equal(res.n_existing, 1); /* the way out is the front end's to word */
  for (int i = 1; i < 5; i++) write_file(fx, old[i], "x");
  assert_int_equal(run(fx, &b, &res, &err), -1);
  assert_int_equal(err.code, KX_E_EXISTS);
  assert_string_equal(err.message, "output: 5 targets already exist ('batch/batch_00.npz', "
                                   "'batch/batch_00.csv', 'batch/batch_01.npz' and 2 more)");
  assert_int_equal(res.n_existing, 5);
  unbuild(&b);
}

/* The job fails with `code` and a message holding msg1 and msg2 (when not NULL), returns
 * no paths, and the root is as it was. */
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

/* BVH exists for SOMA only, CSV for G1 only; unknown names are refused too: by the format
 * table, before a job is run (the daemon does it at the header). */
static void test_unsupported_formats(void **state) {
  fixture *fx = *state;
  write_file(fx, "marker", "x"); /* a non-empty root, so a snapshot has something in it */
  built b;
  build(&b, KX_SKEL_G1SKEL34, 2, "runs/g1", "npz,bvh");
  expect_refused(fx, &b, KX_E_UNSUPPORTED_FORMAT, "'bvh'", "g1skel34");
  unbuild(&b);
  build(&b, KX_SKEL_G1SKEL34, 1, "g1", "foo");
  expect_refused(fx, &b, KX_E_UNSUPPORTED_FORMAT, "'foo'", NULL);
  unbuild(&b);
  build(&b, KX_SKEL_SOMA77, 1, "soma", "npz,csv");
  expect_refused(fx, &b, KX_E_UNSUPPORTED_FORMAT, "'csv'", "somaskel77");
  unbuild(&b);
  build(&b, KX_SKEL_SOMA77, 1, "soma", "amass");
  expect_refused(fx, &b, KX_E_UNSUPPORTED_FORMAT, "'amass'", "somaskel77");
  unbuild(&b);
}

/* Sample 0 is fine and gets written to temporaries in new folders; sample 1 has a NaN:
 * bad_values, and the temporaries and the folders are gone again. */
static void test_nan_in_second_sample(void **state) {
  fixture *fx = *state;
  write_file(fx, "marker", "x");
  built b;
  build(&b, KX_SKEL_SOMA77, 2, "deep/new/walk", NULL);
  size_t per_sample = (size_t)T_FRAMES * 77 * 9;
  b.rot[per_sample + 2 * 77 * 9 + 5 * 9 + 4] = NAN; /* sample 1, frame 2, joint 5 */
  expect_refused(fx, &b, KX_E_BAD_VALUES, "sample 1, frame 2, joint 5", NULL);
  struct stat st;
  assert_int_equal(fstatat(fx->root_fd, "deep", &st, 0), -1);
  unbuild(&b);
}

/* Bad stems are refused before anything is looked at on disk. */
static void test_bad_stem(void **state) {
  fixture *fx = *state;
  built b;
  build(&b, KX_SKEL_G1SKEL34, 1, "../escape", NULL);
  expect_refused(fx, &b, KX_E_BAD_PATH, "output", NULL);
  unbuild(&b);
}

/* A sample count whose file count does not fit an int is bad_shape, before any path is
 * named, any sample built or anything touched on disk. */
static void test_too_many_samples(void **state) {
  fixture *fx = *state;
  write_file(fx, "marker", "x");
  built b;
  build(&b, KX_SKEL_G1SKEL34, 2, "huge", NULL); /* npz + csv */
  b.job.samples = INT_MAX;
  expect_refused(fx, &b, KX_E_BAD_SHAPE, "B=2147483647", "too many files");
  b.job.samples = 0x40000000; /* x2 formats = 2^31, one past INT_MAX */
  expect_refused(fx, &b, KX_E_BAD_SHAPE, "B=1073741824", NULL);
  unbuild(&b);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test_setup_teardown(test_one_sample_g1_defaults, setup, teardown),
      cmocka_unit_test_setup_teardown(test_two_samples_folder, setup, teardown),
      cmocka_unit_test_setup_teardown(test_exists_and_overwrite, setup, teardown),
      cmocka_unit_test_setup_teardown(test_exists_lists_targets, setup, teardown),
      cmocka_unit_test_setup_teardown(test_unsupported_formats, setup, teardown),
      cmocka_unit_test_setup_teardown(test_nan_in_second_sample, setup, teardown),
      cmocka_unit_test_setup_teardown(test_bad_stem, setup, teardown),
      cmocka_unit_test_setup_teardown(test_too_many_samples, setup, teardown),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
