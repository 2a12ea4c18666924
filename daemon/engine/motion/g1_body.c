/* G1 forward kinematics and body velocities (g1_body.h), in MuJoCo's order of operations:
 * a body's frame is its parent's moved by <body pos quat>, then turned by its hinge
 * (axis-angle quaternion on the right), as mj_kinematics does. */
#include "motion/g1_body.h"

#include <math.h>
#include <string.h>

/* out = a ⊗ b (w x y z) */
static void quat_mul(const double a[4], const double b[4], double out[4]) {
  out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
  out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
  out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
  out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
}

static void quat_normalise(double q[4]) {
  const double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  if (n > 0.0) {
    const double r = 1.0 / n;
    for (int k = 0; k < 4; k++) q[k] *= r;
  } else {
    q[0] = 1.0, q[1] = q[2] = q[3] = 0.0; /* MuJoCo's choice for a zero quaternion */
  }
}

/* out = q ⊗ (c, s·e_axis): a turn about a coordinate axis, 8 products instead of 16 */
static void quat_mul_axis(const double q[4], int axis, double c, double s, double out[4]) {
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  switch (axis) {
  case 0:
    out[0] = w * c - x * s, out[1] = x * c + w * s, out[2] = y * c + z * s, out[3] = z * c - y * s;
    break;
  case 1:
    out[0] = w * c - y * s, out[1] = x * c - z * s, out[2] = y * c + w * s, out[3] = z * c + x * s;
    break;
  default:
    out[0] = w * c - z * s, out[1] = x * c + y * s, out[2] = y * c - x * s, out[3] = z * c + w * s;
    break;
  }
}

/* Row-major matrix of a unit quaternion. */
static void quat_mat(const double q[4], double m[9]) {
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  m[0] = 1 - 2 * (y * y + z * z);
  m[1] = 2 * (x * y - w * z);
  m[2] = 2 * (x * z + w * y);
  m[3] = 2 * (x * y + w * z);
  m[4] = 1 - 2 * (x * x + z * z);
  m[5] = 2 * (y * z - w * x);
  m[6] = 2 * (x * z - w * y);
  m[7] = 2 * (y * z + w * x);
  m[8] = 1 - 2 * (x * x + y * y);
}

void kx_g1_forward(const double qpos[KX_G1_QPOS], kx_g1_pose *pose) {
  const kx_g1_body *body = kx_g1_body_table();
  memcpy(pose->pos[0], qpos, 3 * sizeof(double));
  memcpy(pose->quat[0], qpos + 3, 4 * sizeof(double));
  quat_normalise(pose->quat[0]);
  quat_mat(pose->quat[0], pose->rot[0]);
  for (int b = 1; b < KX_G1_BODIES; b++) {
    const kx_g1_body *d = &body[b];
    const int p = d->parent;
    const double *R = pose->rot[p], *o = d->pos;
    for (int r = 0; r < 3; r++)
      pose->pos[b][r] =
          pose->pos[p][r] + R[r * 3] * o[0] + R[r * 3 + 1] * o[1] + R[r * 3 + 2] * o[2];
    double q[4], sn, cs;
    if (d->quat[0] == 1.0) /* no <body quat>: the product would give the parent's exactly */
      memcpy(q, pose->quat[p], sizeof q);
    else
      quat_mul(pose->quat[p], d->quat, q);
    sincos(0.5 * qpos[7 + (b - 1)], &sn, &cs);
    /* products of unit quaternions stay unit to ~1e-16: MuJoCo's renormalisation here
     * changes nothing a float32 can hold, so it is left out */
    quat_mul_axis(q, d->axis, cs, sn, pose->quat[b]);
    quat_mat(pose->quat[b], pose->rot[b]);
  }
}

void kx_g1_velocity(const kx_g1_pose *pose, const double qvel[KX_G1_QVEL],
                    double lin[KX_G1_BODIES][3], double ang[KX_G1_BODIES][3]) {
  const kx_g1_body *body = kx_g1_body_table();
  memcpy(lin[0], qvel, 3 * sizeof(double));
  memcpy(ang[0], qvel + 3, 3 * sizeof(double));
  for (int b = 1; b < KX_G1_BODIES; b++) {
    const int p = body[b].parent, a = body[b].axis;
    const double *w = ang[p], *xp = pose->pos[p], *xb = pose->pos[b];
    const double r[3] = {xb[0] - xp[0], xb[1] - xp[1], xb[2] - xp[2]};
    /* the hinge sits at the body's origin: it turns the body without moving that point */
    lin[b][0] = lin[p][0] + w[1] * r[2] - w[2] * r[1];
    lin[b][1] = lin[p][1] + w[2] * r[0] - w[0] * r[2];
    lin[b][2] = lin[p][2] + w[0] * r[1] - w[1] * r[0];
    const double rate = qvel[6 + (b - 1)];
    const double *R = pose->rot[b];
    for (int k = 0; k < 3; k++) ang[b][k] = w[k] + R[k * 3 + a] * rate; /* world axis */
  }
}
