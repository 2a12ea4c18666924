/* Derived fields (derive.h) on hand-made motions with known answers: Kimodo's foot contact
 * rule at its thresholds, the heading angle, the root smoother's fixed points (a still root,
 * a straight line, y untouched) and its short-clip fallback, and complete's keep/replace. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "motion/derive.h"
#include "motion/simd.h"
#include "motion/skeleton.h"

/* posed [T,J,3] of the G1 skeleton, every joint at (0, 1, 0) but foot joint f */
static float *posed_with_foot(const kx_skeleton *s, int T, int f, const float *xyz_per_frame) {
  float *p = calloc((size_t)T * s->num_joints * 3, sizeof *p);
  for (int t = 0; t < T; t++)
    for (int j = 0; j < s->num_joints; j++) p[((size_t)t * s->num_joints + j) * 3 + 1] = 1.0f;
  for (int t = 0; t < T; t++)
    memcpy(p + ((size_t)t * s->num_joints + f) * 3, xyz_per_frame + 3 * t, 3 * sizeof(float));
  return p;
}

static void test_foot_contacts_thresholds(void **state) {
  (void)state;
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_G1SKEL34);
  const int la = kx_skeleton_joint(s, "left_ankle_roll_skel");
  assert_true(la >= 0);
  /* 30 Hz: 0.004 m/frame is 0.12 m/s (contact), 0.006 m/frame 0.18 m/s (none); y 0.05 low,
   * 0.2 high. Frames: slow low, slow low, fast low, slow high, (last: takes frame 3's v) */
  const float xyz[] = {0, 0.05f,  0,    0.004f, 0.05f,  0,    0.008f, 0.05f,
                       0, 0.014f, 0.2f, 0,      0.018f, 0.2f, 0};
  float *p = posed_with_foot(s, 5, la, xyz);
  uint8_t fc[5 * 4];
  kx_derive_foot_contacts(s, 5, 30.0, p, fc);
  /* frame 2 -> 3 also rises 0.15 m: fast */
  const uint8_t want_left_ankle[] = {1, 1, 0, 0, 0};
  for (int t = 0; t < 5; t++) {
    if (fc[t * 4 + 0] != want_left_ankle[t])
      fail_msg("frame %d: contact %d", t, fc[t * 4]);
    assert_int_equal(fc[t * 4 + 2], 0); /* right ankle at y = 1: never */
  }
  /* at 10 Hz the same steps are a third as fast: 0.06 m/frame -> frame 2 in contact */
  kx_derive_foot_contacts(s, 5, 10.0, p, fc);
  assert_int_equal(fc[1 * 4], 1);
  /* one frame has no velocity: contact from height alone */
  kx_derive_foot_contacts(s, 1, 30.0, p, fc);
  assert_int_equal(fc[0], 1);
  free(p);
}

static void test_heading(void **state) {
  (void)state;
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_SMPLX22);
  const int r = kx_skeleton_joint(s, "right_hip"), l = kx_skeleton_joint(s, "left_hip");
  float *p = calloc((size_t)2 * s->num_joints * 3, sizeof *p);
  /* frame 0: right hip at -x of the left (facing +z): angle 0; frame 1: right at +z: pi/2 */
  p[r * 3 + 0] = -0.1f;
  p[l * 3 + 0] = 0.1f;
  p[(s->num_joints + r) * 3 + 2] = 0.1f;
  float h[4];
  kx_derive_heading(s, 2, p, h);
  assert_float_equal(h[0], 1.0f, 1e-7);
  assert_float_equal(h[1], 0.0f, 1e-7);
  assert_float_equal(h[2], 0.0f, 1e-7);
  assert_float_equal(h[3], 1.0f, 1e-7);
  free(p);
}

static void test_smooth_root(void **state) {
  (void)state;
  enum { T = 90 };
  float root[T * 3], out[T * 3];
  kx_error err;
  for (int t = 0; t < T; t++) { /* a straight line in x/z, y bouncing */
    root[t * 3 + 0] = 0.02f * t;
    root[t * 3 + 1] = 0.9f + 0.05f * (float)sin(t);
    root[t * 3 + 2] = -0.01f * t + 1.0f;
  }
  assert_int_equal(kx_smooth_root(T, root, out, &err), 0);
  double dx = 0;
  for (int t = 0; t < T; t++) {
    assert_true(out[t * 3 + 1] == root[t * 3 + 1]); /* y kept exactly */
    dx = fmax(dx, fabs(out[t * 3 + 0] - root[t * 3 + 0]));
    dx = fmax(dx, fabs(out[t * 3 + 2] - root[t * 3 + 2]));
  }
  /* Kimodo's smoother keeps frames within its 0.06 m margin, then averages each with the
   * next (half a 0.02 m step) */
  if (dx > 0.06 + 0.01 + 1e-6)
    fail_msg("a straight line moved by %g m", dx);
  if (dx < 0.009)
    fail_msg("the final averaging step is missing (moved %g m)", dx);
  /* a zig-zag in x is smoothed: its amplitude shrinks */
  for (int t = 0; t < T; t++) root[t * 3 + 0] = (t % 2) ? 0.05f : -0.05f;
  assert_int_equal(kx_smooth_root(T, root, out, &err), 0);
  double amp = 0;
  for (int t = 10; t < T - 10; t++) amp = fmax(amp, fabs(out[t * 3 + 0]));
  if (!(amp < 0.025))
    fail_msg("zig-zag amplitude %g, want < 0.025", amp);
  /* too short for the smoother: the root itself, no NaN */
  for (int n = 1; n < KX_SMOOTH_MIN_FRAMES; n++) {
    assert_int_equal(kx_smooth_root(n, root, out, &err), 0);
    for (int k = 0; k < n * 3; k++) assert_true(out[k] == root[k]);
  }
}

