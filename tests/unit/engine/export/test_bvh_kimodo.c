/* kx_bvh_kimodo_locals_block (frames in vector lanes, AVX or the baseline build) against
 * kx_bvh_kimodo_locals (one frame at a time, scalar): the same bits for every frame, with and
 * without the T-pose offsets, from the globals or the locals, blocks cut short at the end;
 * and the Euler angles' AVX path against the scalar one. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "export/bvh_kimodo.h"
#include "motion/simd.h"
#include "motion/skeleton.h"
#include "randrot.h"

#define T_FRAMES 21 /* two full blocks of 8 and one of 5 */

static void check_chain(int from_globals, int with_s, int with_global) {
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_SOMA77);
  assert_non_null(s);
  const int J = s->num_joints;
  const size_t row = (size_t)J * 9;
  float *local = random_rots((size_t)T_FRAMES * J), *global = random_rots((size_t)T_FRAMES * J);
  const kx_bvh_kimodo k = {.J = J,
                           .parents = s->parents,
                           .S = with_s ? s->t_pose_global_offsets : NULL,
                           .from_globals = from_globals,
                           .local = local,
                           .global = with_global ? global : NULL};
  float *work = malloc(2 * row * sizeof(float)), *want = malloc(row * sizeof(float));
  float *got = malloc(KX_BVH_KIMODO_LANES * row * sizeof(float));
  float *zyx = malloc(KX_BVH_KIMODO_LANES * (size_t)J * 3 * sizeof(float));
  float *zyx_want = malloc((size_t)J * 3 * sizeof(float));
  float *zyx_frames = malloc(KX_BVH_KIMODO_LANES * (size_t)J * 3 * sizeof(float));
  void *lanes = aligned_alloc(64, kx_bvh_kimodo_block_work(J));
  assert_true(work && want && got && zyx && zyx_want && zyx_frames && lanes);
  const kx_simd_mode mode = kx_simd_forced();
  for (int t0 = 0; t0 < T_FRAMES; t0 += KX_BVH_KIMODO_LANES) {
    const int n = T_FRAMES - t0 < KX_BVH_KIMODO_LANES ? T_FRAMES - t0 : KX_BVH_KIMODO_LANES;
    const int angles = kx_bvh_kimodo_locals_block(&k, t0, n, lanes, got, zyx);
    assert_int_equal(angles, kx_simd_avx512() ? 2 : kx_simd_avx());
    if (angles == 2) /* [J·3][lanes] -> [n][J][3] */
      for (int i = 0; i < n; i++)
        for (int a = 0; a < J * 3; a++)
          zyx_frames[(size_t)i * J * 3 + a] = zyx[(size_t)a * KX_BVH_KIMODO_LANES + i];
    else if (angles)
      memcpy(zyx_frames, zyx, (size_t)n * J * 3 * sizeof(float));
    for (int i = 0; i < n; i++) {
      kx_bvh_kimodo_locals(&k, t0 + i, work, want);
      if (memcmp(want, got + (size_t)i * row, row * sizeof(float)) != 0)
        fail_msg("frame %d (from_globals %d, S %d, global %d, %s): block differs", t0 + i,
                 from_globals, with_s, with_global, kx_simd_path());
      if (!angles)
        continue;
      kx_simd_force(KX_SIMD_SCALAR); /* the reference: the scalar angles of the scalar chain */
      kx_bvh_kimodo_euler(want, J, zyx_want);
      kx_simd_force(mode);
      if (memcmp(zyx_want, zyx_frames + (size_t)i * J * 3, (size_t)J * 3 * sizeof(float)) != 0)
        fail_msg("frame %d (from_globals %d, S %d, global %d): the block's angles differ", t0 + i,
                 from_globals, with_s, with_global);
    }
  }
  free(zyx);
  free(zyx_want);
  free(zyx_frames);
  free(local);
  free(global);
  free(work);
  free(want);
  free(got);
  free(lanes);
}

static void run_all(void) {
  for (int fg = 0; fg < 2; fg++)
    for (int ws = 0; ws < 2; ws++)
      for (int wg = 0; wg < 1 + fg; wg++) check_chain(fg, ws, wg);
}

static void test_block_is_scalar_chain(void **state) {
  (void)state;
  run_all();
}

static void test_block_is_scalar_chain_avx_only(void **state) {
  (void)state;
  kx_simd_force(KX_SIMD_AVX); /* 8 frames a step, as CPUs without AVX-512 */
  run_all();
  kx_simd_force(KX_SIMD_AUTO);
}

