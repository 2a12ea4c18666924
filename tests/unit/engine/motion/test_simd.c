/* The engine's AVX loops against their scalar code (simd.h): global rotations from local
 * ones, FK positions, and the whole normalised motion (30 -> 77, FK) and its NPZ, the same bits with AVX
 * and with the scalar path forced, on every joint of every skeleton. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>
#include <math.h>

#include "export/formats.h"
#include "motion/motion.h"
#include "motion/rotation.h"
#include "motion/simd.h"
#include "export/sink.h"

#define T_FRAMES 37

/* T frames of random local rotations (every joint turning) on skeleton s. */
static float *random_locals(const kx_skeleton *s, int T, unsigned seed) {
  float *l = malloc(sizeof(float) * 9 * (size_t)T * (size_t)s->num_joints);
  assert_non_null(l);
  srand(seed);
  for (int i = 0; i < T * s->num_joints; i++) {
    double aa[3], m[9];
    for (int k = 0; k < 3; k++) aa[k] = 3.0 * ((double)rand() / RAND_MAX - 0.5);
    kx_axis_angle_to_mat3(aa, m);
    kx_mat3_to_f32(m, l + 9 * (size_t)i);
  }
  return l;
}

static void test_global_from_local_paths(void **state) {
  (void)state;
  print_message("vector path here: %s\n", kx_simd_path());
  for (int id = 0; id < KX_SKEL_COUNT; id++) {
    const kx_skeleton *s = kx_skeleton_get((kx_skel_id)id);
    if (s == NULL)
      continue;
    size_t n = (size_t)T_FRAMES * s->num_joints * 9;
    float *l = random_locals(s, T_FRAMES, 7u + (unsigned)id);
    float *a = malloc(n * sizeof *a), *b = malloc(n * sizeof *b);
    assert_true(a && b);
    kx_motion_global_from_local(s, T_FRAMES, l, a);
    kx_simd_force(KX_SIMD_SCALAR);
    kx_motion_global_from_local(s, T_FRAMES, l, b);
    kx_simd_force(KX_SIMD_AUTO);
    if (memcmp(a, b, n * sizeof *a) != 0)
      fail_msg("%s: the paths differ", s->name);
    /* and the result is G: the root's is its local, a child's is G[parent]·L */
    double want[9], gp[9], lj[9];
    int j = s->num_joints - 1, p = s->parents[j];
    kx_mat3_from_f32(b + (size_t)p * 9, gp);
    kx_mat3_from_f32(l + (size_t)j * 9, lj);
    kx_mat3_mul(gp, lj, want);
    for (int k = 0; k < 9; k++) assert_true(fabs(b[(size_t)j * 9 + k] - want[k]) < 1e-6);
    free(l), free(a), free(b);
  }
}

/* FK positions from random globals, with the root's positions given and without. */
static void test_fk_paths(void **state) {
  (void)state;
  for (int id = 0; id < KX_SKEL_COUNT; id++) {
    const kx_skeleton *s = kx_skeleton_get((kx_skel_id)id);
    if (s == NULL)
      continue;
    const size_t n = (size_t)T_FRAMES * s->num_joints * 3;
    float *g = random_locals(s, T_FRAMES, 91u + (unsigned)id), root[T_FRAMES * 3];
    for (int i = 0; i < T_FRAMES * 3; i++) root[i] = (float)rand() / (float)RAND_MAX * 4.0f - 2.0f;
    float *a = malloc(n * sizeof *a), *b = malloc(n * sizeof *b);
    assert_true(a && b);
    for (int with_root = 0; with_root < 2; with_root++) {
      kx_motion_fk(s, T_FRAMES, g, with_root ? root : NULL, a);
      kx_simd_force(KX_SIMD_SCALAR);
      kx_motion_fk(s, T_FRAMES, g, with_root ? root : NULL, b);
      kx_simd_force(KX_SIMD_AUTO);
      if (memcmp(a, b, n * sizeof *a) != 0)
        fail_msg("%s (root %d): the FK paths differ", s->name, with_root);
    }
    free(g), free(a), free(b);
  }
}

/* The rotation check's verdicts on both paths, on matrices near the tolerance: a rotation
 * scaled by 1 + e (RᵀR's diagonal off by ~2e, the determinant by ~3e) for e around the
 * limits, with an entry skewed instead, NaN or infinite, placed at a random frame and joint
 * of otherwise good rotations: accepted or refused alike, and the same value named. The
 * data starts one float into its buffer (payload arrays need not be aligned). */
