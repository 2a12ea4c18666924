/* Resampling (resample.h). */
#include "resample.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "derive.h"
#include "m3.h"
#include "rotation.h"

/* below this angle between two quaternions slerp and normalised lerp agree to ~θ³ */
#define SLERP_MIN_ANGLE 1e-6

static int stride_of(double source_fps, double target_fps) {
  const double ratio = source_fps / target_fps;
  const double step = round(ratio);
  return step >= 2 && fabs(ratio - step) < 0.05 ? (int)step : 0;
}

int kx_resample_frames(int T, double source_fps, double target_fps) {
  const int step = stride_of(source_fps, target_fps);
  if (step)
    return (T + step - 1) / step;
  const double t = round((double)T * target_fps / source_fps);
  return t < 1 ? 1 : t > (double)INT32_MAX ? INT32_MAX : (int)t;
}

void kx_quat_slerp(const double q0[4], const double q1[4], double t, double out[4]) {
  double b[4], dot = 0.0;
  for (int i = 0; i < 4; i++) dot += q0[i] * q1[i];
  const double sign = dot < 0 ? -1.0 : 1.0;
  for (int i = 0; i < 4; i++) b[i] = sign * q1[i];
  dot = fmin(fabs(dot), 1.0);
  const double theta = acos(dot);
  double s0 = 1.0 - t, s1 = t; /* normalised lerp when nearly equal */
  if (theta >= SLERP_MIN_ANGLE) {
    const double st = sin(theta);
    s0 = sin((1.0 - t) * theta) / st;
    s1 = sin(t * theta) / st;
  }
  double n = 0.0;
  for (int i = 0; i < 4; i++) {
    out[i] = s0 * q0[i] + s1 * b[i];
    n += out[i] * out[i];
  }
  n = sqrt(n);
  if (!(n > 0.0)) { /* unreachable for unit inputs; keep the first */
    memcpy(out, q0, 4 * sizeof(double));
    return;
  }
  for (int i = 0; i < 4; i++) out[i] /= n;
}

/* Takes frame f of the source as frame k of the output, or blends f and f+1 by tau. */
static void resample_frame(int J, const float *loc, const float *root, int f0, int f1, double tau,
                           float *lo, float *ro) {
  for (int c = 0; c < 3; c++)
    ro[c] = (float)((1.0 - tau) * root[(size_t)f0 * 3 + c] + tau * root[(size_t)f1 * 3 + c]);
  for (int j = 0; j < J; j++) {
    const float *a = loc + ((size_t)f0 * J + j) * 9, *b = loc + ((size_t)f1 * J + j) * 9;
    float *o = lo + (size_t)j * 9;
    if (f0 == f1 || tau == 0.0) {
      memcpy(o, a, 9 * sizeof(float));
      continue;
    }
    double ma[9], mb[9], qa[4], qb[4], q[4], r[9];
    m3_from_f32(a, ma);
    m3_from_f32(b, mb);
    kx_mat3_to_quat(ma, qa);
    kx_mat3_to_quat(mb, qb);
    kx_quat_slerp(qa, qb, tau, q);
    kx_quat_to_mat3(q, r);
    m3_to_f32(r, o);
  }
}

static void drop_frame_extras(kx_motion *m, int T_old) {
  int k = 0;
  for (int i = 0; i < m->n_extras; i++) {
    kx_extra_array *e = &m->extras[i];
    if (e->ndim >= 1 && e->shape[0] == (uint64_t)T_old) {
      free(e->data);
      continue;
    }
    m->extras[k++] = *e;
  }
  m->n_extras = k;
}

int kx_motion_resample(kx_motion *m, double target_fps, kx_error *err) {
  if (!(target_fps > 0.0) || !isfinite(target_fps))
    return kx_fail(err, KX_E_BAD_REQUEST, "fps: must be a positive number, got %g", target_fps);
  const double source_fps = m->fps;
  if (!(source_fps > 0.0) || !isfinite(source_fps))
    return kx_fail(err, KX_E_BAD_REQUEST, "source fps: must be a positive number, got %g",
                   source_fps);
  const int T = m->T, J = m->J;
  const double raw = round((double)T * target_fps / source_fps);
  if (raw > KX_RESAMPLE_MAX_FRAMES)
    return kx_fail(err, KX_E_BAD_REQUEST, "fps: %g from %g Hz gives %.0f frames, too many",
                   target_fps, source_fps, raw);
  if ((raw < 1 ? 1 : raw) == T && fabs(source_fps - target_fps) < 1e-3)
    return kx_motion_complete(m, 1, err);

  const int step = stride_of(source_fps, target_fps);
  const int T2 = kx_resample_frames(T, source_fps, target_fps);
  const size_t nrot = (size_t)T2 * J * 9;
  float *block = malloc(sizeof(float) * (2 * nrot + (size_t)T2 * J * 3));
  float *root = malloc(sizeof(float) * 3 * (size_t)T2);
  if (!block || !root) {
    free(block);
    free(root);
    return kx_fail(err, KX_E_INTERNAL, "resample: out of memory for %d frames", T2);
  }
  for (int k = 0; k < T2; k++) {
    int f0, f1;
    double tau = 0.0;
    if (step) {
      f0 = f1 = k * step;
    } else {
      const double u = T2 > 1 ? (double)k * (T - 1) / (T2 - 1) : 0.0;
      f0 = (int)floor(u);
      if (f0 > T - 1)
        f0 = T - 1;
      f1 = f0 + 1 < T ? f0 + 1 : T - 1;
      tau = u - f0;
    }
    resample_frame(J, m->local_rot_mats, m->root_positions, f0, f1, tau, block + (size_t)k * J * 9,
                   root + (size_t)k * 3);
  }
  kx_motion_free_frames(m);
  m->block = block;
  m->local_rot_mats = block;
  m->global_rot_mats = block + nrot;
  m->posed_joints = block + 2 * nrot;
  m->root_positions = root;
  drop_frame_extras(m, T);
  m->T = T2;
  m->fps = target_fps;
  return kx_motion_complete(m, 1, err);
}
