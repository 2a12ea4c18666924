/* Rotation maths on row-major 3x3 matrices (column vectors), quaternions (w x y z),
 * axis-angle vectors and intrinsic Z-Y-X Euler angles. Everything in double. */
#include "motion/rotation.h"

#include <math.h>
#include <string.h>

void kx_mat3_mul(const double a[9], const double b[9], double out[9]) {
  double r[9];
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++)
      r[i * 3 + j] =
          a[i * 3 + 0] * b[0 * 3 + j] + a[i * 3 + 1] * b[1 * 3 + j] + a[i * 3 + 2] * b[2 * 3 + j];
  memcpy(out, r, sizeof r); /* out may alias a or b */
}

void kx_mat3_mul_tn(const double a[9], const double b[9], double out[9]) {
  double r[9];
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++)
      r[i * 3 + j] =
          a[0 * 3 + i] * b[0 * 3 + j] + a[1 * 3 + i] * b[1 * 3 + j] + a[2 * 3 + i] * b[2 * 3 + j];
  memcpy(out, r, sizeof r);
}

void kx_mat3_mul_nt(const double a[9], const double b[9], double out[9]) {
  double r[9];
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++)
      r[i * 3 + j] =
          a[i * 3 + 0] * b[j * 3 + 0] + a[i * 3 + 1] * b[j * 3 + 1] + a[i * 3 + 2] * b[j * 3 + 2];
  memcpy(out, r, sizeof r);
}

void kx_mat3_transpose(const double a[9], double out[9]) {
  double r[9];
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) r[i * 3 + j] = a[j * 3 + i];
  memcpy(out, r, sizeof r);
}

void kx_mat3_vec(const double m[9], const double v[3], double out[3]) {
  double r[3];
  for (int i = 0; i < 3; i++)
    r[i] = m[i * 3 + 0] * v[0] + m[i * 3 + 1] * v[1] + m[i * 3 + 2] * v[2];
  memcpy(out, r, sizeof r);
}

double kx_mat3_det(const double m[9]) {
  return m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6]) +
         m[2] * (m[3] * m[7] - m[4] * m[6]);
}

void kx_mat3_from_f32(const float in[9], double out[9]) {
  for (int i = 0; i < 9; i++) out[i] = (double)in[i];
}

void kx_mat3_to_f32(const double in[9], float out[9]) {
  for (int i = 0; i < 9; i++) out[i] = (float)in[i];
}

void kx_mat3_rotation_error(const double m[9], double *ortho_err, double *det_err) {
  double mtm[9];
  kx_mat3_mul_tn(m, m, mtm);
  double worst = 0.0;
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) {
      double e = fabs(mtm[i * 3 + j] - (i == j ? 1.0 : 0.0));
      /* NaN compares false: keep it visible */
      if (e > worst || isnan(e))
        worst = e;
    }
  if (ortho_err)
    *ortho_err = worst;
  if (det_err)
    *det_err = fabs(kx_mat3_det(m) - 1.0);
}

/* Shepperd's method, with the candidate choice of Kimodo's matrix_to_quaternion: of
 * d = 1+tr, 1+m00-m11-m22, 1-m00+m11-m22, 1-m00-m11+m22 (4w², 4x², 4y², 4z²) the largest
 * (the first on ties) picks the component computed from the diagonal, so the divisor is
 * never small and that component is positive. The others follow from the off-diagonal
 * sums and differences; c/|c| normalises (inputs are only orthonormal to 1e-3). */
void kx_mat3_to_quat_kimodo(const double m[9], double q[4]) {
  const double m00 = m[0], m01 = m[1], m02 = m[2];
  const double m10 = m[3], m11 = m[4], m12 = m[5];
  const double m20 = m[6], m21 = m[7], m22 = m[8];
  const double d[4] = {1.0 + m00 + m11 + m22, 1.0 + m00 - m11 - m22, 1.0 - m00 + m11 - m22,
                       1.0 - m00 - m11 + m22};
  int k = 0;
  for (int i = 1; i < 4; i++)
    if (d[i] > d[k])
      k = i;
  double c[4];
  switch (k) {
  case 0:
    c[0] = d[0];
    c[1] = m21 - m12;
    c[2] = m02 - m20;
    c[3] = m10 - m01;
    break;
  case 1:
    c[0] = m21 - m12;
    c[1] = d[1];
    c[2] = m10 + m01;
    c[3] = m02 + m20;
    break;
  case 2:
    c[0] = m02 - m20;
    c[1] = m10 + m01;
    c[2] = d[2];
    c[3] = m12 + m21;
    break;
  default:
    c[0] = m10 - m01;
    c[1] = m20 + m02;
    c[2] = m21 + m12;
    c[3] = d[3];
    break;
  }
  double n = sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2] + c[3] * c[3]);
  if (!(n > 0.0) || !isfinite(n)) { /* degenerate input: identity rather than NaN soup */
    q[0] = 1.0;
    q[1] = q[2] = q[3] = 0.0;
    return;
  }
  for (int i = 0; i < 4; i++) q[i] = c[i] / n;
}

