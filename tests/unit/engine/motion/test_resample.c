/* Resampling (resample.h): Kimodo's frame counts, the stride case taking source frames
 * exactly, linear roots and slerped rotations with known values, the slerp's fallback where
 * Kimodo's divides by its 1e-8 floor (no NaN, unit quaternions), and refused rates. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "motion/motion.h"
#include "motion/prepare.h"
#include "motion/resample.h"
#include "motion/rotation.h"

static void test_frame_counts(void **state) {
  (void)state;
  assert_int_equal(kx_resample_frames(150, 30, 15), 75);
  assert_int_equal(kx_resample_frames(151, 30, 15), 76);  /* stride: ceil(T / 2) */
  assert_int_equal(kx_resample_frames(150, 30, 24), 120); /* round(T * 24 / 30) */
  assert_int_equal(kx_resample_frames(152, 30, 24), 122); /* 121.6 */
  assert_int_equal(kx_resample_frames(150, 30, 60), 300);
  assert_int_equal(kx_resample_frames(7, 30, 10), 3); /* every third */
  assert_int_equal(kx_resample_frames(1, 30, 15), 1);
  assert_int_equal(kx_resample_frames(2, 60, 1), 1); /* never 0 */
}

static double qnorm(const double q[4]) {
  return sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
}

static void test_slerp(void **state) {
  (void)state;
  const double id[4] = {1, 0, 0, 0};
  const double z90[4] = {cos(M_PI / 4), 0, 0, sin(M_PI / 4)};
  double q[4];
  kx_quat_slerp(id, z90, 0.5, q); /* 45 degrees about z */
  assert_float_equal(q[0], cos(M_PI / 8), 1e-12);
  assert_float_equal(q[3], sin(M_PI / 8), 1e-12);
  /* shortest arc: -z90 is the same rotation */
  const double nz90[4] = {-z90[0], 0, 0, -z90[3]};
  kx_quat_slerp(id, nz90, 0.5, q);
  assert_float_equal(fabs(q[3]), sin(M_PI / 8), 1e-12);
  assert_float_equal(fabs(q[0]), cos(M_PI / 8), 1e-12);
  /* equal and nearly equal quaternions (float32 rounds their dot to 1): Kimodo's slerp gives
   * a zero quaternion there; ours a unit one between them */
  const float a = 0.70710677f;
  const double qa[4] = {a, 0, a, 0}, qb[4] = {a, 1e-9, a, 0};
  for (double t = 0; t <= 1.0; t += 0.25) {
    kx_quat_slerp(qa, qa, t, q);
    assert_float_equal(qnorm(q), 1.0, 1e-12);
    kx_quat_slerp(qa, qb, t, q);
    assert_false(isnan(q[0]) || isnan(q[1]) || isnan(q[2]) || isnan(q[3]));
    assert_float_equal(qnorm(q), 1.0, 1e-12);
    assert_float_equal(q[2], qa[2] / qnorm(qa), 1e-7);
  }
}

/* A G1 motion: joint 1 turning about y by 2 degrees a frame, the root on a line. */
static void make_motion(int T, kx_motion *m) {
  const int J = kx_skel_joints(KX_SKEL_G1SKEL34);
  float *local = calloc((size_t)T * J * 9, sizeof *local),
        *root = calloc((size_t)T * 3, sizeof *root);
  for (int t = 0; t < T; t++) {
    for (int j = 0; j < J; j++)
      for (int d = 0; d < 3; d++) local[((size_t)t * J + j) * 9 + d * 4] = 1.0f;
    const double th = t * 2.0 * M_PI / 180.0;
    float *r = local + ((size_t)t * J + 1) * 9;
    r[0] = (float)cos(th), r[2] = (float)sin(th), r[6] = (float)-sin(th), r[8] = (float)cos(th);
    root[t * 3 + 0] = 0.1f * t, root[t * 3 + 1] = 0.8f, root[t * 3 + 2] = -0.05f * t;
  }
  const uint64_t ls[] = {(uint64_t)T, (uint64_t)J, 3, 3}, rs[] = {(uint64_t)T, 3};
  kx_array_view v[] = {{"local_rot_mats", KX_DT_F4, 4, ls, local},
                       {"root_positions", KX_DT_F4, 2, rs, root}};
  kx_motion_input in = {
      .skeleton = KX_SKEL_G1SKEL34, .T = T, .fps = 30.0, .n_arrays = 2, .arrays = v};
  kx_error err;
  if (kx_motion_build(&in, m, &err) != 0)
    fail_msg("build: %s", err.message);
  free(local);
  free(root);
}

static void test_stride_takes_frames(void **state) {
  (void)state;
  kx_motion src, m;
  make_motion(31, &src);
  make_motion(31, &m);
  kx_error err;
  assert_int_equal(kx_motion_resample(&m, 15.0, &err), 0);
  assert_int_equal(m.T, 16);
  assert_true(m.fps == 15.0);
  const size_t J = (size_t)m.J;
  for (int k = 0; k < m.T; k++) {
    assert_memory_equal(m.posed_joints + k * J * 3, src.posed_joints + 2 * k * J * 3,
                        J * 3 * sizeof(float));
    assert_memory_equal(m.root_positions + k * 3, src.root_positions + 2 * k * 3, 12);
  }
  assert_non_null(m.foot_contacts);
  assert_non_null(m.smooth_root_pos);
  kx_motion_free(&m);
  kx_motion_free(&src);
}

