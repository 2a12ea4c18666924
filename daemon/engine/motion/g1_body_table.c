/* The G1's 30 bodies, copied from ../shared/kimodo/g1/g1.xml (Kimodo's MJCF; mjlab's
 * src/mjlab/asset_zoo/robots/unitree_g1/xmls/g1.xml and tests/data/g1/g1_mujoco22.xml have
 * the same <body pos quat> and joint axes): each <body> in document order (depth-first),
 * its parent, pos, quat and the axis of its one hinge (the joint classes' defaults). No
 * joint has a pos, so every hinge turns its body about the body's origin. The interop test
 * (tests/interop/mujoco_tracker.c) holds the table to MuJoCo's compiled model. */
#include <math.h>
#include <pthread.h>

#include "motion/g1_body.h"

static kx_g1_body bodies[KX_G1_BODIES] = {
    /* clang-format off */
    {"pelvis", "floating_base_joint", -1, {0, 0, 0.793}, {1, 0, 0, 0}, -1},
    {"left_hip_pitch_link", "left_hip_pitch_joint", 0, {0, 0.064452, -0.1027}, {1, 0, 0, 0}, 1},
    {"left_hip_roll_link", "left_hip_roll_joint", 1, {0, 0.052, -0.030465}, {0.996179, 0, -0.0873386, 0}, 0},
    {"left_hip_yaw_link", "left_hip_yaw_joint", 2, {0.025001, 0, -0.12412}, {1, 0, 0, 0}, 2},
    {"left_knee_link", "left_knee_joint", 3, {-0.078273, 0.0021489, -0.17734}, {0.996179, 0, 0.0873386, 0}, 1},
    {"left_ankle_pitch_link", "left_ankle_pitch_joint", 4, {0, -9.4445e-05, -0.30001}, {1, 0, 0, 0}, 1},
    {"left_ankle_roll_link", "left_ankle_roll_joint", 5, {0, 0, -0.017558}, {1, 0, 0, 0}, 0},
    {"right_hip_pitch_link", "right_hip_pitch_joint", 0, {0, -0.064452, -0.1027}, {1, 0, 0, 0}, 1},
    {"right_hip_roll_link", "right_hip_roll_joint", 7, {0, -0.052, -0.030465}, {0.996179, 0, -0.0873386, 0}, 0},
    {"right_hip_yaw_link", "right_hip_yaw_joint", 8, {0.025001, 0, -0.12412}, {1, 0, 0, 0}, 2},
    {"right_knee_link", "right_knee_joint", 9, {-0.078273, -0.0021489, -0.17734}, {0.996179, 0, 0.0873386, 0}, 1},
    {"right_ankle_pitch_link", "right_ankle_pitch_joint", 10, {0, 9.4445e-05, -0.30001}, {1, 0, 0, 0}, 1},
    {"right_ankle_roll_link", "right_ankle_roll_joint", 11, {0, 0, -0.017558}, {1, 0, 0, 0}, 0},
    {"waist_yaw_link", "waist_yaw_joint", 0, {0, 0, 0}, {1, 0, 0, 0}, 2},
    {"waist_roll_link", "waist_roll_joint", 13, {-0.0039635, 0, 0.044}, {1, 0, 0, 0}, 0},
    {"torso_link", "waist_pitch_joint", 14, {0, 0, 0}, {1, 0, 0, 0}, 1},
    {"left_shoulder_pitch_link", "left_shoulder_pitch_joint", 15, {0.0039563, 0.10022, 0.24778}, {0.990264, 0.139201, 1.38722e-05, -9.86868e-05}, 1},
    {"left_shoulder_roll_link", "left_shoulder_roll_joint", 16, {0, 0.038, -0.013831}, {0.990268, -0.139172, 0, 0}, 0},
    {"left_shoulder_yaw_link", "left_shoulder_yaw_joint", 17, {0, 0.00624, -0.1032}, {1, 0, 0, 0}, 2},
    {"left_elbow_link", "left_elbow_joint", 18, {0.015783, 0, -0.080518}, {1, 0, 0, 0}, 1},
    {"left_wrist_roll_link", "left_wrist_roll_joint", 19, {0.1, 0.00188791, -0.01}, {1, 0, 0, 0}, 0},
    {"left_wrist_pitch_link", "left_wrist_pitch_joint", 20, {0.038, 0, 0}, {1, 0, 0, 0}, 1},
    {"left_wrist_yaw_link", "left_wrist_yaw_joint", 21, {0.046, 0, 0}, {1, 0, 0, 0}, 2},
    {"right_shoulder_pitch_link", "right_shoulder_pitch_joint", 15, {0.0039563, -0.10021, 0.24778}, {0.990264, -0.139201, 1.38722e-05, 9.86868e-05}, 1},
    {"right_shoulder_roll_link", "right_shoulder_roll_joint", 23, {0, -0.038, -0.013831}, {0.990268, 0.139172, 0, 0}, 0},
    {"right_shoulder_yaw_link", "right_shoulder_yaw_joint", 24, {0, -0.00624, -0.1032}, {1, 0, 0, 0}, 2},
    {"right_elbow_link", "right_elbow_joint", 25, {0.015783, 0, -0.080518}, {1, 0, 0, 0}, 1},
    {"right_wrist_roll_link", "right_wrist_roll_joint", 26, {0.1, -0.00188791, -0.01}, {1, 0, 0, 0}, 0},
    {"right_wrist_pitch_link", "right_wrist_pitch_joint", 27, {0.038, 0, 0}, {1, 0, 0, 0}, 1},
    {"right_wrist_yaw_link", "right_wrist_yaw_joint", 28, {0.046, 0, 0}, {1, 0, 0, 0}, 2},
    /* clang-format on */
};

static pthread_once_t normalised = PTHREAD_ONCE_INIT;

/* MuJoCo's compiler normalises every body quaternion; so do we, once. */
static void normalise(void) {
  for (int b = 0; b < KX_G1_BODIES; b++) {
    double *q = bodies[b].quat;
    const double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    for (int k = 0; k < 4; k++) q[k] /= n;
  }
}

const kx_g1_body *kx_g1_body_table(void) {
  pthread_once(&normalised, normalise);
  return bodies;
}
