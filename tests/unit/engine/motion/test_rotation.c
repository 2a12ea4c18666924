/* Rotation maths: round trips quat / axis-angle / Euler, incl. 0, 180 degrees and gimbal. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include <cmocka.h>

#include "motion/rotation.h"

/* Small deterministic generator so failures reproduce. */
static uint64_t rng_state = 0x9e3779b97f4a7c15ull;
static double rnd(void) { /* [0, 1) */
  rng_state ^= rng_state << 13;
  rng_state ^= rng_state >> 7;
  rng_state ^= rng_state << 17;
  return (double)(rng_state >> 11) / 9007199254740992.0;
}

static void random_rotation(double m[9]) {
  /* uniform unit quaternion (Shoemake) */
  double u1 = rnd(), u2 = rnd() * 2 * M_PI, u3 = rnd() * 2 * M_PI;
  double q[4] = {sqrt(u1) * cos(u3), sqrt(1 - u1) * sin(u2), sqrt(1 - u1) * cos(u2),
                 sqrt(u1) * sin(u3)};
  kx_quat_to_mat3(q, m);
}

static double max_abs_diff(const double *a, const double *b, int n) {
  double w = 0;
  for (int i = 0; i < n; i++) w = fmax(w, fabs(a[i] - b[i]));
  return w;
}

static void axis_rot(int axis, double angle, double m[9]) {
  double aa[3] = {0, 0, 0};
  aa[axis] = angle;
  kx_axis_angle_to_mat3(aa, m);
}

static void test_mul_transpose_det(void **state) {
  (void)state;
  double a[9] = {1, 2, 3, 4, 5, 6, 7, 8, 10};
  double b[9] = {0, 1, 0, -1, 0, 0, 0, 0, 1};
  double ab[9], atb[9], abt[9], at[9], ref[9];
  kx_mat3_mul(a, b, ab);
  double expect_ab[9] = {-2, 1, 3, -5, 4, 6, -8, 7, 10};
  assert_true(max_abs_diff(ab, expect_ab, 9) == 0.0);
  kx_mat3_transpose(a, at);
  kx_mat3_mul(at, b, ref);
  kx_mat3_mul_tn(a, b, atb);
  assert_true(max_abs_diff(atb, ref, 9) < 1e-15);
  double bt[9];
  kx_mat3_transpose(b, bt);
  kx_mat3_mul(a, bt, ref);
  kx_mat3_mul_nt(a, b, abt);
  assert_true(max_abs_diff(abt, ref, 9) < 1e-15);
  assert_true(fabs(kx_mat3_det(a) - (-3.0)) < 1e-12);
  double v[3] = {1, 0, -1}, out[3];
  kx_mat3_vec(a, v, out);
  assert_true(out[0] == -2 && out[1] == -2 && out[2] == -3);
  /* in-place multiply */
  double c[9];
  memcpy(c, a, sizeof c);
  kx_mat3_mul(c, b, c);
  assert_true(max_abs_diff(c, expect_ab, 9) == 0.0);
}

static void test_f32_conversion(void **state) {
  (void)state;
  float f[9] = {1.5f, -2.25f, 0.1f, 0, 0, 0, 0, 0, 1};
  double d[9];
  float back[9];
  kx_mat3_from_f32(f, d);
  assert_true(d[2] == (double)0.1f);
  kx_mat3_to_f32(d, back);
  assert_memory_equal(f, back, sizeof f);
}

static void test_rotation_error(void **state) {
  (void)state;
  double r[9], s[9], e_o, e_d;
  random_rotation(r);
  kx_mat3_rotation_error(r, &e_o, &e_d);
  assert_true(e_o < 1e-14 && e_d < 1e-14);
  for (int i = 0; i < 9; i++) s[i] = 1.01 * r[i];
  kx_mat3_rotation_error(s, &e_o, &e_d);
  assert_true(fabs(e_o - (1.01 * 1.01 - 1)) < 1e-12); /* diagonal of (1.01R)ᵀ(1.01R) - I */
  assert_true(fabs(e_d - (1.01 * 1.01 * 1.01 - 1)) < 1e-12);
  /* reflection: orthogonal but det -1 */
  for (int i = 0; i < 9; i++) s[i] = -r[i];
  kx_mat3_rotation_error(s, &e_o, &e_d);
  assert_true(e_o < 1e-14);
  assert_true(fabs(e_d - 2.0) < 1e-14);
  /* NaN is reported, not hidden */
  memcpy(s, r, sizeof s);
  s[4] = NAN;
  kx_mat3_rotation_error(s, &e_o, &e_d);
  assert_true(isnan(e_o) || e_o > 1);
  assert_true(isnan(e_d));
}

