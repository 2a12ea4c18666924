/* kx_job with a fanout: a sample's formats written at once on other threads, the BVH's
 * frames made in parts (Kimodo's text), give the same files, byte for byte, as one after
 * another; a format failing on another thread fails
 * the whole export and the store keeps nothing of it; a store that cannot take files in
 * parallel is written one file at a time even with a fanout. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>

#include "job/job.h"
#include "motion/rotation.h"
#include "store/store.h"

/* 4 BVH parts of 17-18 frames: each starts inside a block of the chain's 8 lanes */
#define N_FRAMES 70
#define N_JOINTS 30 /* somaskel30: exported on somaskel77 as npz, bvh and glb */

/* ---- the sample: T frames of somaskel30 with every joint turning ---------------- */

typedef struct clip {
  float rot[N_FRAMES * N_JOINTS * 9];
  float root[N_FRAMES * 3];
  uint64_t rot_shape[4], root_shape[2];
  kx_array_view arrays[2];
} clip;

static void clip_init(clip *c) {
  for (int t = 0; t < N_FRAMES; t++) {
    for (int j = 0; j < N_JOINTS; j++) {
      double aa[3], m[9];
      for (int k = 0; k < 3; k++) aa[k] = 0.4 * sin(0.3 * t + 1.7 * j + 2.3 * k);
      kx_axis_angle_to_mat3(aa, m);
      kx_mat3_to_f32(m, c->rot + ((size_t)t * N_JOINTS + j) * 9);
    }
    for (int k = 0; k < 3; k++) c->root[t * 3 + k] = (float)(0.1 * t + 0.3 * k);
  }
  memcpy(c->rot_shape, (uint64_t[]){N_FRAMES, N_JOINTS, 3, 3}, sizeof c->rot_shape);
  memcpy(c->root_shape, (uint64_t[]){N_FRAMES, 3}, sizeof c->root_shape);
  c->arrays[0] = (kx_array_view){"local_rot_mats", KX_DT_F4, 4, c->rot_shape, c->rot};
  c->arrays[1] = (kx_array_view){"root_positions", KX_DT_F4, 2, c->root_shape, c->root};
}

static int clip_setup(void **state) {
  clip *c = calloc(1, sizeof *c);
  assert_non_null(c);
  clip_init(c);
  *state = c;
  return 0;
}

static int clip_teardown(void **state) {
  free(*state);
  return 0;
}

static int clip_sample(void *ctx, int s, kx_motion *out, kx_error *err) {
  clip *c = ctx;
  kx_motion_input in = {.skeleton = KX_SKEL_SOMA30,
                        .T = N_FRAMES,
                        .fps = 30.0,
                        .sample = s,
                        .n_arrays = 2,
                        .arrays = c->arrays};
  return kx_motion_build(&in, out, err);
}

/* The same sample with its frames made in chunks by the threads the job lends. */
static atomic_int sample_on_calls;

static int clip_sample_on(void *ctx, int s, const kx_job_fanout *par, kx_motion *out,
                          kx_error *err) {
  clip *c = ctx;
  atomic_fetch_add(&sample_on_calls, 1);
  kx_motion_input in = {.skeleton = KX_SKEL_SOMA30,
                        .T = N_FRAMES,
                        .fps = 30.0,
                        .sample = s,
                        .n_arrays = 2,
                        .arrays = c->arrays};
  return kx_motion_build_par(&in, par->run, par->ctx, out, err);
}

/* ---- a fanout on real threads: every task on its own thread, started last first ---- */

typedef struct task_thread {
  pthread_t th;
  void (*task)(void *, int);
  void *arg;
  int i;
} task_thread;

static atomic_int fanout_calls, fanout_tasks;

static void *task_main(void *p) {
  task_thread *t = p;
  t->task(t->arg, t->i);
  return NULL;
}