static void test_rotation_check_paths(void **state) {
  (void)state;
  const kx_skeleton *s30 = kx_skeleton_get(KX_SKEL_SOMA30);
  const int T = 3, n = T * 30;
  float *l = random_locals(s30, T, 5u), *buf = malloc((size_t)(n * 9 + 1) * sizeof(float));
  assert_true(l && buf);
  const uint64_t shape[4] = {(uint64_t)T, 30, 3, 3};
  kx_array_view a = {"global_rot_mats", KX_DT_F4, 4, shape, buf + 1};
  kx_motion_input in = {
      .skeleton = KX_SKEL_SOMA30, .T = T, .fps = 30.0, .n_arrays = 1, .arrays = &a};
  int refused = 0;
  for (int c = 0; c < 3000; c++) {
    memcpy(buf + 1, l, (size_t)n * 9 * sizeof(float));
    float *r = buf + 1 + 9 * (rand() % n);
    const double e = (c % 3 == 0 ? 3.3e-4 : 5.0e-4) * (0.99 + 0.02 * rand() / RAND_MAX);
    if (c % 7 == 0)
      r[rand() % 9] += (float)(2.0 * e); /* one entry off */
    else
      for (int k = 0; k < 9; k++) r[k] = (float)(r[k] * (1.0 + e));
    if (c % 101 == 0)
      r[rand() % 9] = c % 202 ? NAN : INFINITY;
    kx_motion mv, ms;
    kx_error ev = {0}, es = {0};
    const int rv = kx_motion_build(&in, &mv, &ev);
    kx_simd_force(KX_SIMD_SCALAR);
    const int rs = kx_motion_build(&in, &ms, &es);
    kx_simd_force(KX_SIMD_AUTO);
    if (rv != rs || strcmp(ev.message, es.message) != 0)
      fail_msg("case %d: %s (%d) against the scalar path's %s (%d)", c, ev.message, rv, es.message,
               rs);
    refused += rv != 0;
    if (rv == 0)
      kx_motion_free(&mv), kx_motion_free(&ms);
  }
  print_message("rotation check: %d of 3000 refused on both paths\n", refused);
  assert_true(refused > 300 && refused < 2700); /* both verdicts were exercised */
  free(l);
  free(buf);
}

/* somaskel30 from its globals only (what Kimodo's NPZ holds): the 77-joint locals, Kimodo's
 * float32 locals, globals and positions the same on both paths. */
static void test_soma30_from_globals_paths(void **state) {
  (void)state;
  const kx_skeleton *s30 = kx_skeleton_get(KX_SKEL_SOMA30);
  float *l = random_locals(s30, T_FRAMES, 23u);
  float *g = malloc(sizeof(float) * 9 * T_FRAMES * 30);
  assert_non_null(g);
  kx_motion_global_from_local(s30, T_FRAMES, l, g);
  const uint64_t shape[4] = {T_FRAMES, 30, 3, 3};
  kx_array_view a = {"global_rot_mats", KX_DT_F4, 4, shape, g};
  kx_motion_input in = {
      .skeleton = KX_SKEL_SOMA30, .T = T_FRAMES, .fps = 30.0, .n_arrays = 1, .arrays = &a};
  kx_motion mv, ms;
  kx_error err;
  assert_int_equal(kx_motion_build(&in, &mv, &err), 0);
  kx_simd_force(KX_SIMD_SCALAR);
  assert_int_equal(kx_motion_build(&in, &ms, &err), 0);
  kx_simd_force(KX_SIMD_AUTO);
  const size_t nrot = (size_t)T_FRAMES * 77 * 9;
  assert_non_null(mv.kimodo_local);
  assert_non_null(ms.kimodo_local);
  assert_memory_equal(mv.local_rot_mats, ms.local_rot_mats, nrot * sizeof(float));
  assert_memory_equal(mv.kimodo_local, ms.kimodo_local, nrot * sizeof(float));
  assert_memory_equal(mv.global_rot_mats, ms.global_rot_mats, nrot * sizeof(float));
  assert_memory_equal(mv.posed_joints, ms.posed_joints, nrot / 3 * sizeof(float));
  kx_motion_free(&mv);
  kx_motion_free(&ms);
  free(l);
  free(g);
}

/* somaskel30 in, its NPZ (77 joints: locals, globals, FK positions) out, on both paths. */
static void npz_of(const kx_motion *m, kx_mem_sink *ms) {
  kx_mem_sink_init(ms);
  kx_option_set o;
  kx_options_init(&o);
  kx_error err;
  if (kx_export_npz(m, &o, &ms->base, &err) != 0)
    fail_msg("npz: %s", err.message);
}

static void test_motion_and_npz_paths(void **state) {
  (void)state;
  const kx_skeleton *s30 = kx_skeleton_get(KX_SKEL_SOMA30);
  float *l = random_locals(s30, T_FRAMES, 11u);
  const uint64_t shape[4] = {T_FRAMES, 30, 3, 3};
  kx_array_view a = {"local_rot_mats", KX_DT_F4, 4, shape, l};
  kx_motion_input in = {
      .skeleton = KX_SKEL_SOMA30, .T = T_FRAMES, .fps = 30.0, .n_arrays = 1, .arrays = &a};
  kx_motion mv, ms;
  kx_error err;
  assert_int_equal(kx_motion_build(&in, &mv, &err), 0);
  kx_simd_force(KX_SIMD_SCALAR);
  assert_int_equal(kx_motion_build(&in, &ms, &err), 0);
  kx_simd_force(KX_SIMD_AUTO);
  size_t nrot = (size_t)T_FRAMES * 77 * 9;
  assert_memory_equal(mv.global_rot_mats, ms.global_rot_mats, nrot * sizeof(float));
  assert_memory_equal(mv.posed_joints, ms.posed_joints, nrot / 3 * sizeof(float));
  kx_mem_sink zv, zs;
  npz_of(&mv, &zv);
  npz_of(&ms, &zs);
  assert_int_equal(zv.len, zs.len);
  assert_memory_equal(zv.data, zs.data, zv.len);
  kx_mem_sink_release(&zv);
  kx_mem_sink_release(&zs);
  kx_motion_free(&mv);
  kx_motion_free(&ms);
  free(l);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_global_from_local_paths),
      cmocka_unit_test(test_fk_paths),
      cmocka_unit_test(test_rotation_check_paths),
      cmocka_unit_test(test_soma30_from_globals_paths),
      cmocka_unit_test(test_motion_and_npz_paths),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