void kx_mat3_to_quat(const double m[9], double q[4]) {
  kx_mat3_to_quat_kimodo(m, q);
  if (q[0] < 0.0)
    for (int i = 0; i < 4; i++) q[i] = -q[i];
}

void kx_quat_to_mat3(const double q[4], double m[9]) {
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  double n2 = w * w + x * x + y * y + z * z;
  double s = n2 > 0.0 ? 2.0 / n2 : 0.0; /* normalises a non-unit quaternion */
  double xx = x * x * s, yy = y * y * s, zz = z * z * s;
  double xy = x * y * s, xz = x * z * s, yz = y * z * s;
  double wx = w * x * s, wy = w * y * s, wz = w * z * s;
  m[0] = 1.0 - yy - zz;
  m[1] = xy - wz;
  m[2] = xz + wy;
  m[3] = xy + wz;
  m[4] = 1.0 - xx - zz;
  m[5] = yz - wx;
  m[6] = xz - wy;
  m[7] = yz + wx;
  m[8] = 1.0 - xx - yy;
}

/* angle = 2 atan2(|v|, w) is well conditioned everywhere (unlike acos(w)); the
 * scale angle/|v| only needs a series when |v| underflows towards 0. */
void kx_quat_to_axis_angle(const double q[4], double aa[3]) {
  double w = q[0], x = q[1], y = q[2], z = q[3];
  double n = sqrt(w * w + x * x + y * y + z * z);
  if (!(n > 0.0)) {
    aa[0] = aa[1] = aa[2] = 0.0;
    return;
  }
  if (w < 0.0)
    n = -n; /* q and -q are one rotation; w >= 0 keeps the angle in [0, pi] */
  w /= n;
  x /= n;
  y /= n;
  z /= n;
  double v = sqrt(x * x + y * y + z * z);
  double scale;
  if (v < 1e-8) {
    /* 2 atan(v/w)/v = (2/w)(1 - v^2/(3 w^2) + ...), w ~ 1 here */
    scale = 2.0 / w * (1.0 - v * v / (3.0 * w * w));
  } else {
    scale = 2.0 * atan2(v, w) / v;
  }
  aa[0] = x * scale;
  aa[1] = y * scale;
  aa[2] = z * scale;
}

void kx_mat3_to_axis_angle(const double m[9], double aa[3]) {
  double q[4];
  kx_mat3_to_quat(m, q);
  kx_quat_to_axis_angle(q, aa);
}

void kx_axis_angle_to_mat3(const double aa[3], double m[9]) {
  double th2 = aa[0] * aa[0] + aa[1] * aa[1] + aa[2] * aa[2];
  double th = sqrt(th2);
  double a, b; /* sin(th)/th, (1 - cos(th))/th^2 */
  if (th < 1e-4) {
    a = 1.0 - th2 / 6.0 + th2 * th2 / 120.0;
    b = 0.5 - th2 / 24.0 + th2 * th2 / 720.0;
  } else {
    a = sin(th) / th;
    /* 1 - cos = 2 sin^2(th/2), without cancellation */
    double s = sin(0.5 * th);
    b = 2.0 * s * s / th2;
  }
  const double x = aa[0], y = aa[1], z = aa[2];
  /* Rodrigues: R = I + a K + b K^2, K = [aa]x */
  m[0] = 1.0 - b * (y * y + z * z);
  m[1] = -a * z + b * x * y;
  m[2] = a * y + b * x * z;
  m[3] = a * z + b * x * y;
  m[4] = 1.0 - b * (x * x + z * z);
  m[5] = -a * x + b * y * z;
  m[6] = -a * y + b * x * z;
  m[7] = a * x + b * y * z;
  m[8] = 1.0 - b * (x * x + y * y);
}

