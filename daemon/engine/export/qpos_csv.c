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
 * give the same float back.
 *
 * csv_layout "bones_seed" writes the same rows in BONES-SEED's columns (below). */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "export/formats.h"
#include "motion/euler_xyz.h"
#include "motion/g1_hinge.h"
#include "export/numfmt.h"
#include "export/qpos_csv.h"
#include "motion/rotation.h"

const kx_g1_frames *kx_qpos_csv_prepare(const kx_motion *m, kx_error *err) {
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
  kx_mat3_from_f32(m->angles_only ? m->root_rot_mats + (size_t)t * 9
                                  : m->global_rot_mats + (size_t)t * J * 9,
                   G);
  kx_mat3_mul(K, G, KG);
  kx_mat3_mul_nt(KG, K, R);
  kx_mat3_to_quat_kimodo(R, row + 3);
  if (m->hinge_angles && m->hinge_rule == (int)rule) { /* the reader's, of these rotations */
    memcpy(row + 7, m->hinge_angles + (size_t)t * KX_G1_HINGES, sizeof(double) * KX_G1_HINGES);
    return;
  }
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

/* ---- BONES-SEED G1 CSV (csv_layout "bones_seed"): the layout NVIDIA's BONES-SEED dataset ships
 * its G1 motions in, as ProtoMotions (data/scripts/convert_g1_csv_to_proto.py) and
 * soma-retargeter (soma_retargeter/io/csv.py) read and write it: a header
 *   Frame,root_translateX,root_translateY,root_translateZ,root_rotateX,root_rotateY,
 *   root_rotateZ,<MJCF joint>_dof x 29 (MJCF order)
 * then per frame its index (0, 1, ...), the root position in centimetres (MuJoCo axes, z up),
 * the root orientation as extrinsic X-Y-Z Euler angles in degrees (scipy's
 * as_euler("xyz", degrees=True)) and the 29 hinge angles in degrees.
 *
 * Each row is the Kimodo-layout row as that file holds it (kx_qpos_row, every value
 * rounded to float32) turned in double: metres x 100, the quaternion (normalised) to a
 * matrix to the angles, radians x 180/pi; so the two files of one motion agree to the
 * printing (9 significant digits, kx_fmt_sig). */
const char *const kx_bones_csv_root_columns[KX_BONES_ROOT_COLUMNS] = {
    "Frame",        "root_translateX", "root_translateY", "root_translateZ",
    "root_rotateX", "root_rotateY",    "root_rotateZ"};

static int write_bones_header(const kx_motion *m, kx_sink *sink, kx_error *err) {
  char buf[2048];
  size_t len = 0;
  for (int c = 0; c < KX_BONES_ROOT_COLUMNS; c++) {
    const size_t n = strlen(kx_bones_csv_root_columns[c]);
    memcpy(buf + len, kx_bones_csv_root_columns[c], n);
    len += n;
    buf[len++] = ',';
  }
  for (int i = 0; i < KX_G1_HINGES; i++) {
    const char *name = m->skel->hinges[i].mujoco_joint;
    const size_t n = strlen(name);
    if (len + n + sizeof KX_BONES_DOF_SUFFIX + 1 > sizeof buf)
      return kx_fail(err, KX_E_INTERNAL, "csv: BONES-SEED header longer than %zu bytes",
                     sizeof buf);
    memcpy(buf + len, name, n);
    memcpy(buf + len + n, KX_BONES_DOF_SUFFIX, sizeof KX_BONES_DOF_SUFFIX - 1);
    len += n + sizeof KX_BONES_DOF_SUFFIX - 1;
    buf[len++] = i + 1 < KX_G1_HINGES ? ',' : '\n';
  }
  return kx_sink_write(sink, buf, len, err);
}

/* The 35 values after Frame, from the Kimodo row (w x y z). */
static void bones_row(const double row[KX_QPOS_COLUMNS], double out[KX_QPOS_COLUMNS - 1]) {
  double f[KX_QPOS_COLUMNS];
  for (int c = 0; c < KX_QPOS_COLUMNS; c++) f[c] = (double)(float)row[c];
  for (int c = 0; c < 3; c++) out[c] = f[c] * 100.0;
  double R[9];
  kx_quat_to_mat3(f + 3, R);
  kx_mat3_to_euler_xyz_deg(R, out + 3);
  for (int i = 0; i < KX_G1_HINGES; i++) out[6 + i] = f[7 + i] * (180.0 / M_PI);
}

static size_t put_uint(unsigned v, char *out) {
  char d[16];
  size_t n = 0;
  do d[n++] = (char)('0' + v % 10);
  while ((v /= 10) != 0);
  for (size_t i = 0; i < n; i++) out[i] = d[n - 1 - i];
  return n;
}

kx_g1_rule kx_qpos_csv_rule(const kx_option_set *o) {
  return kx_options_choice(o, "g1_projection") == 1 ? KX_G1_RULE_EXACT : KX_G1_RULE_KIMODO;
}

int kx_export_qpos_csv(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err) {
  if (kx_options_choice(o, "csv_layout") == 1)
    return kx_export_bones_csv(m, o, sink, err);
  const kx_g1_rule rule = kx_qpos_csv_rule(o);
  const int xyzw = kx_options_choice(o, "csv_quat") == 1;
  const kx_g1_frames *g1 = kx_qpos_csv_prepare(m, err);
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

int kx_export_bones_csv(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err) {
  const kx_g1_rule rule = kx_qpos_csv_rule(o);
  const kx_g1_frames *g1 = kx_qpos_csv_prepare(m, err);
  if (g1 == NULL || write_bones_header(m, sink, err) != 0)
    return -1;
  char buf[16384]; /* one sink call per ~16 KiB */
  size_t len = 0;
  for (int t = 0; t < m->T; t++) {
    double row[KX_QPOS_COLUMNS], out[KX_QPOS_COLUMNS - 1];
    kx_qpos_row(m, t, g1, rule, row);
    bones_row(row, out);
    len += put_uint((unsigned)t, buf + len);
    for (int c = 0; c < KX_QPOS_COLUMNS - 1; c++) {
      buf[len++] = ',';
      len += kx_fmt_sig(out[c], 9, buf + len);
    }
    buf[len++] = '\n';
    if (len > sizeof buf - (KX_QPOS_COLUMNS + 1) * KX_FMT_SIG_MAX || t + 1 == m->T) {
      if (kx_sink_write(sink, buf, len, err) != 0)
        return -1;
      len = 0;
    }
  }
  return 0;
}
