/* Kimodo's complete_motion_dict on a built motion (derive.h). Joint groups are Kimodo's
 * skeleton definitions: the first two of left_foot_joints, of right_foot_joints, and
 * hip_joints_right_left. */
#include "motion/derive.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct joint_groups {
  kx_skel_id id;
  const char *feet[4]; /* left ankle, left toe, right ankle, right toe */
  const char *hips[2]; /* right, left */
} joint_groups;

static const joint_groups GROUPS[] = {
    {KX_SKEL_SOMA30,
     {"LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase"},
     {"RightLeg", "LeftLeg"}},
    {KX_SKEL_SOMA77,
     {"LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase"},
     {"RightLeg", "LeftLeg"}},
    {KX_SKEL_G1SKEL34,
     {"left_ankle_roll_skel", "left_toe_base", "right_ankle_roll_skel", "right_toe_base"},
     {"right_hip_pitch_skel", "left_hip_pitch_skel"}},
    {KX_SKEL_SMPLX22,
     {"left_ankle", "left_foot", "right_ankle", "right_foot"},
     {"right_hip", "left_hip"}},
};

static const joint_groups *groups_of(const kx_skeleton *s) {
  for (size_t i = 0; i < sizeof GROUPS / sizeof GROUPS[0]; i++)
    if (GROUPS[i].id == s->id)
      return &GROUPS[i];
  abort(); /* every skeleton has a row */
}

void kx_derive_foot_contacts(const kx_skeleton *s, int T, double fps, const float *posed,
                             uint8_t *out) {
  const joint_groups *g = groups_of(s);
  const int J = s->num_joints;
  for (int f = 0; f < 4; f++) {
    const int j = kx_skeleton_joint(s, g->feet[f]);
    for (int t = 0; t < T; t++) {
      /* the last frame takes the velocity before it; a single frame has none */
      int a = t < T - 1 ? t : t - 1;
      double v2 = 0.0;
      if (a >= 0)
        for (int c = 0; c < 3; c++) {
          double d = fps * ((double)posed[((size_t)(a + 1) * J + j) * 3 + c] -
                            (double)posed[((size_t)a * J + j) * 3 + c]);
          v2 += d * d;
        }
      const double y = posed[((size_t)t * J + j) * 3 + 1];
      out[(size_t)t * 4 + f] = sqrt(v2) < KX_CONTACT_SPEED && y < KX_CONTACT_HEIGHT;
    }
  }
}

void kx_derive_heading(const kx_skeleton *s, int T, const float *posed, float *out) {
  const joint_groups *g = groups_of(s);
  const int J = s->num_joints;
  const int r = kx_skeleton_joint(s, g->hips[0]), l = kx_skeleton_joint(s, g->hips[1]);
  for (int t = 0; t < T; t++) {
    const float *p = posed + (size_t)t * J * 3;
    double dx = (double)p[r * 3 + 0] - p[l * 3 + 0], dz = (double)p[r * 3 + 2] - p[l * 3 + 2];
    double a = atan2(dz, -dx);
    out[(size_t)t * 2 + 0] = (float)cos(a);
    out[(size_t)t * 2 + 1] = (float)sin(a);
  }
}

int kx_motion_complete(kx_motion *m, int recompute, kx_error *err) {
  const int T = m->T;
  const kx_skeleton *s = m->skel;
  if (recompute) {
    kx_motion_global_from_local(s, T, m->local_rot_mats, m->global_rot_mats);
    kx_motion_fk(s, T, m->global_rot_mats, m->root_positions, m->posed_joints);
  }
  if (recompute || !m->foot_contacts) {
    const int w = kx_motion_contacts_width(m);
    uint8_t *fc = malloc((size_t)T * 6);
    if (!fc)
      return kx_fail(err, KX_E_INTERNAL, "foot_contacts: out of memory");
    kx_derive_foot_contacts(s, T, m->fps, m->posed_joints, fc);
    if (w == 6) /* kept at its width: each toe end as its toe base */
      for (int t = T - 1; t >= 0; t--) {
        const uint8_t c[4] = {fc[t * 4], fc[t * 4 + 1], fc[t * 4 + 2], fc[t * 4 + 3]};
        uint8_t *o = fc + (size_t)t * 6;
        o[0] = c[0], o[1] = c[1], o[2] = c[1], o[3] = c[2], o[4] = c[3], o[5] = c[3];
      }
    free(m->foot_contacts);
    m->foot_contacts = fc;
    m->contacts_width = w;
  }
  if (recompute || !m->global_root_heading) {
    float *h = malloc(sizeof(float) * 2 * (size_t)T);
    if (!h)
      return kx_fail(err, KX_E_INTERNAL, "global_root_heading: out of memory");
    kx_derive_heading(s, T, m->posed_joints, h);
    free(m->global_root_heading);
    m->global_root_heading = h;
  }
  if (recompute || !m->smooth_root_pos) {
    float *sr = malloc(sizeof(float) * 3 * (size_t)T);
    if (!sr)
      return kx_fail(err, KX_E_INTERNAL, "smooth_root_pos: out of memory");
    if (kx_smooth_root(T, m->root_positions, sr, err) != 0) {
      free(sr);
      return -1;
    }
    free(m->smooth_root_pos);
    m->smooth_root_pos = sr;
  }
  return 0;
}