#define KX_DEG (180.0 / M_PI)
#define KX_RAD (M_PI / 180.0)

/* R = Rz Ry Rx gives
 *   [ cz cy   cz sy sx - sz cx   cz sy cx + sz sx ]
 *   [ sz cy   sz sy sx + cz cx   sz sy cx - cz sx ]
 *   [ -sy     cy sx              cy cx            ]
 * y comes from row 2, x from (m21, m22). z is then taken from R Rxᵀ = Rz Ry, whose
 * entries (0,1) = -sz and (1,1) = cz are well conditioned even when cy ~ 0; so
 * whatever error x carries near gimbal lock, z compensates and the angles rebuild R.
 * At cy ~ 0 exactly, x is set to 0 (and then z = atan2(-m01, m11)).
 * cos x and sin x are m22/r and m21/r (r = |(m21, m22)|), the same values without the
 * sincos call; only r = 0 (atan2 of two zeros, maybe π) takes cos and sin. cy is a plain
 * sqrt: rotation entries are at most ~1, so nothing hypot guards against can happen. */
void kx_mat3_to_euler_zyx_deg(const double m[9], double zyx[3]) {
  double cy = sqrt(m[0] * m[0] + m[3] * m[3]);
  double y = atan2(-m[6], cy);
  double x = 0.0, cx = 1.0, sx = 0.0;
  if (cy > 1e-12) {
    x = atan2(m[7], m[8]);
    double r = sqrt(m[7] * m[7] + m[8] * m[8]);
    if (r > 0.0) {
      cx = m[8] / r;
      sx = m[7] / r;
    } else {
      cx = cos(x);
      sx = sin(x);
    }
  }
  double n01 = m[1] * cx - m[2] * sx;
  double n11 = m[4] * cx - m[5] * sx;
  double z = atan2(-n01, n11);
  zyx[0] = z * KX_DEG;
  zyx[1] = y * KX_DEG;
  zyx[2] = x * KX_DEG;
}

void kx_euler_zyx_deg_to_mat3(const double zyx[3], double m[9]) {
  double z = zyx[0] * KX_RAD, y = zyx[1] * KX_RAD, x = zyx[2] * KX_RAD;
  double cz = cos(z), sz = sin(z), cy = cos(y), sy = sin(y), cx = cos(x), sx = sin(x);
  m[0] = cz * cy;
  m[1] = cz * sy * sx - sz * cx;
  m[2] = cz * sy * cx + sz * sx;
  m[3] = sz * cy;
  m[4] = sz * sy * sx + cz * cx;
  m[5] = sz * sy * cx - cz * sx;
  m[6] = -sy;
  m[7] = cy * sx;
  m[8] = cy * cx;
}

/* Through the quaternion of aᵀb: 2 atan2(|v|, w) keeps precision at tiny angles,
 * where acos((tr - 1)/2) loses half the digits. */
double kx_mat3_angle_between(const double a[9], const double b[9]) {
  double r[9], q[4];
  kx_mat3_mul_tn(a, b, r);
  kx_mat3_to_quat(r, q);
  double v = sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  return 2.0 * atan2(v, fabs(q[0]));
}

/* Each channel moved by whole turns to within 180 of prev, the two equivalent triples
 * compared by squared distance. */
void kx_euler_zyx_deg_nearest(const double zyx[3], double prev[3], double out[3]) {
  const double cand[2][3] = {{zyx[0], zyx[1], zyx[2]},
                             {zyx[0] + 180.0, 180.0 - zyx[1], zyx[2] + 180.0}};
  double best = INFINITY;
  for (int k = 0; k < 2; k++) {
    double v[3], cost = 0.0;
    for (int c = 0; c < 3; c++) {
      v[c] = cand[k][c] + 360.0 * nearbyint((prev[c] - cand[k][c]) / 360.0);
      cost += (v[c] - prev[c]) * (v[c] - prev[c]);
    }
    if (cost < best)
      best = cost, memcpy(out, v, sizeof v);
  }
  memcpy(prev, out, 3 * sizeof(double));
}
