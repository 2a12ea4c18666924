/* Extrinsic X-Y-Z Euler angles in degrees, the root orientation of a BONES-SEED G1 CSV
 * (scipy's Rotation.from_euler("xyz", [x, y, z], degrees=True); lower case is extrinsic):
 * R = Rz(z)·Ry(y)·Rx(x), row-major, acting on column vectors. */
#ifndef KX_EULER_XYZ_H
#define KX_EULER_XYZ_H

void kx_euler_xyz_deg_to_mat3(const double xyz[3], double m[9]);

/* The angles scipy's as_euler("xyz", degrees=True) gives: x and z in [-180, 180], y in
 * [-90, 90]. At gimbal lock (|y| = 90) z is 0 and x takes the rest, so the angles always
 * rebuild m. */
void kx_mat3_to_euler_xyz_deg(const double m[9], double xyz[3]);

#endif