static void test_quat_round_trip(void **state) {
  (void)state;
  for (int k = 0; k < 2000; k++) {
    double r[9], q[4], r2[9];
    random_rotation(r);
    kx_mat3_to_quat(r, q);
    assert_true(q[0] >= 0.0);
    assert_true(fabs(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] - 1) < 1e-14);
    kx_quat_to_mat3(q, r2);
    assert_true(max_abs_diff(r, r2, 9) < 1e-14);
  }
  /* known value: 90 degrees about z */
  double rz[9] = {0, -1, 0, 1, 0, 0, 0, 0, 1}, q[4];
  kx_mat3_to_quat(rz, q);
  assert_true(fabs(q[0] - sqrt(0.5)) < 1e-15 && fabs(q[3] - sqrt(0.5)) < 1e-15);
  assert_true(fabs(q[1]) < 1e-15 && fabs(q[2]) < 1e-15);
  /* 180 degrees: each Shepperd branch */
  for (int axis = 0; axis < 3; axis++) {
    double m[9], m2[9];
    axis_rot(axis, M_PI, m);
    kx_mat3_to_quat(m, q);
    assert_true(fabs(q[0]) < 1e-15);
    assert_true(fabs(fabs(q[1 + axis]) - 1) < 1e-15);
    kx_quat_to_mat3(q, m2);
    assert_true(max_abs_diff(m, m2, 9) < 1e-15);
  }
  /* non-unit quaternion is normalised by quat_to_mat3 */
  double q2[4] = {2, 0, 0, 2}, m[9];
  kx_quat_to_mat3(q2, m);
  assert_true(max_abs_diff(m, rz, 9) < 1e-15);
}

/* Kimodo's sign: the largest-magnitude component is positive; otherwise the same
 * quaternion as kx_mat3_to_quat, up to sign. */
static void test_quat_kimodo_sign(void **state) {
  (void)state;
  int negative_w = 0;
  for (int k = 0; k < 2000; k++) {
    double r[9], q[4], qk[4], r2[9];
    random_rotation(r);
    kx_mat3_to_quat(r, q);
    kx_mat3_to_quat_kimodo(r, qk);
    int big = 0;
    for (int i = 1; i < 4; i++)
      if (fabs(qk[i]) > fabs(qk[big]))
        big = i;
    assert_true(qk[big] > 0.0);
    double sign = qk[0] < 0.0 ? -1.0 : 1.0;
    negative_w += qk[0] < 0.0;
    for (int i = 0; i < 4; i++) assert_true(fabs(sign * qk[i] - q[i]) < 1e-15);
    kx_quat_to_mat3(qk, r2);
    assert_true(max_abs_diff(r, r2, 9) < 1e-14);
  }
  assert_true(negative_w > 0); /* random rotations reach the x/y/z-dominant branches */
  /* 170 degrees about y: y dominates and keeps its sign, w = cos(85°) > 0 */
  double m[9], q[4];
  axis_rot(1, 170.0 * M_PI / 180.0, m);
  kx_mat3_to_quat_kimodo(m, q);
  assert_true(fabs(q[2] - sin(85.0 * M_PI / 180.0)) < 1e-15 && q[0] > 0.0);
  /* -170 degrees about y: y dominates, so it is made positive and w goes negative */
  axis_rot(1, -170.0 * M_PI / 180.0, m);
  kx_mat3_to_quat_kimodo(m, q);
  assert_true(fabs(q[2] - sin(85.0 * M_PI / 180.0)) < 1e-15);
  assert_true(fabs(q[0] + cos(85.0 * M_PI / 180.0)) < 1e-15);
  kx_mat3_to_quat(m, q);
  assert_true(q[0] > 0.0 && q[2] < 0.0);
}

static void check_aa_round_trip(const double aa[3], double tol) {
  double m[9], aa2[3], m2[9];
  kx_axis_angle_to_mat3(aa, m);
  double eo, ed;
  kx_mat3_rotation_error(m, &eo, &ed);
  assert_true(eo < 1e-14 && ed < 1e-14);
  kx_mat3_to_axis_angle(m, aa2);
  double th = sqrt(aa2[0] * aa2[0] + aa2[1] * aa2[1] + aa2[2] * aa2[2]);
  assert_true(th <= M_PI + 1e-15);
  kx_axis_angle_to_mat3(aa2, m2);
  assert_true(kx_mat3_angle_between(m, m2) < tol);
  assert_true(max_abs_diff(m, m2, 9) < tol);
}

