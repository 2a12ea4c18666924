/* mjlab's MotionLoader resampling and velocities on qpos rows (g1_track.h). */
#include "motion/g1_track.h"

#include <math.h>
#include <string.h>

#include "motion/resample.h"
#include "motion/rotation.h"

double kx_track_frames(int n, double fps_in, double fps_out) {
  if (n < 1)
    return 0;
  if (n == 1)
    return 1;
  const double duration = (double)(n - 1) * (1.0 / fps_in), dt = 1.0 / fps_out;
  return ceil(duration / dt); /* numpy's and torch's arange length */
}

/* Output frame i's source frames and blend: phase = t / duration, index_0 =
 * floor(phase·(n − 1)), index_1 the next (the last at most), blend the rest. */
static double source_of(int i, int n, double duration, double dt, int *i0, int *i1) {
  const double s = n > 1 ? (double)i * dt / duration * (double)(n - 1) : 0.0;
  int a = (int)floor(s);
  a = a > n - 1 ? n - 1 : a < 0 ? 0 : a;
  *i0 = a;
  *i1 = a + 1 < n ? a + 1 : n - 1;
  return s - (double)a;
}

void kx_track_sources(int n, double fps_in, double fps_out, int T, unsigned char *used) {
  const double duration = (double)(n - 1) * (1.0 / fps_in), dt = 1.0 / fps_out;
  memset(used, 0, (size_t)n);
  for (int i = 0; i < T; i++) {
    int i0, i1;
    source_of(i, n, duration, dt, &i0, &i1);
    used[i0] = used[i1] = 1;
  }
}

void kx_track_resample(const double *in, int n, double fps_in, double fps_out, double *out, int T) {
  const double duration = (double)(n - 1) * (1.0 / fps_in), dt = 1.0 / fps_out;
  for (int i = 0; i < T; i++) {
    double *o = out + (size_t)i * KX_G1_QPOS;
    int i0, i1;
    const double blend = source_of(i, n, duration, dt, &i0, &i1);
    const double *a = in + (size_t)i0 * KX_G1_QPOS, *b = in + (size_t)i1 * KX_G1_QPOS;
    for (int c = 0; c < KX_G1_QPOS; c++) o[c] = a[c] * (1.0 - blend) + b[c] * blend;
    kx_quat_slerp(a + 3, b + 3, blend, o + 3); /* unit, shortest arc, never NaN */
  }
}

/* The rotation taking q0 to q1 in the world frame, as an axis-angle vector. */
static void rotation_between(const double q0[4], const double q1[4], double aa[3]) {
  /* q1 ⊗ q0*, q0* = (w, −x, −y, −z) */
  const double r[4] = {q1[0] * q0[0] + q1[1] * q0[1] + q1[2] * q0[2] + q1[3] * q0[3],
                       -q1[0] * q0[1] + q1[1] * q0[0] - q1[2] * q0[3] + q1[3] * q0[2],
                       -q1[0] * q0[2] + q1[1] * q0[3] + q1[2] * q0[0] - q1[3] * q0[1],
                       -q1[0] * q0[3] - q1[1] * q0[2] + q1[2] * q0[1] + q1[3] * q0[0]};
  kx_quat_to_axis_angle(r, aa); /* w >= 0 first, as isaaclab's axis_angle_from_quat */
}

void kx_track_velocity(const double *qpos, int T, double fps, double *qvel) {
  memset(qvel, 0, (size_t)T * KX_G1_QVEL * sizeof(double));
  if (T < 2)
    return;
  /* np.gradient, edge_order 1: root position (columns 0-2) and hinges (7-35) */
  static const int lo[2] = {0, 7}, hi[2] = {3, KX_G1_QPOS}, to[2] = {0, 6};
  for (int t = 0; t < T; t++) {
    const int a = t > 0 ? t - 1 : 0, b = t + 1 < T ? t + 1 : T - 1;
    const double scale = fps / (double)(b - a);
    const double *qa = qpos + (size_t)a * KX_G1_QPOS, *qb = qpos + (size_t)b * KX_G1_QPOS;
    double *v = qvel + (size_t)t * KX_G1_QVEL;
    for (int g = 0; g < 2; g++)
      for (int c = lo[g]; c < hi[g]; c++) v[to[g] + c - lo[g]] = (qb[c] - qa[c]) * scale;
  }
  /* root angular velocity: interior frames from their neighbours, ends copied */
  for (int t = 1; t + 1 < T; t++) {
    double aa[3];
    rotation_between(qpos + (size_t)(t - 1) * KX_G1_QPOS + 3,
                     qpos + (size_t)(t + 1) * KX_G1_QPOS + 3, aa);
    for (int k = 0; k < 3; k++) qvel[(size_t)t * KX_G1_QVEL + 3 + k] = aa[k] * fps / 2.0;
  }
  if (T == 2) {
    double aa[3];
    rotation_between(qpos + 3, qpos + KX_G1_QPOS + 3, aa);
    for (int k = 0; k < 3; k++) qvel[3 + k] = qvel[KX_G1_QVEL + 3 + k] = aa[k] * fps;
    return;
  }
  memcpy(qvel + 3, qvel + KX_G1_QVEL + 3, 3 * sizeof(double));
  memcpy(qvel + (size_t)(T - 1) * KX_G1_QVEL + 3, qvel + (size_t)(T - 2) * KX_G1_QVEL + 3,
         3 * sizeof(double));
}
