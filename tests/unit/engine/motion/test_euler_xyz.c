/* Extrinsic X-Y-Z Euler angles in degrees (euler_xyz.h): the matrix is Rz·Ry·Rx built from
 * the elementary rotations, the angles come back from the matrix in scipy's ranges, and at
 * gimbal lock they are scipy's (z 0, x the rest: from_euler("xyz", [30, ±90, 40]) gives
 * as_euler [-10, 90, 0] and [70, -90, 0]) and still rebuild the matrix. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "motion/euler_xyz.h"
#include "motion/rotation.h"

static void axis_rot(int axis, double deg, double m[9]) {
  const double a = deg * M_PI / 180.0, c = cos(a), s = sin(a);
  for (int i = 0; i < 9; i++) m[i] = 0.0;
  const int i = (axis + 1) % 3, j = (axis + 2) % 3;
  m[axis * 3 + axis] = 1.0;
  m[i * 3 + i] = c, m[i * 3 + j] = -s;
  m[j * 3 + i] = s, m[j * 3 + j] = c;
}

static double max_diff(const double a[9], const double b[9]) {
  double d = 0.0;
  for (int i = 0; i < 9; i++) d = fmax(d, fabs(a[i] - b[i]));
  return d;
}

static void test_matrix_is_rz_ry_rx(void **state) {
  (void)state;
  int n = 0;
  for (double x = -180; x <= 180; x += 22.5)
    for (double y = -90; y <= 90; y += 15)
      for (double z = -180; z <= 180; z += 30) {
        const double xyz[3] = {x + 0.3, y * 0.99, z - 0.7};
        double Rx[9], Ry[9], Rz[9], t[9], want[9], got[9];
        axis_rot(0, xyz[0], Rx), axis_rot(1, xyz[1], Ry), axis_rot(2, xyz[2], Rz);
        kx_mat3_mul(Ry, Rx, t);
        kx_mat3_mul(Rz, t, want);
        kx_euler_xyz_deg_to_mat3(xyz, got);
        assert_true(max_diff(got, want) < 1e-15);
        /* and back: the same angles (y within ±90, away from the lock here) */
        double back[3];
        kx_mat3_to_euler_xyz_deg(got, back);
        for (int c = 0; c < 3; c++) {
          double d = fmod(fabs(back[c] - xyz[c]), 360.0);
          assert_true(fmin(d, 360.0 - d) < 1e-9);
        }
        n++;
      }
  assert_true(n > 1000);
}

static void test_ranges_and_round_trip(void **state) {
  (void)state;
  /* any rotation: angles in scipy's ranges, rebuilding it */
  for (int k = 0; k < 2000; k++) {
    const double aa[3] = {sin(k * 1.3) * 3.0, cos(k * 0.7) * 2.0, sin(k * 0.31 + 1.0) * 2.5};
    double m[9], back[9], xyz[3];
    kx_axis_angle_to_mat3(aa, m);
    kx_mat3_to_euler_xyz_deg(m, xyz);
    assert_true(xyz[0] >= -180.0 && xyz[0] <= 180.0);
    assert_true(xyz[1] >= -90.0 && xyz[1] <= 90.0);
    assert_true(xyz[2] >= -180.0 && xyz[2] <= 180.0);
    kx_euler_xyz_deg_to_mat3(xyz, back);
    assert_true(max_diff(m, back) < 1e-12);
  }
}

static void test_gimbal_lock(void **state) {
  (void)state;
  static const double cases[2][2][3] = {{{30, 90, 40}, {-10, 90, 0}},
                                        {{30, -90, 40}, {70, -90, 0}}};
  for (int k = 0; k < 2; k++) {
    double m[9], xyz[3], back[9];
    kx_euler_xyz_deg_to_mat3(cases[k][0], m);
    kx_mat3_to_euler_xyz_deg(m, xyz);
    for (int c = 0; c < 3; c++) assert_true(fabs(xyz[c] - cases[k][1][c]) < 1e-6);
    kx_euler_xyz_deg_to_mat3(xyz, back);
    assert_true(max_diff(m, back) < 1e-12);
  }
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_matrix_is_rz_ry_rx),
      cmocka_unit_test(test_ranges_and_round_trip),
      cmocka_unit_test(test_gimbal_lock),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