static void test_axis_angle(void **state) {
  (void)state;
  double zero[3] = {0, 0, 0}, m[9], aa[3];
  kx_axis_angle_to_mat3(zero, m);
  double id[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  assert_true(max_abs_diff(m, id, 9) == 0.0);
  kx_mat3_to_axis_angle(id, aa);
  assert_true(aa[0] == 0.0 && aa[1] == 0.0 && aa[2] == 0.0);

  /* exactly 180 degrees about x, y, z and a random axis: |aa| = pi, axis recovered up to sign */
  double axes[4][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {0.36, -0.48, 0.8}};
  for (int k = 0; k < 4; k++) {
    double a[3] = {axes[k][0] * M_PI, axes[k][1] * M_PI, axes[k][2] * M_PI};
    kx_axis_angle_to_mat3(a, m);
    kx_mat3_to_axis_angle(m, aa);
    double th = sqrt(aa[0] * aa[0] + aa[1] * aa[1] + aa[2] * aa[2]);
    assert_true(fabs(th - M_PI) < 1e-12);
    double dot = (aa[0] * axes[k][0] + aa[1] * axes[k][1] + aa[2] * axes[k][2]) / th;
    assert_true(fabs(fabs(dot) - 1) < 1e-12);
    check_aa_round_trip(a, 1e-12);
  }
  /* near 0: tiny angles keep their relative precision */
  double tiny[3] = {1e-10, -2e-10, 3e-12};
  kx_axis_angle_to_mat3(tiny, m);
  kx_mat3_to_axis_angle(m, aa);
  for (int i = 0; i < 3; i++) assert_true(fabs(aa[i] - tiny[i]) < 1e-20 + 1e-6 * fabs(tiny[i]));
  double small[3] = {1e-5, 2e-5, -1e-5};
  kx_axis_angle_to_mat3(small, m);
  kx_mat3_to_axis_angle(m, aa);
  for (int i = 0; i < 3; i++) assert_true(fabs(aa[i] - small[i]) < 1e-15);
  /* the quaternion series branch directly */
  double q[4] = {1, 1e-12, 0, -1e-12};
  kx_quat_to_axis_angle(q, aa);
  assert_true(fabs(aa[0] - 2e-12) < 1e-24 && aa[1] == 0.0 && fabs(aa[2] + 2e-12) < 1e-24);
  /* w < 0 gives the same rotation with angle <= pi */
  double qn[4] = {-cos(0.3), -sin(0.3), 0, 0};
  kx_quat_to_axis_angle(qn, aa);
  assert_true(fabs(aa[0] - 0.6) < 1e-14 && fabs(aa[1]) < 1e-15);
  /* near pi (w ~ 0) */
  double near_pi[3] = {0, 0, M_PI - 1e-9};
  check_aa_round_trip(near_pi, 1e-12);
  kx_axis_angle_to_mat3(near_pi, m);
  kx_mat3_to_axis_angle(m, aa);
  assert_true(fabs(aa[2] - (M_PI - 1e-9)) < 1e-12);
  /* random axis-angles */
  for (int k = 0; k < 2000; k++) {
    double a[3] = {rnd() - 0.5, rnd() - 0.5, rnd() - 0.5};
    double n = sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]), th = rnd() * M_PI;
    for (int i = 0; i < 3; i++) a[i] *= th / n;
    kx_axis_angle_to_mat3(a, m);
    kx_mat3_to_axis_angle(m, aa);
    if (th < M_PI - 1e-6)
      assert_true(max_abs_diff(a, aa, 3) < 1e-12);
    check_aa_round_trip(a, 1e-12);
  }
}

static void check_euler_rebuild(const double m[9]) {
  double zyx[3], m2[9];
  kx_mat3_to_euler_zyx_deg(m, zyx);
  assert_true(fabs(zyx[1]) <= 90.0 + 1e-12);
  assert_true(fabs(zyx[0]) <= 180.0 + 1e-12 && fabs(zyx[2]) <= 180.0 + 1e-12);
  kx_euler_zyx_deg_to_mat3(zyx, m2);
  double ang = kx_mat3_angle_between(m, m2);
  if (!(ang < 1e-9))
    fprintf(stderr, "euler rebuild off by %g rad (zyx %g %g %g)\n", ang, zyx[0], zyx[1], zyx[2]);
  assert_true(ang < 1e-9);
  assert_true(max_abs_diff(m, m2, 9) < 1e-9);
}

