#include "motion/prepare.h"

#include <stdlib.h>

#include "motion/derive.h"
#include "motion/resample.h"

/* Without the derived fields: a resampled motion gets its global rotations and positions
 * back (recomputed, as kx_motion_resample does, unless the builder made them from the same
 * locals) and loses the derived fields of its old frames. */
static int resample_underived(kx_motion *m, double fps, kx_error *err) {
  int same = 0;
  if (kx_motion_resample_frames(m, fps, &same, err) != 0)
    return -1;
  if (same && m->frames_derived)
    return 0;
  kx_motion_global_from_local(m->skel, m->T, m->local_rot_mats, m->global_rot_mats);
  kx_motion_fk(m->skel, m->T, m->global_rot_mats, m->root_positions, m->posed_joints);
  m->frames_derived = 1;
  if (same)
    return 0;
  free(m->foot_contacts);
  free(m->smooth_root_pos);
  free(m->global_root_heading);
  m->foot_contacts = NULL;
  m->smooth_root_pos = NULL;
  m->global_root_heading = NULL;
  return 0;
}

int kx_motion_prepare(kx_motion *m, const kx_prepare *p, kx_error *err) {
  if (p->resample_fps > 0 && p->underived)
    return resample_underived(m, p->resample_fps, err);
  if (p->resample_fps > 0)
    return kx_motion_resample(m, p->resample_fps, err) != 0 ? -1 : 0;
  if (p->complete && !p->underived)
    return kx_motion_complete(m, 0, err) != 0 ? -1 : 0;
  return 0;
}

/* a derived frame: foot contacts (6), heading (2 floats), smoothed root (3 floats) and
 * the smoothing's 16 doubles of work */
#define DERIVED_BYTES_PER_FRAME (6 + 8 + 12 + 128)

uint64_t kx_motion_prepare_bytes(const kx_motion *m, const kx_prepare *p, int *T_after) {
  *T_after = m->T;
  if (p->resample_fps > 0) {
    kx_error ignored;
    if (kx_resample_check(m->T, m->fps, p->resample_fps, &ignored) != 0)
      return 0;
    const uint64_t T2 = (uint64_t)kx_resample_frames(m->T, m->fps, p->resample_fps);
    const uint64_t J = (uint64_t)m->J;
    *T_after = (int)T2;
    /* local and global rotations and positions, roots, two frames' quaternions */
    return T2 * (J * 21 * sizeof(float) + 12 + DERIVED_BYTES_PER_FRAME) + 64 * J;
  }
  return p->complete ? (uint64_t)m->T * DERIVED_BYTES_PER_FRAME : 0;
}
