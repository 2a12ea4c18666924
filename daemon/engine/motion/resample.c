/* Resampling (resample.h). */
#include "motion/resample.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "motion/derive.h"
#include "motion/m3.h"
#include "motion/rotation.h"

/* below this angle between two quaternions slerp and normalised lerp agree to ~θ³ */
#define SLERP_MIN_ANGLE 1e-6

static int stride_of(double source_fps, double target_fps) {
  const double ratio = source_fps / target_fps;
  const double step = round(ratio);
  /* any rates: a ratio past int's range (or NaN) is no stride, never an int overflow */
  return step >= 2 && step <= (double)INT32_MAX && fabs(ratio - step) < 0.05 ? (int)step : 0;
}

int kx_resample_frames(int T, double source_fps, double target_fps) {
  const int step = stride_of(source_fps, target_fps);
  if (step)
    return (T + step - 1) / step;
  const double t = round((double)T * target_fps / source_fps);
  return !(t >= 1) ? 1 : t > (double)INT32_MAX ? INT32_MAX : (int)t; /* NaN: 1 */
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

/* The quaternions of the two source frames being blended, J each: output frames walk the
 * source forward, so a frame's quaternions are made once, not once per output frame. */
typedef struct frame_quats {
  int f[2];     /* source frame of each slot, -1 none */
  double *q[2]; /* [J][4] */
} frame_quats;

static void quats_of(int J, const float *loc, int f, double *q) {
  for (int j = 0; j < J; j++) {
    double m[9];
    m3_from_f32(loc + ((size_t)f * J + j) * 9, m);
    kx_mat3_to_quat(m, q + 4 * j);
  }
}

static void frame_quats_at(frame_quats *p, int J, const float *loc, int f0, int f1) {
  if (p->f[0] == f0 && p->f[1] == f1)
    return;
  if (p->f[1] == f0) { /* the pair moved on by one frame */
    double *t = p->q[0];
    p->q[0] = p->q[1], p->q[1] = t;
    p->f[0] = f0;
  } else if (p->f[0] != f0) {
    quats_of(J, loc, f0, p->q[0]);
    p->f[0] = f0;
  }
  quats_of(J, loc, f1, p->q[1]);
  p->f[1] = f1;
}

/* Takes frame f of the source as frame k of the output, or blends f and f+1 by tau. */
static void resample_frame(int J, const float *loc, const float *root, int f0, int f1, double tau,
                           frame_quats *fq, float *lo, float *ro) {
  for (int c = 0; c < 3; c++)
    ro[c] = (float)((1.0 - tau) * root[(size_t)f0 * 3 + c] + tau * root[(size_t)f1 * 3 + c]);
  if (f0 == f1 || tau == 0.0) {
    memcpy(lo, loc + (size_t)f0 * J * 9, (size_t)J * 9 * sizeof(float));
    return;
  }
  frame_quats_at(fq, J, loc, f0, f1);
  for (int j = 0; j < J; j++) {
    double q[4], r[9];
    kx_quat_slerp(fq->q[0] + 4 * j, fq->q[1] + 4 * j, tau, q);
    kx_quat_to_mat3(q, r);
    m3_to_f32(r, lo + (size_t)j * 9);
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

int kx_resample_check(int T, double source_fps, double target_fps, kx_error *err) {
  /* the daemon's bounds, for every caller (its parser refuses the same, earlier) */
  if (!(target_fps >= KX_FPS_MIN && target_fps <= KX_FPS_MAX))
    return kx_fail(err, KX_E_BAD_REQUEST, "fps: %g is outside [%g, %g]", target_fps, KX_FPS_MIN,
                   KX_FPS_MAX);
  if (!(source_fps >= KX_FPS_MIN && source_fps <= KX_FPS_MAX))
    return kx_fail(err, KX_E_BAD_REQUEST, "source fps: %g is outside [%g, %g]", source_fps,
                   KX_FPS_MIN, KX_FPS_MAX);
  if (target_fps > KX_RESAMPLE_MAX_RATIO * source_fps)
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "fps: %g Hz from %g Hz is more than %d times the source's frames", target_fps,
                   source_fps, KX_RESAMPLE_MAX_RATIO);
  const double raw = round((double)T * target_fps / source_fps);
  if (raw > KX_RESAMPLE_MAX_FRAMES)
    return kx_fail(err, KX_E_BAD_REQUEST, "fps: %g from %g Hz gives %.0f frames, too many",
                   target_fps, source_fps, raw);
  return 0;
}

int kx_motion_resample(kx_motion *m, double target_fps, kx_error *err) {
  int same = 0;
  if (kx_motion_resample_frames(m, target_fps, &same, err) != 0)
    return -1;
  return kx_motion_complete(m, 1, err);
}

int kx_motion_resample_frames(kx_motion *m, double target_fps, int *same, kx_error *err) {
  const double source_fps = m->fps;
  const int T = m->T, J = m->J;
  if (kx_resample_check(T, source_fps, target_fps, err) != 0)
    return -1;
  const double raw = round((double)T * target_fps / source_fps);
  *same = (raw < 1 ? 1 : raw) == T && fabs(source_fps - target_fps) < 1e-3;
  if (*same)
    return 0;

  const int step = stride_of(source_fps, target_fps);
  const int T2 = kx_resample_frames(T, source_fps, target_fps);
  const size_t nrot = (size_t)T2 * J * 9;
  float *block = malloc(sizeof(float) * (2 * nrot + (size_t)T2 * J * 3));
  float *root = malloc(sizeof(float) * 3 * (size_t)T2);
  double *quats = step ? NULL : malloc(sizeof(double) * 8 * (size_t)J);
  if (!block || !root || (!step && !quats)) {
    free(block);
    free(root);
    free(quats);
    return kx_fail(err, KX_E_INTERNAL, "resample: out of memory for %d frames", T2);
  }
  frame_quats fq = {{-1, -1}, {quats, quats ? quats + 4 * (size_t)J : NULL}};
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
    resample_frame(J, m->local_rot_mats, m->root_positions, f0, f1, tau, &fq,
                   block + (size_t)k * J * 9, root + (size_t)k * 3);
  }
  free(quats);
  kx_motion_free_frames(m);
  m->block = block;
  m->local_rot_mats = block;
  m->global_rot_mats = block + nrot;
  m->posed_joints = block + 2 * nrot;
  m->root_positions = root;
  drop_frame_extras(m, T);
  m->T = T2;
  m->fps = target_fps;
  return 0;
}