static void threads_run(void *ctx, int n, void (*task)(void *arg, int i), void *arg) {
  (void)ctx;
  atomic_fetch_add(&fanout_calls, 1);
  atomic_fetch_add(&fanout_tasks, n);
  task_thread *ts = calloc((size_t)n, sizeof *ts);
  assert_non_null(ts);
  for (int i = n - 1; i >= 0; i--) {
    ts[i] = (task_thread){.task = task, .arg = arg, .i = i};
    assert_int_equal(pthread_create(&ts[i].th, NULL, task_main, &ts[i]), 0);
  }
  for (int i = 0; i < n; i++) pthread_join(ts[i].th, NULL);
  free(ts);
}

static const kx_job_fanout threads_fanout = {.run = threads_run};

/* The same threads, with a fanout that asks every waiting task to sleep at once. */
static atomic_int spin_asked;
static int never_spin(void *ctx) {
  (void)ctx;
  atomic_fetch_add(&spin_asked, 1);
  return 0;
}
static const kx_job_fanout sleepy_fanout = {.run = threads_run, .spin_ok = never_spin};

/* ---- a store that refuses to open one kind of file (and can forbid parallel files) ---- */

typedef struct picky_store {
  kx_store base;
  kx_store *inner;
  const char *refuse_suffix; /* open fails for paths ending so; NULL: none */
} picky_store;

typedef struct picky_txn {
  kx_store_txn base;
  kx_store_txn *inner;
} picky_txn;

static kx_store_txn *inner_txn(kx_store_txn *t) { return ((picky_txn *)t)->inner; }

static int picky_begin(kx_store *s, int overwrite, kx_store_txn **out, kx_error *err) {
  picky_txn *t = calloc(1, sizeof *t);
  assert_non_null(t);
  t->base.store = s;
  if (kx_store_begin(((picky_store *)s)->inner, overwrite, &t->inner, err) < 0) {
    free(t);
    return -1;
  }
  *out = &t->base;
  return 0;
}

static int picky_check(kx_store_txn *t, const char *rel, kx_error *err) {
  return kx_store_check(inner_txn(t), rel, err);
}

static int picky_open(kx_store_txn *t, const char *rel, kx_store_file **out, kx_error *err) {
  const char *suf = ((picky_store *)t->store)->refuse_suffix;
  size_t n = strlen(rel), k = suf ? strlen(suf) : 0;
  if (suf && n >= k && strcmp(rel + n - k, suf) == 0)
    return kx_fail(err, KX_E_IO_ERROR, "output: cannot open '%s' (test)", rel);
  return kx_store_open(inner_txn(t), rel, out, err);
}

static int picky_finish(kx_store_txn *t, kx_store_file *f, int ok, kx_error *err) {
  return kx_store_finish(inner_txn(t), f, ok, err);
}

static int picky_commit(kx_store_txn *t, kx_error *err) {
  return kx_store_commit(inner_txn(t), err);
}

static void picky_abort(kx_store_txn *t) { kx_store_abort(inner_txn(t)); }

static void picky_txn_free(kx_store_txn *t) {
  kx_store_txn_free(inner_txn(t));
  free(t);
}

static const kx_store_ops picky_ops = {.begin = picky_begin,
                                       .check = picky_check,
                                       .open = picky_open,
                                       .finish = picky_finish,
                                       .commit = picky_commit,
                                       .abort = picky_abort,
                                       .txn_free = picky_txn_free,
                                       .files_in_parallel = 1};
static const kx_store_ops picky_serial_ops = {.begin = picky_begin,
                                              .check = picky_check,
                                              .open = picky_open,
                                              .finish = picky_finish,
                                              .commit = picky_commit,
                                              .abort = picky_abort,
                                              .txn_free = picky_txn_free};

/* ---- tests ------------------------------------------------------------------ */

static const char *const formats[] = {"npz", "bvh", "glb"};

