/* Extrinsic X-Y-Z Euler angles (euler_xyz.h), in plain double maths: one sin and cos per
 * angle, no matrix products. */
#include "motion/euler_xyz.h"

#include <math.h>

/* as numpy's deg2rad and rad2deg */
#define RAD_PER_DEG (M_PI / 180.0)
#define DEG_PER_RAD (180.0 / M_PI)

void kx_euler_xyz_deg_to_mat3(const double xyz[3], double m[9]) {
  const double a = xyz[0] * RAD_PER_DEG, b = xyz[1] * RAD_PER_DEG, c = xyz[2] * RAD_PER_DEG;
  const double ca = cos(a), sa = sin(a), cb = cos(b), sb = sin(b), cc = cos(c), sc = sin(c);
  m[0] = cc * cb;
  m[1] = cc * sb * sa - sc * ca;
  m[2] = cc * sb * ca + sc * sa;
  m[3] = sc * cb;
  m[4] = sc * sb * sa + cc * ca;
  m[5] = sc * sb * ca - cc * sa;
  m[6] = -sb;
  m[7] = cb * sa;
  m[8] = cb * ca;
}

void kx_mat3_to_euler_xyz_deg(const double m[9], double xyz[3]) {
  const double cy = hypot(m[0], m[3]);
  xyz[1] = atan2(-m[6], cy) * DEG_PER_RAD;
  if (cy > 1e-12) {
    xyz[0] = atan2(m[7], m[8]) * DEG_PER_RAD;
    xyz[2] = atan2(m[3], m[0]) * DEG_PER_RAD;
  } else { /* R = Ry(±90)·Rx(x): x from the second row */
    xyz[0] = atan2(-m[5], m[4]) * DEG_PER_RAD;
    xyz[2] = 0.0;
  }
}
