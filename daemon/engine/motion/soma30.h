/* SOMA 30 -> 77, the frames of kx_motion_build's normalisation (build.c). */
#ifndef KX_SOMA30_H
#define KX_SOMA30_H

#include "motion/motion.h"

/* m's 77-joint arrays from the 30 validated local rotations l30, or (l30 NULL) the 30
 * global rotations g30, both T x 30 x 9 float32; m->root_positions is set. Allocates one
 * block for them (m->block). frames_unused: with g30 only, the 77-joint globals and posed
 * joints are left unset. par (may be NULL) makes the frames in chunks (kx_motion_build_par).
 * Returns 0, or -1 when out of memory. */
int kx_soma30_to_77(const kx_skeleton *in, int T, int frames_unused, const float *l30,
                    const float *g30, kx_motion_par_fn par, void *par_ctx, kx_motion *m);

#endif
