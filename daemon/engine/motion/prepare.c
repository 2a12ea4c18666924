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
