/* request_export.c: kx_request_export (request -> job -> local store) end to end on a
 * temporary output root: the paths it reports and writes for one and several samples, and
 * that every refusal (existing target, unsupported or unknown format, a bad value in a later
 * sample) leaves the root exactly as it was; kx_request_motion's views
 * of one sample of a batched payload, and its guards. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>
#include <fcntl.h>
#include <math.h>
#include <sys/stat.h>
#include <unistd.h>

#include "job/job.h"
#include "motion/rotation.h"
#include "kxp.h"
#include "request.h"
#include "store/confine.h"
#include "store/path.h"
#include "store/stage.h"
#include "store/store.h"
#include "fsutil.h"
#include "randrot.h"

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

static int teardown(void **state) {
  fixture *fx = *state;
  kx_store_close(fx->store);
  kx_test_rm_rf(fx->dir);
  free(fx);
  return 0;
}

/* ---- helpers ----------------------------------------------------------- */

/* Every entry below the root with its first bytes (fsutil.h): two equal snapshots mean
 * nothing was created, removed or changed. */
static char *snapshot(const fixture *fx) { return kx_test_snapshot(fx->dir, 1); }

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

/* The header of a request of B samples (0: unbatched) of identity rotations. */
static void header_for(char *json, size_t cap, const char *skel, int J, int B, const char *output,
                       const char *extra) {
  char shape[64];
  if (B == 0)
    snprintf(shape, sizeof shape, "[%d,%d,3,3]", T_FRAMES, J);
  else
    snprintf(shape, sizeof shape, "[%d,%d,%d,3,3]", B, T_FRAMES, J);
  snprintf(json, cap,
           "{\"op\":\"export\",\"id\":\"t\",\"skeleton\":\"%s\",\"output\":\"%s\"%s,"
           "\"arrays\":{\"global_rot_mats\":{\"dtype\":\"<f4\",\"shape\":%s,\"offset\":0}}}",
           skel, output, extra ? extra : "", shape);
}

static size_t payload_bytes(int J, int B) {
  return (size_t)(B == 0 ? 1 : B) * T_FRAMES * (size_t)J * 9 * sizeof(float);
}

