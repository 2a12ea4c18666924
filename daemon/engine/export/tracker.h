/* The tracker NPZ (mjlab's motion.npz, kx_export_tracker in formats.h): what its row in
 * the format table reserves. */
#ifndef KX_EXPORT_TRACKER_H
#define KX_EXPORT_TRACKER_H

#include "motion/g1_body.h"
#include "motion/g1_hinge.h"

/* bytes per source frame: its qpos row in double (and a byte saying whether it is read) */
#define KX_TRACKER_SOURCE_BYTES (KX_G1_QPOS * 8 + 1)
/* bytes per output frame: qpos and qvel in double; joint_pos, joint_vel, body_pos_w,
 * body_quat_w, body_lin_vel_w, body_ang_vel_w in float32 */
#define KX_TRACKER_FRAME_BYTES \
  ((KX_G1_QPOS + KX_G1_QVEL) * 8 + (2 * KX_G1_HINGES + KX_G1_BODIES * (3 + 4 + 3 + 3)) * 4)

#endif
