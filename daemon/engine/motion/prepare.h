/* The one step a sample takes between being built (or imported) and being exported, the
 * same for the daemon and the CLI: resampled when a rate is asked for (which recomputes
 * every derived field at the new rate, as Kimodo's conversion does), else, when asked,
 * given the derived fields it lacks. */
#ifndef KX_MOTION_PREPARE_H
#define KX_MOTION_PREPARE_H

#include <stdint.h>

#include "common/kx_error.h"
#include "motion/motion.h"

typedef struct kx_prepare {
  double resample_fps; /* > 0: resample to this rate (resample.h) */
  int complete;        /* without resampling: derive the missing fields (derive.h) */
  /* 1: no format to be written reads the derived fields (kx_format_desc.reads_derived):
   * neither completed nor recomputed; resampling drops the old ones */
  int underived;
} kx_prepare;

/* Prepares m in place. Returns 0, or -1 with *err set (m is then left for the caller to
 * free). */
int kx_motion_prepare(kx_motion *m, const kx_prepare *p, kx_error *err);

/* An upper bound of what kx_motion_prepare(m, p) allocates beyond what m holds: the
 * resampled frames built while m's are held, the derived fields and their work; the frames
 * m has after it in *T_after. 0 when the resampling will be refused (nothing is
 * allocated then). */
uint64_t kx_motion_prepare_bytes(const kx_motion *m, const kx_prepare *p, int *T_after);

#endif
