/* Rotation maths on row-major 3x3 matrices (column vectors: v' = R v), in double. */
#ifndef KX_ROTATION_H
#define KX_ROTATION_H

void kx_mat3_mul(const double a[9], const double b[9], double out[9]);    /* out = a b */
void kx_mat3_mul_tn(const double a[9], const double b[9], double out[9]); /* out = aᵀ b */
void kx_mat3_mul_nt(const double a[9], const double b[9], double out[9]); /* out = a bᵀ */
void kx_mat3_transpose(const double a[9], double out[9]);
void kx_mat3_vec(const double m[9], const double v[3], double out[3]); /* out = m v */
double kx_mat3_det(const double m[9]);
void kx_mat3_from_f32(const float in[9], double out[9]);
void kx_mat3_to_f32(const double in[9], float out[9]);

/* Largest |(RᵀR - I)_ij| and |det R - 1|, for the rotation check. */
void kx_mat3_rotation_error(const double m[9], double *ortho_err, double *det_err);

/* Quaternions are w x y z. kx_mat3_to_quat returns a unit quaternion with w >= 0.
 * kx_mat3_to_quat_kimodo is the same rotation with Kimodo's sign: the component of largest
 * magnitude is positive (w may be negative, e.g. near a 180° turn). */
void kx_mat3_to_quat(const double m[9], double q[4]);
void kx_mat3_to_quat_kimodo(const double m[9], double q[4]);
void kx_quat_to_mat3(const double q[4], double m[9]);
/* Axis-angle (rotation vector), angle in [0, pi]; stable near 0 and near pi. */
void kx_quat_to_axis_angle(const double q[4], double aa[3]);
void kx_mat3_to_axis_angle(const double m[9], double aa[3]);
void kx_axis_angle_to_mat3(const double aa[3], double m[9]);

/* Intrinsic Z-Y-X Euler angles in degrees: R = Rz(z) Ry(y) Rx(x); out = {z, y, x}.
 * At |y| = 90 degrees (gimbal lock) x is set to 0 and z absorbs the rest, so the
 * angles always rebuild R. */
void kx_mat3_to_euler_zyx_deg(const double m[9], double zyx[3]);
/* The same for n matrices (m: n x 9, zyx: n x 3), with SLEEF's atan2 over all of them at
 * once (atan2v.h): each angle within ~1 ULP of kx_mat3_to_euler_zyx_deg's, and the same
 * bits on every CPU. */
void kx_mat3_to_euler_zyx_deg_n(const double *m, int n, double *zyx);
void kx_euler_zyx_deg_to_mat3(const double zyx[3], double m[9]);
/* The Z-Y-X triple of rotation zyx nearest prev ((z, y, x) or (z+180, 180-y, x+180), each
 * channel shifted by whole turns), so curves do not flip at ±180 or where y passes ±90;
 * out is also stored in prev. */
void kx_euler_zyx_deg_nearest(const double zyx[3], double prev[3], double out[3]);

/* Angle in radians between two rotations (of R1ᵀ R2). */
double kx_mat3_angle_between(const double a[9], const double b[9]);

#endif
