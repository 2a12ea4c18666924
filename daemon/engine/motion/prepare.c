#include "motion/prepare.h"

#include "motion/derive.h"
#include "motion/resample.h"

int kx_motion_prepare(kx_motion *m, const kx_prepare *p, kx_error *err) {
  if (p->resample_fps > 0)
    return kx_motion_resample(m, p->resample_fps, err) != 0 ? -1 : 0;
  if (p->complete)
    return kx_motion_complete(m, 0, err) != 0 ? -1 : 0;
  return 0;
}
