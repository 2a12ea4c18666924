/* mjlab's time grid, resampling and velocities (g1_track.h): frame counts as numpy's
 * arange gives them, linear columns resampled exactly, the root quaternion slerped (and
 * never NaN for equal or opposite quaternions), np.gradient's differences (exact on
 * lines, one-sided at the ends), and a steady turn's angular velocity at every frame. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "motion/g1_track.h"

static void frame_counts(void **state) {
  (void)state;
  /* len(np.arange(0, (n - 1) / fps_in, 1 / fps_out)) */
  assert_true(kx_track_frames(150, 30, 50) == 249);
  assert_true(kx_track_frames(1200, 120, 50) == 500); /* a 10 s BONES-SEED clip */
  assert_true(kx_track_frames(31, 30, 50) == 50);     /* the end time itself is left out */
  assert_true(kx_track_frames(2, 30, 50) == 2);
  assert_true(kx_track_frames(300, 30, 30) == 299);
  assert_true(kx_track_frames(1, 30, 50) == 1); /* ours: one frame at rest */
  assert_true(kx_track_frames(0, 30, 50) == 0);
}

/* n rows: column c of row t is c + t·(c + 1); the root quaternion turns about z at w rad
 * per frame. */
static double *rows(int n, double w) {
  double *r = calloc((size_t)n * KX_G1_QPOS, sizeof(double));
  for (int t = 0; t < n; t++) {
    double *q = r + (size_t)t * KX_G1_QPOS;
    for (int c = 0; c < KX_G1_QPOS; c++) q[c] = c + t * (c + 1.0);
    q[3] = cos(0.5 * w * t), q[4] = 0, q[5] = 0, q[6] = sin(0.5 * w * t);
  }
  return r;
}

static void resample_lerps_and_slerps(void **state) {
  (void)state;
  const int n = 31, T = (int)kx_track_frames(n, 30, 50);
  double *in = rows(n, 0.05), *out = calloc((size_t)T * KX_G1_QPOS, sizeof(double));
  kx_track_resample(in, n, 30, 50, out, T);
  for (int i = 0; i < T; i++) {
    const double s = i * 0.6; /* source frames per output frame */
    const double *q = out + (size_t)i * KX_G1_QPOS;
    for (int c = 0; c < KX_G1_QPOS; c++)
      if (c < 3 || c >= 7)
        assert_true(fabs(q[c] - (c + s * (c + 1.0))) < 1e-9);
    assert_true(fabs(q[3] - cos(0.025 * s)) < 1e-12 && fabs(q[6] - sin(0.025 * s)) < 1e-12);
  }
  free(in);
  free(out);
}

static void slerp_never_nan(void **state) {
  (void)state;
  double in[2 * KX_G1_QPOS] = {0}, out[3 * KX_G1_QPOS];
  in[3] = 1, in[KX_G1_QPOS + 3] = -1; /* the same rotation with opposite signs */
  kx_track_resample(in, 2, 1, 2, out, 2);
  for (int i = 0; i < 2; i++) {
    const double *q = out + i * KX_G1_QPOS + 3;
    assert_true(fabs(fabs(q[0]) - 1) < 1e-12 && q[1] == 0 && q[2] == 0 && q[3] == 0);
  }
  double v[2 * KX_G1_QVEL];
  kx_track_velocity(out, 2, 2, v);
  for (int k = 0; k < 3; k++) assert_true(v[3 + k] == 0 && v[KX_G1_QVEL + 3 + k] == 0);
}

static void velocities_as_np_gradient(void **state) {
  (void)state;
  const int T = 6;
  const double fps = 50, w = 0.02; /* rad per frame */
  double *q = rows(T, w), v[6 * KX_G1_QVEL];
  for (int t = 0; t < T; t++) q[(size_t)t * KX_G1_QPOS + 8] = t * t; /* a parabola */
  kx_track_velocity(q, T, fps, v);
  for (int t = 0; t < T; t++) {
    const double *r = v + (size_t)t * KX_G1_QVEL;
    for (int c = 0; c < 3; c++) assert_true(fabs(r[c] - (c + 1.0) * fps) < 1e-9);
    assert_true(fabs(r[6] - 8.0 * fps) < 1e-9); /* column 7 */
    /* the parabola: 2t inside, the one-sided slopes at the ends */
    const double want = t == 0 ? 1.0 : t == T - 1 ? 2.0 * T - 3.0 : 2.0 * t;
    assert_true(fabs(r[7] - want * fps) < 1e-9);
    /* world angular velocity of a steady turn about z */
    assert_true(fabs(r[3]) < 1e-12 && fabs(r[4]) < 1e-12 && fabs(r[5] - w * fps) < 1e-9);
  }
  kx_track_velocity(q, 1, fps, v); /* one frame: at rest */
  for (int k = 0; k < KX_G1_QVEL; k++) assert_true(v[k] == 0);
  kx_track_velocity(q, 2, fps, v); /* two: one difference */
  assert_true(fabs(v[5] - w * fps) < 1e-9 && fabs(v[KX_G1_QVEL + 5] - w * fps) < 1e-9);
  free(q);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(frame_counts),
      cmocka_unit_test(resample_lerps_and_slerps),
      cmocka_unit_test(slerp_never_nan),
      cmocka_unit_test(velocities_as_np_gradient),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
