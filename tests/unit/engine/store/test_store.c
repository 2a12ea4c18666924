/* The storage interface: every exporter run through the job into the memory store gives
 * the same bytes as the local store's files; both keep the all-or-nothing promise of
 * store.h (exists without overwrite, nothing published by a failed job, overwrite
 * replaces). */
#include <dirent.h>
#include <fcntl.h>
#include <ftw.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <sys/stat.h>
#include <cmocka.h>

#include "job/job.h"
#include "import/npz_read.h"
#include "store/store.h"
#include "testutil.h"

typedef struct clip {
  kx_npz z;
  kx_skel_id skel;
  int T;
  kx_array_view views[KX_MOTION_MAX_ARRAYS];
  int n;
} clip;

/* A Kimodo example as array views (its own NPZ: the seven Kimodo keys). */
static void load_example(const char *name, kx_skel_id skel, clip *c) {
  char path[512];
  snprintf(path, sizeof path, "%s/examples/%s/motion.npz", kx_test_data_dir(), name);
  kx_error err;
  if (kx_npz_read_file(path, &c->z, &err) != 0)
    fail_msg("%s", err.message);
  c->skel = skel;
  c->n = 0;
  for (int i = 0; i < c->z.n; i++) {
    const kx_npz_array *a = &c->z.arrays[i];
    kx_dtype dt = kx_dtype_from_name(a->descr);
    assert_true(dt != KX_DT_COUNT);
    c->views[c->n++] = (kx_array_view){a->name, dt, a->ndim, a->shape, a->data};
  }
  const kx_npz_array *g = kx_npz_get(&c->z, "global_rot_mats");
  assert_non_null(g);
  c->T = (int)g->shape[0];
}

/* A synthetic SMPL-X motion (no Kimodo example exists): identity rotations, a moving root. */
typedef struct synth {
  float rot[20 * 22 * 9];
  float root[20 * 3];
  uint64_t rshape[4], pshape[2];
} synth;

static void make_smplx(synth *s, clip *c) {
  memset(s, 0, sizeof *s);
  for (int i = 0; i < 20 * 22; i++) s->rot[i * 9] = s->rot[i * 9 + 4] = s->rot[i * 9 + 8] = 1.0f;
  for (int t = 0; t < 20; t++) s->root[t * 3] = 0.01f * (float)t, s->root[t * 3 + 1] = 0.9f;
  uint64_t rs[4] = {20, 22, 3, 3}, ps[2] = {20, 3};
  memcpy(s->rshape, rs, sizeof rs);
  memcpy(s->pshape, ps, sizeof ps);
  memset(&c->z, 0, sizeof c->z);
  c->skel = KX_SKEL_SMPLX22;
  c->T = 20;
  c->n = 2;
  c->views[0] = (kx_array_view){"local_rot_mats", KX_DT_F4, 4, s->rshape, s->rot};
  c->views[1] = (kx_array_view){"root_positions", KX_DT_F4, 2, s->pshape, s->root};
}

static int build(void *ctx, int sample, kx_motion *out, kx_error *err) {
  const clip *c = ctx;
  kx_motion_input in = {c->skel, c->T, 30.0, sample, c->n, c->views, 0, 0};
  return kx_motion_build(&in, out, err);
}

/* The job's formats: the names resolved for the clip's skeleton (NULL: its defaults). */
static const kx_format_desc *job_formats[KX_MAX_FORMATS];

static kx_job job_for(clip *c, const char *stem, const char *const *formats, int n_formats,
                      int samples, int overwrite, const kx_option_set *opts) {
  int nf = 0;
  kx_error err;
  if (kx_formats_resolve(c->skel, formats != NULL, formats, n_formats, job_formats, &nf, &err) < 0)
    fail_msg("formats: %s", err.message);
  return (kx_job){.skeleton = c->skel,
                  .output = stem,
                  .overwrite = overwrite,
                  .n_formats = nf,
                  .formats = job_formats,
                  .options = opts,
                  .samples = samples,
                  .sample = build,
                  .ctx = c};
}

static uint8_t *read_all(int root_fd, const char *rel, size_t *len) {
  int fd = openat(root_fd, rel, O_RDONLY);
  if (fd < 0)
    fail_msg("%s: not written", rel);
  struct stat st;
  assert_int_equal(fstat(fd, &st), 0);
  uint8_t *buf = malloc((size_t)st.st_size + 1);
  assert_int_equal(read(fd, buf, (size_t)st.st_size), st.st_size);
  close(fd);
  *len = (size_t)st.st_size;
  return buf;
}

static int rm_one(const char *path, const struct stat *st, int type, struct FTW *ftw) {
  (void)st, (void)type, (void)ftw;
  return remove(path);
}