/* The first n of formats[] (bvh alone: n 1, first 1), bvh_euler `euler` (NULL: default). */
static int export_some(kx_store *store, const char *stem, const kx_job_fanout *fan, clip *c,
                       int first, int n, const char *euler, kx_job_result *res, kx_error *err) {
  const kx_format_desc *fmts[KX_MAX_FORMATS];
  int nf = 0;
  if (kx_formats_resolve(KX_SKEL_SOMA30, 1, formats + first, n, fmts, &nf, err) < 0)
    return -1;
  kx_option_set opts;
  kx_options_init(&opts);
  if (euler && kx_options_set_choice(&opts, "bvh_euler", euler, err) < 0)
    return -1;
  kx_job job = {.skeleton = KX_SKEL_SOMA30,
                .output = stem,
                .n_formats = nf,
                .formats = fmts,
                .options = &opts,
                .samples = 2,
                .sample = clip_sample,
                .sample_on = clip_sample_on, /* under the fanout only */
                .ctx = c,
                .fanout = fan};
  kx_error_clear(err);
  return kx_job_run(store, &job, res, err);
}

static int export(kx_store *store, const char *stem, const kx_job_fanout *fan, clip *c,
                  kx_job_result *res, kx_error *err) {
  return export_some(store, stem, fan, c, 0, 3, NULL, res, err);
}

/* Every file of a and b the same bytes. */
static void same_files(kx_store *store, const kx_job_result *a, const kx_job_result *b) {
  assert_int_equal(a->n_paths, b->n_paths);
  assert_true(a->bytes == b->bytes);
  for (int i = 0; i < a->n_paths; i++) {
    size_t la, lb;
    const uint8_t *x = kx_store_memory_get(store, a->paths[i], &la);
    const uint8_t *y = kx_store_memory_get(store, b->paths[i], &lb);
    assert_non_null(x);
    assert_non_null(y);
    assert_int_equal(la, lb);
    assert_memory_equal(x, y, la);
  }
}

static void test_same_bytes(void **state) {
  clip *c = *state;
  kx_store *store;
  kx_error err;
  assert_int_equal(kx_store_memory_new(&store, &err), 0);
  kx_job_result seq, par;
  assert_int_equal(export(store, "seq/walk", NULL, c, &seq, &err), 0);
  assert_int_equal(atomic_load(&sample_on_calls), 0);
  atomic_store(&fanout_calls, 0);
  atomic_store(&fanout_tasks, 0);
  if (export(store, "par/walk", &threads_fanout, c, &par, &err) != 0)
    fail_msg("%s", err.message);
  assert_int_equal(atomic_load(&sample_on_calls), 2); /* each sample's frames in chunks */
  assert_int_equal(atomic_load(&fanout_calls), 2);    /* once per sample */
  assert_int_equal(atomic_load(&fanout_tasks),
                   2 * 8); /* build, open, npz, glb, the BVH in 4 parts */
  assert_int_equal(seq.n_paths, 6);
  assert_int_equal(par.n_paths, 6);
  assert_true(seq.bytes == par.bytes);
  for (int i = 0; i < 6; i++) {
    size_t ls, lp;
    const uint8_t *a = kx_store_memory_get(store, seq.paths[i], &ls);
    const uint8_t *b = kx_store_memory_get(store, par.paths[i], &lp);
    assert_non_null(a);
    assert_non_null(b);
    assert_int_equal(ls, lp);
    assert_memory_equal(a, b, ls);
    assert_string_equal(seq.paths[i] + 4, par.paths[i] + 4); /* "seq/" vs "par/" */
  }
  kx_job_result_free(&seq);
  kx_job_result_free(&par);
  kx_store_close(store);
}

/* Tasks that wait for the motion or the build's chunks without spinning (the fanout says the
 * CPUs are wanted) still end with the same files. */
static void test_no_spin_same_bytes(void **state) {
  clip *c = *state;
  kx_store *store;
  kx_error err;
  assert_int_equal(kx_store_memory_new(&store, &err), 0);
  kx_job_result seq, par;
  assert_int_equal(export(store, "seq/walk", NULL, c, &seq, &err), 0);
  atomic_store(&spin_asked, 0);
  if (export(store, "par/walk", &sleepy_fanout, c, &par, &err) != 0)
    fail_msg("%s", err.message);
  assert_true(atomic_load(&spin_asked) > 0); /* the builder waits for its chunks at least */
  assert_int_equal(par.n_paths, 6);
  same_files(store, &seq, &par);
  kx_job_result_free(&seq);
  kx_job_result_free(&par);
  kx_store_close(store);
}

