/* kx_motion_build_par: SOMA 30 -> 77 with its frames made in chunks on other threads gives
 * the motion of kx_motion_build bit for bit (from globals, from locals, from <f8); a short
 * motion is one chunk and never reaches par; the first bad value is still the one named
 * when the rotation check runs in chunks. */
#include <math.h>
#include <pthread.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "motion/motion.h"
#include "motion/rotation.h"
#include "randrot.h"

#define T_LONG 70 /* 4 chunks of 17-18 frames */
#define J30 30

/* ---- a par on real threads: every chunk on its own thread, started last first ---- */

static int par_calls, par_chunks;

typedef struct chunk_thread {
  pthread_t th;
  void (*task)(void *, int);
  void *arg;
  int i;
} chunk_thread;

static void *chunk_main(void *p) {
  chunk_thread *c = p;
  c->task(c->arg, c->i);
  return NULL;
}

static void threads_par(void *ctx, int n, void (*task)(void *arg, int i), void *arg) {
  (void)ctx;
  par_calls++;
  par_chunks += n;
  chunk_thread *cs = calloc((size_t)n, sizeof *cs);
  assert_non_null(cs);
  for (int i = n - 1; i >= 0; i--) {
    cs[i] = (chunk_thread){.task = task, .arg = arg, .i = i};
    assert_int_equal(pthread_create(&cs[i].th, NULL, chunk_main, &cs[i]), 0);
  }
  for (int i = 0; i < n; i++) pthread_join(cs[i].th, NULL);
  free(cs);
}

/* ---- the input: one array of rotations (and root positions) ---------------------- */

typedef struct input {
  void *rot;
  float root[T_LONG * 3];
  uint64_t rot_shape[4], root_shape[2];
  kx_array_view views[2];
  kx_motion_input in;
} input;

/* T frames of rotations named name, as float32 or (f8) float64. */
static void input_init(input *x, const char *name, int T, int f8) {
  memset(x, 0, sizeof *x);
  const size_t n = (size_t)T * J30 * 9;
  float *r = random_rots((size_t)T * J30);
  if (f8) {
    double *d = malloc(n * sizeof *d);
    assert_non_null(d);
    for (size_t i = 0; i < n; i++) d[i] = r[i];
    free(r);
    x->rot = d;
  } else {
    x->rot = r;
  }
  for (int i = 0; i < T * 3; i++) x->root[i] = (float)(0.01 * i);
  memcpy(x->rot_shape, (uint64_t[]){(uint64_t)T, J30, 3, 3}, sizeof x->rot_shape);
  memcpy(x->root_shape, (uint64_t[]){(uint64_t)T, 3}, sizeof x->root_shape);
  x->views[0] = (kx_array_view){name, f8 ? KX_DT_F8 : KX_DT_F4, 4, x->rot_shape, x->rot};
  x->views[1] = (kx_array_view){"root_positions", KX_DT_F4, 2, x->root_shape, x->root};
  x->in = (kx_motion_input){.skeleton = KX_SKEL_SOMA30,
                            .T = T,
                            .fps = 30.0,
                            .n_arrays = 2,
                            .arrays = x->views,
                            .bvh_from_globals = 1};
}

static void same_motion(const kx_motion *a, const kx_motion *b) {
  assert_int_equal(a->T, b->T);
  assert_int_equal(a->J, b->J);
  const size_t rot = (size_t)a->T * a->J * 9 * sizeof(float);
  assert_memory_equal(a->local_rot_mats, b->local_rot_mats, rot);
  assert_memory_equal(a->global_rot_mats, b->global_rot_mats, rot);
  assert_memory_equal(a->posed_joints, b->posed_joints, (size_t)a->T * a->J * 3 * sizeof(float));
  assert_memory_equal(a->root_positions, b->root_positions, (size_t)a->T * 3 * sizeof(float));
  assert_true((a->kimodo_local == NULL) == (b->kimodo_local == NULL));
  if (a->kimodo_local != NULL)
    assert_memory_equal(a->kimodo_local, b->kimodo_local, rot);
}

static void test_same_bits(void **state) {
  (void)state;
  static const char *const names[] = {"global_rot_mats", "local_rot_mats", "global_rot_mats"};
  for (int k = 0; k < 3; k++) {
    input x;
    input_init(&x, names[k], T_LONG, k == 2);
    kx_motion one, par;
    kx_error err;
    kx_error_clear(&err);
    assert_int_equal(kx_motion_build(&x.in, &one, &err), 0);
    par_calls = par_chunks = 0;
    if (kx_motion_build_par(&x.in, threads_par, NULL, &par, &err) != 0)
      fail_msg("%s", err.message);
    /* the frames in 4 chunks, and with AVX the <f4 rotation check in 2 */
    assert_true(par_calls >= 1);
    assert_true(par_chunks == 4 || par_chunks == 6);
    assert_int_equal(par.J, 77);
    same_motion(&one, &par);
    kx_motion_free(&one);
    kx_motion_free(&par);
    free(x.rot);
  }
}

static void test_short_is_one_chunk(void **state) {
  (void)state;
  input x;
  input_init(&x, "global_rot_mats", 20, 0);
  kx_motion one, par;
  kx_error err;
  kx_error_clear(&err);
  assert_int_equal(kx_motion_build(&x.in, &one, &err), 0);
  par_calls = 0;
  assert_int_equal(kx_motion_build_par(&x.in, threads_par, NULL, &par, &err), 0);
  assert_int_equal(par_calls, 0);
  same_motion(&one, &par);
  kx_motion_free(&one);
  kx_motion_free(&par);
  free(x.rot);
}

/* Bad matrices in both halves of the rotation check (frames 41 and 55; with a,
 * frame 10 too): the first one is named, whichever chunk finds its own first. */
static void test_bad_value_named(void **state) {
  (void)state;
  static const int frames[2][3] = {{41, 55, -1}, {55, 10, 41}};
  static const char *const named[2] = {"frame 41, joint 5", "frame 10, joint 5"};
  for (int k = 0; k < 2; k++) {
    input x;
    input_init(&x, "global_rot_mats", T_LONG, 0);
    for (int b = 0; b < 3 && frames[k][b] >= 0; b++)
      ((float *)x.rot)[((size_t)frames[k][b] * J30 + 5) * 9 + 2] = b == 0 ? NAN : 1.5f;
    kx_motion m;
    kx_error err;
    kx_error_clear(&err);
    assert_int_equal(kx_motion_build_par(&x.in, threads_par, NULL, &m, &err), -1);
    assert_int_equal(err.code, KX_E_BAD_VALUES);
    if (strstr(err.message, named[k]) == NULL)
      fail_msg("%s", err.message);
    free(x.rot);
  }
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_same_bits),
      cmocka_unit_test(test_short_is_one_chunk),
      cmocka_unit_test(test_bad_value_named),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
