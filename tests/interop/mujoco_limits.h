/* mujoco_replay's orientation limits: per G1 body and example clip, the largest error the
 * default (kimodo) rule was measured to make, and the limit that gives. */
#ifndef KX_MUJOCO_LIMITS_H
#define KX_MUJOCO_LIMITS_H

#include <math.h>
#include <stddef.h>
#include <string.h>

/* Orientation limits per body, degrees, for the default (kimodo) rule: the largest error
 * measured on each G1 example (max over frames of the angle between MuJoCo's xmat and K·G·Kᵀ:
 * what the 1-DoF projection of 3-DoF locals loses) plus a margin of 10 % + 1 degree. A clip of
 * another name gets the largest over the examples. Per clip, because one clip's worst (the
 * left wrist yaw of g1-01, 31 degrees) would hide a negated wrist column in the others. A
 * negated hinge column turns its body by 2|θ| against the replay; --mutations checks that
 * every column over 10 degrees fails. */
#define ROT_MARGIN(measured) ((measured)*1.10 + 1.0)
#define N_EXAMPLES 4
static const char *const rot_clips[N_EXAMPLES] = {"g1-01_single_text_prompt",
                                                  "g1-03_full_body_keyframes", "g1-05_root_path",
                                                  "g1-07_text_terrain"};
typedef struct rot_limit {
  const char *body;
  double measured_deg[N_EXAMPLES];
} rot_limit;
static const rot_limit rot_limits[] = {
    {"pelvis", {0.005, 0.005, 0.005, 0.005}}, /* also held to 0.005 deg on its own */
    {"left_hip_pitch_link", {0.493, 0.289, 0.197, 0.218}},
    {"left_hip_roll_link", {4.464, 2.811, 1.501, 1.735}},
    {"left_hip_yaw_link", {4.465, 2.798, 1.357, 1.694}},
    {"left_knee_link", {4.127, 2.728, 1.561, 1.714}},
    {"left_ankle_pitch_link", {4.197, 2.823, 1.514, 1.667}},
    {"left_ankle_roll_link", {5.250, 3.063, 2.307, 2.843}},
    {"right_hip_pitch_link", {0.365, 0.238, 0.290, 0.262}},
    {"right_hip_roll_link", {3.022, 3.328, 1.729, 1.508}},
    {"right_hip_yaw_link", {2.976, 3.442, 1.770, 1.698}},
    {"right_knee_link", {3.157, 3.577, 2.077, 1.347}},
    {"right_ankle_pitch_link", {3.050, 3.547, 1.893, 1.515}},
    {"right_ankle_roll_link", {3.003, 3.683, 3.383, 1.644}},
    {"waist_yaw_link", {1.181, 0.361, 0.093, 0.245}},
    {"waist_roll_link", {4.073, 1.123, 1.116, 1.156}},
    {"torso_link", {4.041, 1.125, 1.086, 1.319}},
    {"left_shoulder_pitch_link", {6.544, 3.621, 1.268, 2.310}},
    {"left_shoulder_roll_link", {10.156, 2.816, 2.150, 3.559}},
    {"left_shoulder_yaw_link", {13.240, 3.236, 2.239, 3.492}},
    {"left_elbow_link", {12.441, 3.329, 2.212, 3.429}},
    {"left_wrist_roll_link", {16.319, 5.623, 2.600, 4.460}},
    {"left_wrist_pitch_link", {16.471, 5.569, 2.580, 4.477}},
    {"left_wrist_yaw_link", {31.127, 9.025, 3.312, 4.302}},
    {"right_shoulder_pitch_link", {5.525, 1.835, 1.763, 1.611}},
    {"right_shoulder_roll_link", {6.354, 2.541, 1.940, 2.104}},
    {"right_shoulder_yaw_link", {5.895, 2.443, 1.958, 2.000}},
    {"right_elbow_link", {6.469, 2.441, 1.971, 1.965}},
    {"right_wrist_roll_link", {6.756, 3.073, 2.548, 2.120}},
    {"right_wrist_pitch_link", {6.905, 3.123, 2.614, 2.137}},
    {"right_wrist_yaw_link", {13.168, 5.702, 2.904, 3.199}},
};

static inline double rot_limit_of(const char *clip, const char *body) {
  int c = -1;
  for (int k = 0; k < N_EXAMPLES; k++)
    if (clip && strcmp(rot_clips[k], clip) == 0)
      c = k;
  for (size_t i = 0; i < sizeof rot_limits / sizeof rot_limits[0]; i++) {
    if (strcmp(rot_limits[i].body, body) != 0)
      continue;
    double m = 0;
    for (int k = 0; k < N_EXAMPLES; k++)
      if (c < 0 || k == c)
        m = fmax(m, rot_limits[i].measured_deg[k]);
    return ROT_MARGIN(m);
  }
  return -1;
}

#endif
