/* kinematics.c: the hierarchy helpers on float32 [T,J,3,3] arrays: global from local and
 * back on every skeleton, forward kinematics from a given or the neutral root. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "motion/motion.h"
#include "motion/rotation.h"
#include "randrot.h"

static void test_global_local_round_trip(void **state) {
  (void)state;
  for (kx_skel_id id = 0; id < KX_SKEL_COUNT; id++) {
    const kx_skeleton *s = kx_skeleton_get(id);
    const int T = 3, J = s->num_joints;
    float *local = random_rots((size_t)T * J);
    float *global = malloc((size_t)T * J * 9 * sizeof(float));
    float *back = malloc((size_t)T * J * 9 * sizeof(float));
    kx_motion_global_from_local(s, T, local, global);
    /* definition, checked joint by joint in double */
    for (int t = 0; t < T; t++)
      for (int j = 0; j < J; j++) {
        double gp[9], l[9], ref[9], got[9];
        kx_mat3_from_f32(local + ((size_t)t * J + j) * 9, l);
        kx_mat3_from_f32(global + ((size_t)t * J + j) * 9, got);
        if (s->parents[j] < 0) {
          memcpy(ref, l, sizeof ref);
        } else {
          kx_mat3_from_f32(global + ((size_t)t * J + s->parents[j]) * 9, gp);
          kx_mat3_mul(gp, l, ref);
        }
        for (int c = 0; c < 9; c++) assert_true(fabs(ref[c] - got[c]) < 2e-6);
      }
    kx_motion_local_from_global(s, T, global, back);
    double d = max_diff_f32(local, back, (size_t)T * J * 9);
    assert_true(d < 1e-5);
    /* root: G = L exactly */
    assert_memory_equal(global, local, 9 * sizeof(float));
    free(local);
    free(global);
    free(back);
  }
}

static void test_fk(void **state) {
  (void)state;
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_G1SKEL34);
  const int J = s->num_joints, T = 2;
  float *g = calloc((size_t)T * J * 9, sizeof(float));
  float *p = malloc((size_t)T * J * 3 * sizeof(float));
  float root[6] = {1, 2, 3, -0.5f, 0.25f, 0};
  for (int t = 0; t < T; t++)
    for (int j = 0; j < J; j++)
      for (int c = 0; c < 3; c++) g[((size_t)t * J + j) * 9 + c * 4] = 1;
  /* frame 1: the whole body rotated 90 degrees about y */
  double ry[9] = {0, 0, 1, 0, 1, 0, -1, 0, 0};
  for (int j = 0; j < J; j++) kx_mat3_to_f32(ry, g + ((size_t)J + j) * 9);
  kx_motion_fk(s, T, g, root, p);
  for (int j = 0; j < J; j++) {
    for (int c = 0; c < 3; c++) {
      double want = root[c] + s->neutral_joints[j][c] - s->neutral_joints[0][c];
      assert_true(fabs(p[(size_t)j * 3 + c] - want) < 1e-6);
    }
    double off[3], d[3];
    for (int c = 0; c < 3; c++) off[c] = s->neutral_joints[j][c] - s->neutral_joints[0][c];
    kx_mat3_vec(ry, off, d);
    for (int c = 0; c < 3; c++)
      assert_true(fabs(p[((size_t)J + j) * 3 + c] - (root[3 + c] + d[c])) < 1e-6);
  }
  /* root NULL: the neutral root */
  const kx_skeleton *sx = kx_skeleton_get(KX_SKEL_SMPLX22);
  float *g2 = calloc((size_t)22 * 9, sizeof(float));
  float p2[22 * 3];
  for (int j = 0; j < 22; j++)
    for (int c = 0; c < 3; c++) g2[(size_t)j * 9 + c * 4] = 1;
  kx_motion_fk(sx, 1, g2, NULL, p2);
  for (int j = 0; j < 22; j++)
    for (int c = 0; c < 3; c++) assert_true(fabs(p2[j * 3 + c] - sx->neutral_joints[j][c]) < 1e-6);
  free(g);
  free(p);
  free(g2);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_global_local_round_trip),
      cmocka_unit_test(test_fk),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