static void test_block_is_scalar_chain_without_avx(void **state) {
  (void)state;
  kx_simd_force(KX_SIMD_SSE2);
  run_all();
  kx_simd_force(KX_SIMD_AUTO);
}

/* kx_bvh_kimodo_lines on the AVX-512 path (16x16 transposes) and the plain loop against its
 * definition: every count to 40 (whole steps and tails) and a 77-joint line. */
static void test_lines_paths(void **state) {
  (void)state;
  enum { R = 3 * 77 + 3, STRIDE = 240 };
  float *rows = malloc(R * KX_BVH_KIMODO_LANES * sizeof(float));
  float *lines = malloc(KX_BVH_KIMODO_LANES * STRIDE * sizeof(float));
  int idx[R];
  assert_true(rows && lines);
  for (int i = 0; i < R * KX_BVH_KIMODO_LANES; i++) rows[i] = (float)i * 0.5f - 7.0f;
  for (int i = 0; i < R; i++) idx[i] = (i * 37 + 11) % R; /* every row, out of order */
  for (int mode = 0; mode < 2; mode++) {
    kx_simd_force(mode ? KX_SIMD_AVX : KX_SIMD_AUTO);
    for (int count = 1; count <= R; count = count < 40 ? count + 1 : count < R ? R : R + 1) {
      kx_bvh_kimodo_lines(rows, idx, count, lines, STRIDE);
      for (int l = 0; l < KX_BVH_KIMODO_LANES; l++)
        for (int i = 0; i < count; i++)
          if (lines[l * STRIDE + i] != rows[idx[i] * KX_BVH_KIMODO_LANES + l])
            fail_msg("%s: count %d, lane %d, number %d", kx_simd_path(), count, l, i);
    }
  }
  kx_simd_force(KX_SIMD_AUTO);
  free(rows);
  free(lines);
}

/* kx_bvh_kimodo_euler with AVX (8 rotations a step, the quaternion case chosen by masks)
 * against the scalar code: random rotations, and the ones where the cases tie or entries
 * are zero (identity, half turns about each axis and the diagonals, Y at ±90°). */
static void test_euler_paths(void **state) {
  (void)state;
  enum { N = 4000 + 37 };
  float *r = random_rots(N);
  static const float special[][9] = {
      {1, 0, 0, 0, 1, 0, 0, 0, 1},          {1, 0, 0, 0, -1, 0, 0, 0, -1},
      {-1, 0, 0, 0, 1, 0, 0, 0, -1},        {-1, 0, 0, 0, -1, 0, 0, 0, 1},
      {0, 0, 1, 0, 1, 0, -1, 0, 0},         {0, 0, -1, 0, 1, 0, 1, 0, 0},
      {0, 1, 0, 1, 0, 0, 0, 0, -1},         {0, -1, 0, 1, 0, 0, 0, 0, 1},
      {-0.0f, 0, 1, 0, 1, -0.0f, -1, 0, 0}, {0, 0, 1, 1, 0, 0, 0, 1, 0},
      {0, 1, 0, 0, 0, 1, 1, 0, 0},
  };
  const int ns = (int)(sizeof special / sizeof special[0]);
  for (int i = 0; i < ns; i++) memcpy(r + 9 * (size_t)(100 + 3 * i), special[i], sizeof special[i]);
  float *a = malloc(N * 3 * sizeof(float)), *b = malloc(N * 3 * sizeof(float));
  assert_true(a && b);
  for (int n = 1; n <= N; n = n < 20 ? n + 1 : n * 3) {
    kx_bvh_kimodo_euler(r, n, a);
    kx_simd_force(KX_SIMD_SCALAR);
    kx_bvh_kimodo_euler(r, n, b);
    kx_simd_force(KX_SIMD_AUTO);
    for (int i = 0; i < 3 * n; i++)
      if (memcmp(&a[i], &b[i], sizeof(float)) != 0)
        fail_msg("n %d, rotation %d, angle %d: %a (%s) against %a (scalar)", n, i / 3, i % 3,
                 (double)a[i], kx_simd_path(), (double)b[i]);
  }
  free(r);
  free(a);
  free(b);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_block_is_scalar_chain),
      cmocka_unit_test(test_block_is_scalar_chain_avx_only),
      cmocka_unit_test(test_block_is_scalar_chain_without_avx),
      cmocka_unit_test(test_euler_paths),
      cmocka_unit_test(test_lines_paths),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