/* The AVX projection (two points a vector) gives the scalar code's bits: random root paths
 * of every length class, jittered so that points fall inside and outside the margin. */
static void test_smooth_root_paths_agree(void **state) {
  (void)state;
  if (!kx_simd_avx())
    skip();
  enum { TMAX = 333 };
  float root[TMAX * 3], a[TMAX * 3], b[TMAX * 3];
  kx_error err;
  unsigned seed = 12345;
  int outside = 0;
  for (int c = 0; c < 60; c++) {
    const int T = KX_SMOOTH_MIN_FRAMES + (c * 37) % (TMAX - KX_SMOOTH_MIN_FRAMES);
    double px = 0, pz = 0, vx = 0.01, vz = -0.02;
    const double jitter = 0.03 * (c % 4);
    for (int t = 0; t < T; t++) {
      seed = seed * 1103515245u + 12345u;
      vx += ((seed >> 8) % 100 - 50) * 2e-4;
      vz += ((seed >> 16) % 100 - 50) * 2e-4;
      px += vx, pz += vz;
      root[t * 3 + 0] = (float)(px + jitter * (((seed >> 4) % 64) / 64.0 - 0.5));
      root[t * 3 + 1] = 0.9f;
      root[t * 3 + 2] = (float)(pz + jitter * (((seed >> 12) % 64) / 64.0 - 0.5));
    }
    kx_simd_force(KX_SIMD_SCALAR);
    assert_int_equal(kx_smooth_root(T, root, a, &err), 0);
    kx_simd_force(KX_SIMD_AUTO);
    assert_int_equal(kx_smooth_root(T, root, b, &err), 0);
    if (memcmp(a, b, sizeof(float) * 3 * (size_t)T) != 0)
      fail_msg("path %d (%d frames): the AVX projection's smooth_root_pos differs", c, T);
    for (int t = 0; t < T; t++) /* the margin was active somewhere: the smoother moved it */
      outside += fabs(a[t * 3] - root[t * 3]) > 0.05;
  }
  assert_true(outside > 0);
}

static void test_complete_keeps_given(void **state) {
  (void)state;
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_G1SKEL34);
  enum { T = 12 };
  const size_t J = (size_t)s->num_joints;
  kx_motion m = {.skel = s, .T = T, .J = (int)J, .fps = 30.0};
  m.local_rot_mats = calloc(T * J * 9, sizeof(float));
  m.global_rot_mats = calloc(T * J * 9, sizeof(float));
  m.posed_joints = calloc(T * J * 3, sizeof(float));
  m.root_positions = calloc(T * 3, sizeof(float));
  for (size_t k = 0; k < T * J; k++)
    for (int d = 0; d < 3; d++) m.local_rot_mats[k * 9 + d * 4] = 1.0f;
  m.foot_contacts = calloc(T * 4, 1);
  memset(m.foot_contacts, 1, T * 4);
  uint8_t *given = m.foot_contacts;
  kx_error err;
  assert_int_equal(kx_motion_complete(&m, 0, &err), 0);
  assert_ptr_equal(m.foot_contacts, given); /* kept */
  assert_non_null(m.smooth_root_pos);
  assert_non_null(m.global_root_heading);
  /* recompute: FK puts the feet at rest, not moving, below 0.1 m -> contacts from the rule */
  assert_int_equal(kx_motion_complete(&m, 1, &err), 0);
  uint8_t want[T * 4];
  kx_derive_foot_contacts(s, T, 30.0, m.posed_joints, want);
  assert_memory_equal(m.foot_contacts, want, sizeof want);
  kx_motion_free(&m);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_foot_contacts_thresholds),
      cmocka_unit_test(test_heading),
      cmocka_unit_test(test_smooth_root),
      cmocka_unit_test(test_smooth_root_paths_agree),
      cmocka_unit_test(test_complete_keeps_given),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