/* A BVH alone goes through the fanout in parts, the same bytes; bvh_euler "unwrapped"
 * carries each channel over the frames, so it stays one task. */
static void test_bvh_parts(void **state) {
  clip *c = *state;
  kx_store *store;
  kx_error err;
  assert_int_equal(kx_store_memory_new(&store, &err), 0);
  kx_job_result seq, par;
  assert_int_equal(export_some(store, "seq/walk", NULL, c, 1, 1, NULL, &seq, &err), 0);
  atomic_store(&fanout_tasks, 0);
  if (export_some(store, "par/walk", &threads_fanout, c, 1, 1, NULL, &par, &err) != 0)
    fail_msg("%s", err.message);
  assert_int_equal(atomic_load(&fanout_tasks), 2 * 6); /* build, open, 4 parts */
  assert_int_equal(seq.n_paths, 2);
  same_files(store, &seq, &par);
  kx_job_result_free(&seq);
  kx_job_result_free(&par);

  assert_int_equal(export_some(store, "seq/unwrapped", NULL, c, 0, 2, "unwrapped", &seq, &err), 0);
  atomic_store(&fanout_tasks, 0);
  if (export_some(store, "par/unwrapped", &threads_fanout, c, 0, 2, "unwrapped", &par, &err) != 0)
    fail_msg("%s", err.message);
  assert_int_equal(atomic_load(&fanout_tasks), 2 * 4); /* build, open, npz, bvh */
  same_files(store, &seq, &par);
  kx_job_result_free(&seq);
  kx_job_result_free(&par);
  kx_store_close(store);
}

/* The BVH of each sample cannot be opened: the export fails with that error, on whichever
 * thread it came, and nothing of it is committed. */
static void test_failure_keeps_nothing(void **state) {
  clip *c = *state;
  picky_store ps = {.base.ops = &picky_ops, .refuse_suffix = ".bvh"};
  kx_error err;
  assert_int_equal(kx_store_memory_new(&ps.inner, &err), 0);
  kx_job_result res;
  assert_int_equal(export(&ps.base, "walk", &threads_fanout, c, &res, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "walk/walk_00.bvh"));
  assert_int_equal(kx_store_memory_count(ps.inner), 0);
  assert_int_equal(res.n_paths, 0);

  ps.refuse_suffix = NULL; /* the same store writes the export once nothing refuses */
  assert_int_equal(export(&ps.base, "walk", &threads_fanout, c, &res, &err), 0);
  assert_int_equal(kx_store_memory_count(ps.inner), 6);
  kx_job_result_free(&res);
  kx_store_close(ps.inner);
}

/* The clip's first 20 frames: too short for BVH parts, so the BVH is one streamed task. */
#define SHORT_FRAMES 20
static int clip_sample_short(void *ctx, int s, kx_motion *out, kx_error *err) {
  clip *c = ctx;
  uint64_t rot_shape[4] = {SHORT_FRAMES, N_JOINTS, 3, 3}, root_shape[2] = {SHORT_FRAMES, 3};
  kx_array_view arrays[2] = {c->arrays[0], c->arrays[1]};
  arrays[0].shape = rot_shape;
  arrays[1].shape = root_shape;
  kx_motion_input in = {.skeleton = KX_SKEL_SOMA30,
                        .T = SHORT_FRAMES,
                        .fps = 30.0,
                        .sample = s,
                        .n_arrays = 2,
                        .arrays = arrays};
  return kx_motion_build(&in, out, err);
}