static void test_euler(void **state) {
  (void)state;
  /* definition: R = Rz Ry Rx */
  double zyx[3] = {30, -20, 45}, m[9];
  kx_euler_zyx_deg_to_mat3(zyx, m);
  double rz[9], ry[9], rx[9], ref[9];
  axis_rot(2, 30 * M_PI / 180, rz);
  axis_rot(1, -20 * M_PI / 180, ry);
  axis_rot(0, 45 * M_PI / 180, rx);
  kx_mat3_mul(rz, ry, ref);
  kx_mat3_mul(ref, rx, ref);
  assert_true(max_abs_diff(m, ref, 9) < 1e-15);
  double back[3];
  kx_mat3_to_euler_zyx_deg(m, back);
  assert_true(max_abs_diff(back, zyx, 3) < 1e-12);

  for (int k = 0; k < 5000; k++) {
    double r[9];
    random_rotation(r);
    check_euler_rebuild(r);
    double e[3], e2[3];
    kx_mat3_to_euler_zyx_deg(r, e);
    /* angles away from gimbal come back exactly */
    if (fabs(e[1]) < 80) {
      kx_euler_zyx_deg_to_mat3(e, m);
      kx_mat3_to_euler_zyx_deg(m, e2);
      assert_true(max_abs_diff(e, e2, 3) < 1e-9);
    }
  }
  /* gimbal lock: y = +-90 exactly, and very close to it */
  double ys[] = {90, -90, 89.9999, -89.9999, 89.99999999, -89.99999999};
  for (size_t i = 0; i < sizeof ys / sizeof ys[0]; i++) {
    for (int k = 0; k < 200; k++) {
      double e[3] = {(rnd() * 2 - 1) * 180, ys[i], (rnd() * 2 - 1) * 180};
      kx_euler_zyx_deg_to_mat3(e, m);
      check_euler_rebuild(m);
      double out[3];
      kx_mat3_to_euler_zyx_deg(m, out);
      assert_true(fabs(out[1] - ys[i]) < 1e-4);
    }
  }
  /* exact gimbal built by hand (cos y == 0 exactly): x is 0 */
  double g[9] = {0, -0.6, 0.8, 0, 0.8, 0.6, -1, 0, 0}; /* y = +90, z - x = asin(0.6) */
  double out[3];
  kx_mat3_to_euler_zyx_deg(g, out);
  assert_true(out[2] == 0.0);
  assert_true(fabs(out[1] - 90) < 1e-12);
  assert_true(fabs(out[0] - asin(0.6) * 180 / M_PI) < 1e-12);
  check_euler_rebuild(g);
  double g2[9] = {0, -0.6, -0.8, 0, 0.8, -0.6, 1, 0, 0}; /* y = -90 */
  kx_mat3_to_euler_zyx_deg(g2, out);
  assert_true(out[2] == 0.0 && fabs(out[1] + 90) < 1e-12);
  check_euler_rebuild(g2);
  /* float32-rounded rotation near gimbal still rebuilds within float precision */
  double e[3] = {12.5, 89.9999, -33};
  float f[9];
  double mf[9], m2[9];
  kx_euler_zyx_deg_to_mat3(e, m);
  kx_mat3_to_f32(m, f);
  kx_mat3_from_f32(f, mf);
  kx_mat3_to_euler_zyx_deg(mf, out);
  kx_euler_zyx_deg_to_mat3(out, m2);
  assert_true(max_abs_diff(mf, m2, 9) < 1e-6);
}

static void test_angle_between(void **state) {
  (void)state;
  double a[9], b[9], d[9];
  random_rotation(a);
  assert_true(kx_mat3_angle_between(a, a) < 1e-7 * 1e-7 + 1e-15);
  double aa[3] = {0.3, -0.4, 1.2}; /* |aa| = 1.3 */
  kx_axis_angle_to_mat3(aa, d);
  kx_mat3_mul(a, d, b);
  assert_true(fabs(kx_mat3_angle_between(a, b) - 1.3) < 1e-13);
  assert_true(fabs(kx_mat3_angle_between(b, a) - 1.3) < 1e-13);
  double tiny[3] = {0, 1e-9, 0};
  kx_axis_angle_to_mat3(tiny, d);
  kx_mat3_mul(a, d, b);
  assert_true(fabs(kx_mat3_angle_between(a, b) - 1e-9) < 1e-14);
  double pi_aa[3] = {0, 0, M_PI};
  kx_axis_angle_to_mat3(pi_aa, d);
  kx_mat3_mul(a, d, b);
  assert_true(fabs(kx_mat3_angle_between(a, b) - M_PI) < 1e-12);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_mul_transpose_det),
      cmocka_unit_test(test_f32_conversion),
      cmocka_unit_test(test_rotation_error),
      cmocka_unit_test(test_quat_round_trip),
      cmocka_unit_test(test_quat_kimodo_sign),
      cmocka_unit_test(test_axis_angle),
      cmocka_unit_test(test_euler),
      cmocka_unit_test(test_angle_between),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
