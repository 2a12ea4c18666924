/* G1 MuJoCo qpos CSV (Kimodo's MujocoQposConverter.to_qpos + save_csv), one row per frame:
 *   root position K·p_root, root quaternion w x y z of K·G_pelvis·Kᵀ (x y z w with csv_quat
 *   "xyzw", as BeyondMimic and mjlab read it), 29 hinge angles in the MJCF joint order
 *   (skeleton hinges table), K = kimodo_to_mujoco.
 *
 * Hinge angles: kx_g1_hinge_angle (g1_hinge.h) under g1_projection's rule, from the
 * motion's local rotations; not clamped to the joint ranges (Kimodo does not either).
 *
 * Root quaternion sign: Kimodo's matrix_to_quaternion keeps the candidate of the largest
 * magnitude component positive (so w >= 0 unless the pelvis is turned far enough that x, y
 * or z dominates, e.g. heading near 180°): kx_mat3_to_quat_kimodo picks the same candidate
 * from the same matrix expressions, then normalises (inputs are only orthonormal to 1e-3).
 *
 * Numbers are rounded to float32 (Kimodo's tensors are float32) and printed by kx_fmt_sig
 * with 9 significant digits (ties to even, trailing zeros dropped), enough for strtof to
 * give the same float back. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "export/formats.h"
#include "motion/g1_hinge.h"
#include "export/numfmt.h"
#include "export/qpos_csv.h"
#include "motion/rotation.h"

static const kx_g1_frames *prepare(const kx_motion *m, kx_error *err) {
  const kx_skeleton *s = m->skel;
  if (s == NULL || s->id != KX_SKEL_G1SKEL34) {
    kx_fail(err, KX_E_UNSUPPORTED_FORMAT,
            "formats: csv (G1 MuJoCo qpos) needs skeleton g1skel34, not %s",
            s ? s->name : "(none)");
    return NULL;
  }
  return kx_g1_frames_get();
}

void kx_qpos_row(const kx_motion *m, int t, const kx_g1_frames *g1, kx_g1_rule rule,
                 double row[KX_QPOS_COLUMNS]) {
  const double *K = g1->K;
  const int J = m->J;
  double p[3] = {m->root_positions[t * 3], m->root_positions[t * 3 + 1],
                 m->root_positions[t * 3 + 2]};
  kx_mat3_vec(K, p, row);
  double G[9], KG[9], R[9];
  kx_mat3_from_f32(m->global_rot_mats + (size_t)t * J * 9, G);
  kx_mat3_mul(K, G, KG);
  kx_mat3_mul_nt(KG, K, R);
  kx_mat3_to_quat_kimodo(R, row + 3);
  for (int i = 0; i < KX_G1_HINGES; i++) {
    const kx_g1_hinge_frame *h = &g1->h[i];
    row[7 + i] = kx_g1_hinge_angle_of(h, m->local_rot_mats + ((size_t)t * J + h->joint) * 9, rule);
  }
}

static int write_header(const kx_motion *m, int xyzw, kx_sink *sink, kx_error *err) {
  const char *root = xyzw ? "root_x,root_y,root_z,root_qx,root_qy,root_qz,root_qw"
                          : "root_x,root_y,root_z,root_qw,root_qx,root_qy,root_qz";
  if (kx_sink_write(sink, root, strlen(root), err) != 0)
    return -1;
  for (int i = 0; i < KX_G1_HINGES; i++) {
    const char *name = m->skel->hinges[i].mujoco_joint;
    if (kx_sink_write(sink, ",", 1, err) != 0 || kx_sink_write(sink, name, strlen(name), err) != 0)
      return -1;
  }
  return kx_sink_write(sink, "\n", 1, err);
}

kx_g1_rule kx_qpos_csv_rule(const kx_option_set *o) {
  return kx_options_choice(o, "g1_projection") == 1 ? KX_G1_RULE_EXACT : KX_G1_RULE_KIMODO;
}

int kx_export_qpos_csv(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err) {
  const kx_g1_rule rule = kx_qpos_csv_rule(o);
  const int xyzw = kx_options_choice(o, "csv_quat") == 1;
  const kx_g1_frames *g1 = prepare(m, err);
  if (g1 == NULL)
    return -1;
  if (kx_options_bool(o, "csv_header") && write_header(m, xyzw, sink, err) != 0)
    return -1;
  /* rows go out in chunks: one sink call per ~16 KiB */
  char buf[16384];
  size_t len = 0;
  for (int t = 0; t < m->T; t++) {
    double row[KX_QPOS_COLUMNS];
    kx_qpos_row(m, t, g1, rule, row);
    if (xyzw) { /* the trackers' order; the same values */
      const double w = row[3];
      memmove(row + 3, row + 4, 3 * sizeof(double));
      row[6] = w;
    }
    for (int c = 0; c < KX_QPOS_COLUMNS; c++) {
      len += kx_fmt_sig((double)(float)row[c], 9, buf + len);
      buf[len++] = c + 1 < KX_QPOS_COLUMNS ? ',' : '\n';
    }
    if (len > sizeof buf - KX_QPOS_COLUMNS * KX_FMT_SIG_MAX || t + 1 == m->T) {
      if (kx_sink_write(sink, buf, len, err) != 0)
        return -1;
      len = 0;
    }
  }
  return 0;
}