/* Runs one job into both stores and compares every file byte for byte. */
static void compare_stores(clip *c, const char *const *formats, int n_formats, int samples,
                           const kx_option_set *opts, int want_files) {
  char dir[] = "/tmp/kx-test-store-XXXXXX";
  assert_non_null(mkdtemp(dir));
  kx_store *local, *mem;
  kx_error err;
  assert_int_equal(kx_store_local_open(dir, 0, &local, &err), 0);
  assert_int_equal(kx_store_memory_new(&mem, &err), 0);
  kx_job job = job_for(c, "out/clip", formats, n_formats, samples, 0, opts);
  kx_job_result rl, rm;
  if (kx_job_run(local, &job, &rl, &err) != 0)
    fail_msg("local: %s", err.message);
  if (kx_job_run(mem, &job, &rm, &err) != 0)
    fail_msg("memory: %s", err.message);
  assert_int_equal(rl.n_paths, want_files);
  assert_int_equal(rm.n_paths, want_files);
  assert_int_equal(kx_store_memory_count(mem), want_files);
  assert_true(rl.bytes == rm.bytes && rl.bytes > 0);
  for (int i = 0; i < rl.n_paths; i++) {
    assert_string_equal(rl.paths[i], rm.paths[i]);
    size_t ln, mn;
    uint8_t *lb = read_all(kx_store_local_root_fd(local), rl.paths[i], &ln);
    const uint8_t *mb = kx_store_memory_get(mem, rm.paths[i], &mn);
    assert_non_null(mb);
    assert_int_equal(ln, mn);
    assert_memory_equal(lb, mb, ln);
    free(lb);
  }
  kx_job_result_free(&rl);
  kx_job_result_free(&rm);
  kx_store_close(local);
  kx_store_close(mem);
  nftw(dir, rm_one, 16, FTW_DEPTH | FTW_PHYS);
}

static void test_every_exporter_same_bytes(void **state) {
  (void)state;
  static const char *const soma_fmts[] = {"npz", "bvh", "glb", "fbx"};
  static const char *const g1_fmts[] = {"npz", "csv", "glb", "fbx", "tracker"};
  static const char *const smplx_fmts[] = {"npz", "amass", "glb", "fbx"};
  static const char *const examples[] = {"soma-01_single_text_prompt", "soma-05_root_path",
                                         "g1-01_single_text_prompt", "g1-07_text_terrain"};
  kx_option_set opts;
  kx_options_init(&opts);
  assert_int_equal(kx_options_set_bool(&opts, "compress", 1, NULL), 0);
  assert_int_equal(kx_options_set_bool(&opts, "csv_header", 1, NULL), 0);
  for (size_t e = 0; e < sizeof examples / sizeof examples[0]; e++) {
    clip c;
    int soma = strncmp(examples[e], "soma", 4) == 0;
    load_example(examples[e], soma ? KX_SKEL_SOMA30 : KX_SKEL_G1SKEL34, &c);
    const int nf = soma ? 4 : 5;
    compare_stores(&c, soma ? soma_fmts : g1_fmts, nf, 1, NULL, nf);
    compare_stores(&c, soma ? soma_fmts : g1_fmts, nf, 3, &opts, 3 * nf); /* a batch of 3 */
    kx_npz_free(&c.z);
  }
  synth s;
  clip c;
  make_smplx(&s, &c);
  compare_stores(&c, smplx_fmts, 4, 1, NULL, 4);
  compare_stores(&c, smplx_fmts, 4, 2, &opts, 8);
  /* every format of the table that has an exporter was written above */
  for (int i = 0; i < kx_format_count(); i++) {
    const char *name = kx_format_at(i)->name;
    int seen = 0;
    for (int k = 0; k < 4; k++) seen |= !strcmp(name, soma_fmts[k]) || !strcmp(name, smplx_fmts[k]);
    for (int k = 0; k < 5; k++) seen |= !strcmp(name, g1_fmts[k]);
    if (kx_format_at(i)->export_fn && !seen)
      fail_msg("format %s not compared", name);
  }
}

/* Fails on its second sample: the job must abort what the first wrote. */
static int build_fail_second(void *ctx, int sample, kx_motion *out, kx_error *err) {
  if (sample == 1)
    return kx_fail(err, KX_E_BAD_VALUES, "sample 1: refused");
  return build(ctx, sample, out, err);
}

