/* The time grid, resampling and velocities of mjlab's csv_to_npz.py (its MotionLoader:
 * _interpolate_motion, _compute_velocities), on G1 qpos rows [36] (g1_body.h), so that the
 * tracker NPZ is the file that script writes from the same qpos CSV:
 *   times = arange(0, (n − 1)/fps_in, 1/fps_out); per time, phase·(n − 1) splits into a
 *   source frame and a blend; root position and hinges lerped, the root quaternion slerped
 *   (shortest arc; nearly equal ones give the normalised lerp, never NaN);
 *   joint and root linear velocities as np.gradient (central differences, one-sided at
 *   the ends); root angular velocity (world) the axis-angle of q[t+1]·q[t−1]* over 2·dt,
 *   the first and last frames copying their neighbours.
 * Where mjlab has no answer we give one: a single source frame is one output frame at
 * rest; two output frames share the one difference q[1]·q[0]* over dt. */
#ifndef KX_G1_TRACK_H
#define KX_G1_TRACK_H

#include "motion/g1_body.h"

/* Output frames for n source frames: len(arange(...)) above, 1 for n == 1 (0 for n < 1);
 * a double so that no rate ratio overflows it. */
double kx_track_frames(int n, double fps_in, double fps_out);

/* used[k] = 1 for each of the n source frames the resampling to T frames reads, else 0. */
void kx_track_sources(int n, double fps_in, double fps_out, int T, unsigned char *used);

/* in [n][36] at fps_in to out [T][36], T = kx_track_frames(n, fps_in, fps_out); every
 * output quaternion is unit length. */
void kx_track_resample(const double *in, int n, double fps_in, double fps_out, double *out, int T);

/* qvel [T][35] (g1_body.h: root linear and angular velocity in the world frame, hinge
 * rates) of T rows of qpos at fps. */
void kx_track_velocity(const double *qpos, int T, double fps, double *qvel);

#endif