static void test_short_bvh(void **state) {
  clip *c = *state;
  kx_store *store;
  kx_error err;
  assert_int_equal(kx_store_memory_new(&store, &err), 0);
  const kx_format_desc *fmts[KX_MAX_FORMATS];
  int nf = 0;
  assert_int_equal(kx_formats_resolve(KX_SKEL_SOMA30, 1, formats, 2, fmts, &nf, &err), 0);
  kx_job job = {.skeleton = KX_SKEL_SOMA30,
                .output = "seq/short",
                .n_formats = nf,
                .formats = fmts,
                .samples = 2,
                .sample = clip_sample_short,
                .ctx = c};
  kx_job_result seq, par;
  assert_int_equal(kx_job_run(store, &job, &seq, &err), 0);
  job.output = "par/short";
  job.fanout = &threads_fanout;
  if (kx_job_run(store, &job, &par, &err) != 0)
    fail_msg("%s", err.message);
  assert_int_equal(seq.frames, SHORT_FRAMES);
  same_files(store, &seq, &par);
  kx_job_result_free(&seq);
  kx_job_result_free(&par);
  kx_store_close(store);
}

/* Sample 1 cannot be built; sample 0 can. */
static int clip_sample_bad_second(void *ctx, int s, kx_motion *out, kx_error *err) {
  if (s == 1)
    return kx_fail(err, KX_E_BAD_VALUES, "local_rot_mats[sample 1]: test");
  return clip_sample(ctx, s, out, err);
}

/* A sample that cannot be built fails the export with the build's error, even when its
 * files' opens (made beside the build) fail too, and nothing of it is committed. */
static void test_build_failure_keeps_nothing(void **state) {
  clip *c = *state;
  picky_store ps = {.base.ops = &picky_ops};
  kx_error err;
  assert_int_equal(kx_store_memory_new(&ps.inner, &err), 0);
  const kx_format_desc *fmts[KX_MAX_FORMATS];
  int nf = 0;
  assert_int_equal(kx_formats_resolve(KX_SKEL_SOMA30, 1, formats, 3, fmts, &nf, &err), 0);
  kx_job job = {.skeleton = KX_SKEL_SOMA30,
                .output = "walk",
                .n_formats = nf,
                .formats = fmts,
                .samples = 2,
                .sample = clip_sample_bad_second,
                .ctx = c,
                .fanout = &threads_fanout};
  for (int refuse = 0; refuse < 2; refuse++) {
    ps.refuse_suffix = refuse ? "_01.npz" : NULL; /* sample 1's first file */
    kx_job_result res;
    kx_error_clear(&err);
    assert_int_equal(kx_job_run(&ps.base, &job, &res, &err), -1);
    assert_int_equal(err.code, KX_E_BAD_VALUES);
    assert_string_equal(err.message, "local_rot_mats[sample 1]: test");
    assert_int_equal(kx_store_memory_count(ps.inner), 0);
    assert_int_equal(res.n_paths, 0);
  }
  kx_store_close(ps.inner);
}

/* A store whose files must be written one at a time never sees the fanout. */
static void test_serial_store(void **state) {
  clip *c = *state;
  picky_store ps = {.base.ops = &picky_serial_ops};
  kx_error err;
  assert_int_equal(kx_store_memory_new(&ps.inner, &err), 0);
  kx_job_result res;
  atomic_store(&fanout_calls, 0);
  assert_int_equal(export(&ps.base, "walk", &threads_fanout, c, &res, &err), 0);
  assert_int_equal(atomic_load(&fanout_calls), 0);
  assert_int_equal(kx_store_memory_count(ps.inner), 6);
  kx_job_result_free(&res);
  kx_store_close(ps.inner);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_same_bytes),   cmocka_unit_test(test_no_spin_same_bytes),
      cmocka_unit_test(test_bvh_parts),    cmocka_unit_test(test_failure_keeps_nothing),
      cmocka_unit_test(test_short_bvh),    cmocka_unit_test(test_build_failure_keeps_nothing),
      cmocka_unit_test(test_serial_store),
  };
  return cmocka_run_group_tests(tests, clip_setup, clip_teardown);
}
