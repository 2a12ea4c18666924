/* The fields Kimodo derives from local rotations and root positions (its
 * complete_motion_dict): global_rot_mats and posed_joints by FK, foot_contacts,
 * global_root_heading and smooth_root_pos. */
#ifndef KX_DERIVE_H
#define KX_DERIVE_H

#include <stdint.h>

#include "common/kx_error.h"
#include "motion/motion.h"

/* Velocity thresholds and heights of Kimodo's foot contact rule. */
#define KX_CONTACT_SPEED 0.15  /* m/s */
#define KX_CONTACT_HEIGHT 0.10 /* m */

/* Fewest frames the ADMM smoother can run on (its coarsest level needs 3 points); shorter
 * clips get smooth_root_pos = root_positions. */
#define KX_SMOOTH_MIN_FRAMES 5

/* Fills what m lacks: foot_contacts, global_root_heading, smooth_root_pos (given ones are
 * kept). With recompute, global_rot_mats and posed_joints are rebuilt from the local
 * rotations and every derived field is replaced. */
int kx_motion_complete(kx_motion *m, int recompute, kx_error *err);

/* [T,4] contacts for the first two left then the first two right foot joints:
 * |v| < 0.15 m/s and y < 0.10 m, v[t] = fps (p[t+1] - p[t]), v[T-1] = v[T-2]. */
void kx_derive_foot_contacts(const kx_skeleton *s, int T, double fps, const float *posed,
                             uint8_t *out);
/* [T,2] (cos a, sin a), a = atan2(d.z, -d.x), d = p[right hip] - p[left hip]. */
void kx_derive_heading(const kx_skeleton *s, int T, const float *posed, float *out);

/* smooth_root.c: y kept, x/z smoothed by Kimodo's multigrid ADMM smoother. */
int kx_smooth_root(int T, const float *root, float *out, kx_error *err);

#endif
