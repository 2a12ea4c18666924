/* Resampling a motion to another frame rate, by Kimodo's rule
 * (resample_motion_dict_to_kimodo_fps): T' = max(1, round(T · target / source)); a rate
 * ratio within 0.05 of an integer n >= 2 takes every n-th frame (T' = ceil(T / n));
 * otherwise T' frames evenly spaced over [0, T-1], roots interpolated linearly and local
 * rotations by quaternion slerp. Then every derived field is recomputed at the new rate. */
#ifndef KX_RESAMPLE_H
#define KX_RESAMPLE_H

#include "common/kx_error.h"
#include "motion/motion.h"

/* Most frames a resampled motion may have. */
#define KX_RESAMPLE_MAX_FRAMES 10000000

/* Frames the rule gives for T frames from source_fps to target_fps. */
int kx_resample_frames(int T, double source_fps, double target_fps);

/* The rules kx_motion_resample holds T frames at source_fps to, to target_fps: both rates
 * within [KX_FPS_MIN, KX_FPS_MAX], at most KX_RESAMPLE_MAX_RATIO times the frames and
 * KX_RESAMPLE_MAX_FRAMES in all. 0, or -1 with *err naming the rule. */
int kx_resample_check(int T, double source_fps, double target_fps, kx_error *err);

/* Slerp of unit quaternions (w x y z), shortest arc; nearly equal ones (where Kimodo's
 * slerp divides 0 by its 1e-8 floor and returns a zero quaternion) take the normalised
 * lerp, so the result is always a unit quaternion. */
void kx_quat_slerp(const double q0[4], const double q1[4], double t, double out[4]);

/* Resamples m in place to target_fps (m->fps is the source rate) and recomputes global
 * rotations, positions and the derived fields (derive.h). Pass-through arrays with a frame
 * axis cannot follow and are dropped; the others are kept. The same rate only recomputes. */
int kx_motion_resample(kx_motion *m, double target_fps, kx_error *err);

/* The frames of kx_motion_resample alone: local rotations and root positions resampled,
 * global rotations and positions left for the caller to recompute, derived fields kept as
 * they were (of the old frames); *same = 1 when the rate keeps the frames (m untouched). */
int kx_motion_resample_frames(kx_motion *m, double target_fps, int *same, kx_error *err);

#endif