static void test_memory_store_promise(void **state) {
  (void)state;
  synth s;
  clip c;
  make_smplx(&s, &c);
  kx_store *mem;
  kx_error err;
  assert_int_equal(kx_store_memory_new(&mem, &err), 0);
  kx_job_result res;
  kx_job job = job_for(&c, "walk", NULL, 0, 1, 0, NULL);
  assert_int_equal(kx_job_run(mem, &job, &res, &err), 0);
  assert_int_equal(res.n_paths, 2); /* smplx defaults: npz and amass */
  size_t len;
  const uint8_t *first = kx_store_memory_get(mem, "walk.npz", &len);
  assert_non_null(first);
  kx_job_result_free(&res);
  /* again without overwrite: exists, nothing changes */
  assert_int_equal(kx_job_run(mem, &job, &res, &err), -1);
  assert_int_equal(err.code, KX_E_EXISTS);
  assert_non_null(strstr(err.message, "walk"));
  assert_int_equal(kx_store_memory_count(mem), 2);
  /* a batch whose second sample fails publishes nothing */
  kx_job bad = job_for(&c, "batch", NULL, 0, 2, 0, NULL);
  bad.sample = build_fail_second;
  assert_int_equal(kx_job_run(mem, &bad, &res, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_VALUES);
  assert_int_equal(kx_store_memory_count(mem), 2);
  assert_null(kx_store_memory_get(mem, "batch/batch_00.npz", NULL));
  /* overwrite replaces, with the bytes of the new export */
  kx_option_set opts;
  kx_options_init(&opts);
  assert_int_equal(kx_options_set_bool(&opts, "compress", 1, NULL), 0);
  kx_job over = job_for(&c, "walk", NULL, 0, 1, 1, &opts);
  assert_int_equal(kx_job_run(mem, &over, &res, &err), 0);
  kx_job_result_free(&res);
  size_t len2;
  assert_non_null(kx_store_memory_get(mem, "walk.npz", &len2));
  assert_true(len2 != len); /* compressed now */
  assert_int_equal(kx_store_memory_count(mem), 2);
  kx_store_close(mem);
}

/* Two transactions that both create one name: the first commit wins, the second gets
 * exists at its commit and publishes none of its files. */
static void test_memory_commit_race(void **state) {
  (void)state;
  kx_store *mem;
  kx_error err;
  assert_int_equal(kx_store_memory_new(&mem, &err), 0);
  kx_store_txn *a, *b;
  assert_int_equal(kx_store_begin(mem, 0, &a, &err), 0);
  assert_int_equal(kx_store_begin(mem, 0, &b, &err), 0);
  const char *names[2][2] = {{"x.bvh", "shared.npz"}, {"y.bvh", "shared.npz"}};
  kx_store_txn *t[2] = {a, b};
  for (int k = 0; k < 2; k++)
    for (int i = 0; i < 2; i++) {
      assert_int_equal(kx_store_check(t[k], names[k][i], &err), 0);
      kx_store_file *f;
      assert_int_equal(kx_store_open(t[k], names[k][i], &f, &err), 0);
      assert_int_equal(kx_sink_write(kx_store_sink(f), "ab", 2, &err), 0);
      assert_int_equal(kx_store_finish(t[k], f, 1, &err), 0);
    }
  assert_int_equal(kx_store_commit(a, &err), 0);
  assert_int_equal(kx_store_commit(b, &err), -1);
  assert_int_equal(err.code, KX_E_EXISTS);
  assert_non_null(kx_store_memory_get(mem, "x.bvh", NULL));
  assert_null(kx_store_memory_get(mem, "y.bvh", NULL));
  assert_int_equal(kx_store_memory_count(mem), 2);
  kx_store_txn_free(a);
  kx_store_txn_free(b);
  assert_int_equal(kx_store_recover(mem, &err), 0);
  kx_store_close(mem);
}

/* The local store refuses a second holder of the same root, of a root inside it and of one
 * around it (recovery would delete a live daemon's temporaries); siblings share a parent. */
static void test_local_store_lock(void **state) {
  (void)state;
  char dir[] = "/tmp/kx-test-lock-XXXXXX";
  assert_non_null(mkdtemp(dir));
  kx_store *one, *two;
  kx_error err;
  assert_int_equal(kx_store_local_open(dir, 0, &one, &err), 0);
  assert_int_equal(kx_store_local_open(dir, 0, &two, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "already using output root"));
  /* a root inside a held one, named; and a root around a held one */
  char sub[64], subsub[80];
  snprintf(sub, sizeof sub, "%s/sub", dir);
  snprintf(subsub, sizeof subsub, "%s/sub/deeper", dir);
  assert_int_equal(mkdir(sub, 0755), 0);
  assert_int_equal(mkdir(subsub, 0755), 0);
  assert_int_equal(kx_store_local_open(subsub, 0, &two, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "lies inside"));
  assert_non_null(strstr(err.message, dir));
  assert_int_equal(kx_store_recover(one, &err), 0);
  kx_store_close(one);
  assert_int_equal(kx_store_local_open(sub, 0, &one, &err), 0);  /* released */
  assert_int_equal(kx_store_local_open(dir, 0, &two, &err), -1); /* around it */
  assert_non_null(strstr(err.message, "or a folder below it"));
  kx_store *side;
  char other[64];
  snprintf(other, sizeof other, "%s/other", dir);
  assert_int_equal(mkdir(other, 0755), 0);
  assert_int_equal(kx_store_local_open(other, 0, &side, &err), 0); /* a sibling is fine */
  kx_store_close(side);
  kx_store_close(one);
  assert_int_equal(kx_store_local_open(dir, 0, &two, &err), 0);
  kx_store_close(two);
  rmdir(other);
  rmdir(subsub);
  rmdir(sub);
  rmdir(dir);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_every_exporter_same_bytes),
      cmocka_unit_test(test_memory_store_promise),
      cmocka_unit_test(test_memory_commit_race),
      cmocka_unit_test(test_local_store_lock),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