/* Without the derived fields (convert when no format writes them): the frames, globals and
 * positions are kx_motion_resample's, the derived fields absent; at the same rate a motion
 * the builder derived is kept as it is. */
static void test_prepare_underived(void **state) {
  (void)state;
  kx_motion a, b, c, d;
  make_motion(31, &a);
  make_motion(31, &b);
  make_motion(31, &c);
  make_motion(31, &d);
  kx_error err;
  const kx_prepare p60 = {.resample_fps = 60.0, .complete = 1, .underived = 1};
  assert_int_equal(kx_motion_resample(&a, 60.0, &err), 0);
  assert_int_equal(kx_motion_prepare(&b, &p60, &err), 0);
  assert_int_equal(b.T, a.T);
  const size_t J = (size_t)a.J, T = (size_t)a.T;
  assert_memory_equal(b.local_rot_mats, a.local_rot_mats, T * J * 9 * sizeof(float));
  assert_memory_equal(b.global_rot_mats, a.global_rot_mats, T * J * 9 * sizeof(float));
  assert_memory_equal(b.posed_joints, a.posed_joints, T * J * 3 * sizeof(float));
  assert_memory_equal(b.root_positions, a.root_positions, T * 3 * sizeof(float));
  assert_non_null(a.smooth_root_pos);
  assert_null(b.smooth_root_pos);
  assert_null(b.foot_contacts);
  assert_null(b.global_root_heading);
  const kx_prepare p30 = {.resample_fps = 30.0, .complete = 1, .underived = 1};
  assert_true(c.frames_derived);
  assert_int_equal(kx_motion_prepare(&c, &p30, &err), 0);
  assert_int_equal(c.T, 31);
  assert_memory_equal(c.global_rot_mats, d.global_rot_mats, 31 * J * 9 * sizeof(float));
  assert_memory_equal(c.posed_joints, d.posed_joints, 31 * J * 3 * sizeof(float));
  assert_null(c.smooth_root_pos);
  kx_motion_free(&a);
  kx_motion_free(&b);
  kx_motion_free(&c);
  kx_motion_free(&d);
}

static void test_interpolated_values(void **state) {
  (void)state;
  kx_motion m;
  make_motion(31, &m); /* 1 s at 30 Hz */
  kx_error err;
  assert_int_equal(kx_motion_resample(&m, 60.0, &err), 0);
  assert_int_equal(m.T, 62);
  const size_t J = (size_t)m.J;
  for (int k = 0; k < m.T; k++) {
    const double u = (double)k * 30 / 61; /* 62 frames evenly over [0, 30] */
    assert_float_equal(m.root_positions[k * 3 + 0], 0.1 * u, 1e-5);
    assert_float_equal(m.root_positions[k * 3 + 2], -0.05 * u, 1e-5);
    const float *r = m.local_rot_mats + ((size_t)k * J + 1) * 9; /* slerp of a steady turn */
    assert_float_equal(atan2(r[2], r[0]), u * 2.0 * M_PI / 180.0, 1e-5);
    for (size_t i = 0; i < J * 9; i++) assert_false(isnan(m.local_rot_mats[(size_t)k * J * 9 + i]));
  }
  kx_motion_free(&m);
}

static void test_refusals(void **state) {
  (void)state;
  kx_motion m;
  make_motion(4, &m);
  kx_error err;
  assert_int_equal(kx_motion_resample(&m, 0.0, &err), -1);
  assert_non_null(strstr(err.message, "fps: 0 is outside [0.001, 1000]"));
  assert_int_equal(kx_motion_resample(&m, NAN, &err), -1);
  assert_int_equal(kx_motion_resample(&m, 1e9, &err), -1);
  assert_non_null(strstr(err.message, "outside"));
  assert_int_equal(kx_motion_resample(&m, 1e-300, &err), -1); /* was a double-to-int overflow */
  assert_int_equal(kx_motion_resample(&m, 241, &err), -1);    /* from 30 Hz: over 8x */
  assert_non_null(strstr(err.message, "more than 8 times"));
  m.fps = 1e300; /* a source rate no builder takes */
  assert_int_equal(kx_motion_resample(&m, 30, &err), -1);
  assert_non_null(strstr(err.message, "source fps"));
  m.fps = 30;
  assert_int_equal(m.T, 4); /* left as it was */
  /* the frame rule never overflows, whatever the rates */
  assert_int_equal(kx_resample_frames(150, 1e-300, 1000), INT32_MAX);
  assert_int_equal(kx_resample_frames(150, 1000, 1e-300), 1);
  assert_int_equal(kx_resample_frames(150, 1e300, 1e-300), 1);
  kx_motion_free(&m);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_frame_counts),        cmocka_unit_test(test_slerp),
      cmocka_unit_test(test_stride_takes_frames), cmocka_unit_test(test_interpolated_values),
      cmocka_unit_test(test_prepare_underived),   cmocka_unit_test(test_refusals),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