static void build(built *b, const char *skel, int J, int B, const char *output, const char *extra) {
  size_t n = payload_bytes(J, B) / sizeof(float);
  float *rot = calloc(n, sizeof *rot);
  assert_non_null(rot);
  for (size_t m = 0; m < n / 9; m++) rot[m * 9 + 0] = rot[m * 9 + 4] = rot[m * 9 + 8] = 1.0f;
  char json[2048];
  header_for(json, sizeof json, skel, J, B, output, extra);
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
  assert_int_equal(strncmp(s, "f walk.csv ", 11), 0);
  assert_non_null(strstr(s, "\nf walk.npz "));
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
  build(&b, "g1skel34", 34, 4, "batch", NULL);
  assert_int_equal(run(fx, &b, &res, &err), -1);
  assert_string_equal(err.message, "output: 'batch/batch_00.npz' already exists; send "
                                   "overwrite: true to replace it");
  assert_int_equal(res.n_existing, 1);
  for (int i = 1; i < 5; i++) write_file(fx, old[i], "x");
  assert_int_equal(run(fx, &b, &res, &err), -1);
  assert_int_equal(err.code, KX_E_EXISTS);
  assert_string_equal(err.message, "output: 5 targets already exist ('batch/batch_00.npz', "
                                   "'batch/batch_00.csv', 'batch/batch_01.npz' and 2 more); send "
                                   "overwrite: true to replace them");
  assert_int_equal(res.n_existing, 5);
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

/* The header's formats are judged by the parser, before any payload or store: refused
 * with the format and the skeleton named. */
static void expect_header_refused(const char *skel, int J, int B, const char *extra,
                                  const char *msg1, const char *msg2) {
  char json[2048];
  header_for(json, sizeof json, skel, J, B, "out", extra);
  kx_request req;
  kx_error err;
  kx_error_clear(&err);
  assert_int_equal(kx_request_parse(json, strlen(json), payload_bytes(J, B), &req, &err), -1);
  if (err.code != KX_E_UNSUPPORTED_FORMAT)
    fail_msg("expected unsupported_format, got %s: %s", kx_code_name(err.code), err.message);
  if (strstr(err.message, msg1) == NULL || (msg2 != NULL && strstr(err.message, msg2) == NULL))
    fail_msg("message '%s' lacks '%s' or '%s'", err.message, msg1, msg2 ? msg2 : "");
}

/* BVH exists for SOMA only, CSV for G1 only; unknown names are refused too. */
static void test_unsupported_formats(void **state) {
  (void)state;
  expect_header_refused("g1skel34", 34, 2, ",\"formats\":[\"npz\",\"bvh\"]", "'bvh'", "g1skel34");
  expect_header_refused("g1skel34", 34, 0, ",\"formats\":[\"foo\"]", "'foo'", NULL);
  expect_header_refused("somaskel77", 77, 0, ",\"formats\":[\"npz\",\"csv\"]", "'csv'",
                        "somaskel77");
  expect_header_refused("somaskel77", 77, 0, ",\"formats\":[\"amass\"]", "'amass'", "somaskel77");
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
  const kx_format_desc *f[KX_MAX_FORMATS];
  int n = 0;
  kx_error err;
  assert_int_equal(kx_formats_resolve(KX_SKEL_G1SKEL34, 0, NULL, 0, f, &n, &err), 0);
  assert_int_equal(n, 2);
  assert_string_equal(f[0]->name, "npz");
  assert_string_equal(f[1]->name, "csv");
  assert_int_equal(kx_formats_resolve(KX_SKEL_SOMA30, 0, NULL, 0, f, &n, &err), 0);
  assert_int_equal(n, 1); /* bvh only when asked */
  assert_string_equal(f[0]->name, "npz");
}

/* Requested formats come back in table order; unknown and unsupported names are refused. */
static void test_requested_formats(void **state) {
  (void)state;
  const kx_format_desc *f[KX_MAX_FORMATS];
  int n = 0;
  kx_error err;
  const char *names[] = {"amass", "npz", "nope"};
  assert_int_equal(kx_formats_resolve(KX_SKEL_SMPLX22, 1, names, 2, f, &n, &err), 0);
  assert_int_equal(n, 2);
  assert_string_equal(f[0]->name, "npz");
  assert_string_equal(f[1]->name, "amass");
  assert_int_equal(kx_formats_resolve(KX_SKEL_SMPLX22, 1, names, 1, f, &n, &err), 0);
  assert_int_equal(n, 1); /* only what was asked: no npz */
  assert_string_equal(f[0]->name, "amass");

  const char *soma[] = {"bvh", "npz", "nope"};
  kx_error_clear(&err);
  assert_int_equal(kx_formats_resolve(KX_SKEL_SOMA30, 1, soma, 3, f, &n, &err), -1);
  assert_int_equal(err.code, KX_E_UNSUPPORTED_FORMAT);
  assert_non_null(strstr(err.message, "'nope' is not a known format"));
  soma[2] = "csv";
  kx_error_clear(&err);
  assert_int_equal(kx_formats_resolve(KX_SKEL_SOMA30, 1, soma, 3, f, &n, &err), -1);
  assert_int_equal(err.code, KX_E_UNSUPPORTED_FORMAT);
  assert_non_null(strstr(err.message, "'csv' is not supported for somaskel30"));
  assert_int_equal(kx_formats_resolve(KX_SKEL_SOMA30, 1, soma, 2, f, &n, &err), 0);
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

/* ---- kx_request_motion ---------------------------------------------------- */

typedef struct builder {
  kx_request req;
  uint8_t *payload;
  size_t len;
} builder;

static void b_init(builder *b, kx_skel_id skel, int batched, uint32_t B, uint32_t T) {
  memset(b, 0, sizeof *b);
  b->req.op = KX_OP_EXPORT;
  b->req.skeleton = skel;
  b->req.reqopts.fps = 30;
  b->req.batched = batched;
  b->req.B = B;
  b->req.T = T;
  b->req.J = (uint32_t)kx_skeleton_get(skel)->num_joints;
  /* one byte of padding first, so no array is aligned: the reader must memcpy */
  b->payload = calloc(1, 1);
  b->len = 1;
}

/* Appends an array; data is in the given dtype already. Returns the payload copy, valid
 * until the next b_add (the payload is realloc'd). */
static void *b_add(builder *b, const char *name, kx_dtype dt, int ndim, const uint64_t *shape,
                   const void *data) {
  kx_array_desc *a = &b->req.arrays[b->req.n_arrays++];
  snprintf(a->name, sizeof a->name, "%s", name);
  a->dtype = dt;
  a->ndim = ndim;
  uint64_t n = 1;
  for (int i = 0; i < ndim; i++) n *= (a->shape[i] = shape[i]);
  a->nbytes = n * kx_dtype_size(dt);
  a->offset = b->len;
  b->payload = realloc(b->payload, b->len + a->nbytes + 3);
  assert_non_null(b->payload);
  memcpy(b->payload + b->len, data, a->nbytes);
  b->len += a->nbytes + 3; /* odd gaps keep the next array unaligned too */
  return b->payload + a->offset;
}

static void b_free(builder *b) { free(b->payload); }

/* A one-sample SOMA30 request: global_rot_mats (random), posed_joints, foot_contacts. */
static float *g_soma_rots;
static void soma_request(builder *b, uint32_t B, uint32_t T, void **g, void **p, void **fc) {
  const int J = 30;
  b_init(b, KX_SKEL_SOMA30, B > 1, B, T);
  size_t n = (size_t)B * T * J;
  float *rots = random_rots(n);
  float *pos = calloc(n * 3, sizeof(float));
  uint8_t *contacts = calloc((size_t)B * T * 4, 1);
  for (size_t i = 0; i < n * 3; i++) pos[i] = (float)(rnd() - 0.5);
  for (size_t i = 0; i < (size_t)B * T * 4; i++) contacts[i] = rnd() < 0.5;
  uint64_t sg[6], sp[5], sf[4];
  int o = 0;
  if (B > 1) {
    sg[0] = sp[0] = sf[0] = B;
    o = 1;
  }
  sg[o] = sp[o] = sf[o] = T;
  sg[o + 1] = sp[o + 1] = J;
  sg[o + 2] = sg[o + 3] = sp[o + 2] = 3;
  sf[o + 1] = 4;
  b_add(b, "global_rot_mats", KX_DT_F4, o + 4, sg, rots);
  b_add(b, "posed_joints", KX_DT_F4, o + 3, sp, pos);
  b_add(b, "foot_contacts", KX_DT_B1, o + 2, sf, contacts);
  /* taken after the last b_add: each may move the payload */
  if (g)
    *g = b->payload + b->req.arrays[0].offset;
  if (p)
    *p = b->payload + b->req.arrays[1].offset;
  if (fc)
    *fc = b->payload + b->req.arrays[2].offset;
  free(g_soma_rots);
  g_soma_rots = rots;
  free(pos);
  free(contacts);
}

static void test_batched_slicing_and_extras(void **state) {
  (void)state;
  const uint32_t B = 3, T = 4;
  const int J = 22;
  builder b;
  b_init(&b, KX_SKEL_SMPLX22, 1, B, T);
  size_t n = (size_t)B * T * J;
  float *local = random_rots(n);
  float root[3 * 4 * 3], smooth[3 * 4 * 3], head[3 * 4 * 2];
  for (size_t i = 0; i < sizeof root / sizeof root[0]; i++)
    root[i] = (float)i, smooth[i] = -(float)i;
  for (size_t i = 0; i < sizeof head / sizeof head[0]; i++) head[i] = 0.5f * (float)i;
  double extra[3 * 4 * 2];
  for (size_t i = 0; i < sizeof extra / sizeof extra[0]; i++) extra[i] = 0.1 * (double)i;
  uint8_t ub[3 * 5];
  for (int i = 0; i < 15; i++) ub[i] = (uint8_t)(i & 1);
  uint64_t sl[5] = {B, T, (uint64_t)J, 3, 3}, s3[3] = {B, T, 3}, s2[3] = {B, T, 2}, su[2] = {B, 5};
  b_add(&b, "local_rot_mats", KX_DT_F4, 5, sl, local);
  b_add(&b, "root_positions", KX_DT_F4, 3, s3, root);
  b_add(&b, "smooth_root_pos", KX_DT_F4, 3, s3, smooth);
  b_add(&b, "global_root_heading", KX_DT_F4, 3, s2, head);
  b_add(&b, "my_f8", KX_DT_F8, 3, s2, extra);
  b_add(&b, "my_flags", KX_DT_U1, 2, su, ub);
  b.req.reqopts.fps = 24;
  for (int s = 0; s < (int)B; s++) {
    kx_motion m;
    kx_error err = {0};
    assert_int_equal(kx_request_motion(&b.req, b.payload, s, &m, &err), 0);
    assert_int_equal(m.sample, s);
    assert_int_equal(m.T, (int)T);
    assert_int_equal(m.J, J);
    assert_true(m.fps == 24);
    assert_ptr_equal(m.skel, kx_skeleton_get(KX_SKEL_SMPLX22));
    assert_memory_equal(m.local_rot_mats, local + (size_t)s * T * J * 9, (size_t)T * J * 9 * 4);
    assert_memory_equal(m.root_positions, root + s * T * 3, T * 3 * 4);
    assert_memory_equal(m.smooth_root_pos, smooth + s * T * 3, T * 3 * 4);
    assert_memory_equal(m.global_root_heading, head + s * T * 2, T * 2 * 4);
    assert_null(m.foot_contacts);
    /* global derived, posed by FK from the given root */
    float *g = malloc((size_t)T * J * 9 * 4), *p = malloc((size_t)T * J * 3 * 4);
    kx_motion_global_from_local(m.skel, (int)T, m.local_rot_mats, g);
    kx_motion_fk(m.skel, (int)T, g, m.root_positions, p);
    assert_memory_equal(m.global_rot_mats, g, (size_t)T * J * 9 * 4);
    assert_memory_equal(m.posed_joints, p, (size_t)T * J * 3 * 4);
    assert_true(m.posed_joints[0] == root[s * T * 3]);
    free(g);
    free(p);
    /* extras: leading B removed, f8 -> f4, u1 kept */
    assert_int_equal(m.n_extras, 2);
    assert_string_equal(m.extras[0].name, "my_f8");
    assert_int_equal(m.extras[0].dtype, KX_DT_F4);
    assert_int_equal(m.extras[0].ndim, 2);
    assert_true(m.extras[0].shape[0] == T && m.extras[0].shape[1] == 2);
    assert_int_equal(m.extras[0].nbytes, T * 2 * 4);
    for (uint32_t i = 0; i < T * 2; i++)
      assert_true(((float *)m.extras[0].data)[i] == (float)extra[s * T * 2 + i]);
    assert_string_equal(m.extras[1].name, "my_flags");
    assert_int_equal(m.extras[1].dtype, KX_DT_U1);
    assert_int_equal(m.extras[1].ndim, 1);
    assert_true(m.extras[1].shape[0] == 5 && m.extras[1].nbytes == 5);
    assert_memory_equal(m.extras[1].data, ub + s * 5, 5);
    kx_motion_free(&m);
    assert_null(m.local_rot_mats);
  }
  /* out of range sample */
  kx_motion m;
  kx_error err = {0};
  assert_int_equal(kx_request_motion(&b.req, b.payload, 3, &m, &err), -1);
  assert_int_equal(err.code, KX_E_INTERNAL);
  free(local);
  b_free(&b);
}

static void test_request_guards(void **state) {
  (void)state;
  builder b;
  soma_request(&b, 1, 2, NULL, NULL, NULL);
  kx_motion m;
  kx_error err = {0};
  b.req.J = 77; /* disagrees with the skeleton */
  assert_int_equal(kx_request_motion(&b.req, b.payload, 0, &m, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_SHAPE);
  b.req.J = 30;
  b.req.arrays[0].nbytes -= 4; /* byte size disagrees with the shape */
  assert_int_equal(kx_request_motion(&b.req, b.payload, 0, &m, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  assert_non_null(strstr(err.message, "global_rot_mats"));
  b.req.arrays[0].nbytes += 4;
  b.req.arrays[0].shape[1] = 29; /* wrong joint count in the array itself */
  b.req.arrays[0].nbytes = 2ull * 29 * 9 * 4;
  assert_int_equal(kx_request_motion(&b.req, b.payload, 0, &m, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_SHAPE);
  b_free(&b);
  /* neither local nor global */
  b_init(&b, KX_SKEL_G1SKEL34, 0, 1, 2);
  float pos[2 * 34 * 3] = {0};
  uint64_t sp[3] = {2, 34, 3};
  b_add(&b, "posed_joints", KX_DT_F4, 3, sp, pos);
  assert_int_equal(kx_request_motion(&b.req, b.payload, 0, &m, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  b_free(&b);
  kx_motion_free(NULL);
}

static int soma_teardown(void **state) {
  (void)state;
  free(g_soma_rots);
  g_soma_rots = NULL;
  return 0;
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
      cmocka_unit_test(test_batched_slicing_and_extras),
      cmocka_unit_test(test_request_guards),
  };
  return cmocka_run_group_tests(tests, NULL, soma_teardown);
}
