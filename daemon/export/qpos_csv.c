/* G1 MuJoCo qpos CSV (Kimodo's MujocoQposConverter.to_qpos + save_csv), one row per frame:
 *   root position K·p_root, root quaternion w x y z of K·G_pelvis·Kᵀ (x y z w with csv_quat
 *   "xyzw", as BeyondMimic and mjlab read it), 29 hinge angles in the MJCF joint order
 *   (skeleton hinges table), K = kimodo_to_mujoco.
 *
 * Frames. Kimodo's G1 joint frames are MuJoCo's body frames in Kimodo axes: FK of
 * rest_pose_local_rots (= K^T Q K per body) gives MuJoCo's qpos = 0 pose, so a local rotation
 * the robot can reach is L = Qk·R(θ, a_k), Qk = Kᵀ Q K the body quaternion, a_k = Kᵀ u the MJCF
 * axis u in Kimodo axes. Hence L' = F·L with F = Qkᵀ = (Kᵀ Q K)ᵀ is the hinge rotation alone.
 *
 * Angle rules (per hinge, L = local rotation of its Kimodo joint):
 *   kimodo (default, what Kimodo writes): ax = atan2(L'21, L'22), ay = atan2(L'02, L'00),
 *     az = atan2(L'10, L'11); angle = (ax, ay, az)·a with a = F·a_k normalised. Where the
 *     body quaternion tilts the axis (hip roll, shoulder pitch) a is not the axis the hinge
 *     turns about, so these angles come out a few percent short.
 *   exact (g1_projection "exact"): q = quaternion of L' with q_w >= 0;
 *     angle = 2·atan2(q_xyz·a_k, q_w), the twist of L' about the hinge's own axis, i.e. the
 *     θ whose R(θ, a_k) is closest to L' (it maximises |<q, q(θ)>|); in (-π, π].
 *   Angles are not clamped to the joint ranges (Kimodo does not either).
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
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "formats.h"
#include "numfmt.h"
#include "qpos_csv.h"
#include "rotation.h"

#define KX_G1_HINGES 29

typedef struct hinge_prep {
  int joint;    /* kimodo joint index */
  double F[9];  /* (Kᵀ Q K)ᵀ */
  double ak[3]; /* hinge axis in Kimodo axes, in the body's own frame */
  double af[3]; /* F·ak normalised: Kimodo's projection weights */
} hinge_prep;

static void vec_normalise(double v[3]) {
  double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  if (n > 0.0)
    for (int i = 0; i < 3; i++) v[i] /= n;
}

/* The per-hinge constants depend only on the generated g1skel34 table (whose hinge count
 * and joint indices gen_skeletons.py checks), so they are computed once per process: a
 * constant, filled on first use. */
typedef struct g1_prep {
  double K[9];
  hinge_prep hp[KX_G1_HINGES];
} g1_prep;

static g1_prep kx_g1_prep;
static pthread_once_t kx_g1_prep_once = PTHREAD_ONCE_INIT;

static void g1_prep_init(void) {
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_G1SKEL34);
  double *K = kx_g1_prep.K;
  for (int r = 0; r < 3; r++)
    for (int c = 0; c < 3; c++) K[r * 3 + c] = s->kimodo_to_mujoco[r][c];
  double Kt[9];
  kx_mat3_transpose(K, Kt);
  for (int i = 0; i < KX_G1_HINGES; i++) {
    const kx_g1_hinge *h = &s->hinges[i];
    hinge_prep *hp = &kx_g1_prep.hp[i];
    hp->joint = h->kimodo_index;
    double Q[9], KtQ[9], Qk[9];
    kx_quat_to_mat3(h->body_quat_wxyz, Q); /* normalises, as MuJoCo and scipy do */
    kx_mat3_mul_tn(K, Q, KtQ);
    kx_mat3_mul(KtQ, K, Qk);
    kx_mat3_transpose(Qk, hp->F);
    /* Kᵀ u: MuJoCo x -> Kimodo z, y -> x, z -> y */
    kx_mat3_vec(Kt, h->axis_mujoco, hp->ak);
    vec_normalise(hp->ak);
    kx_mat3_vec(hp->F, hp->ak, hp->af);
    vec_normalise(hp->af);
  }
}

static const g1_prep *prepare(const kx_motion *m, kx_error *err) {
  const kx_skeleton *s = m->skel;
  if (s == NULL || s->id != KX_SKEL_G1SKEL34) {
    kx_fail(err, KX_E_UNSUPPORTED_FORMAT,
            "formats: csv (G1 MuJoCo qpos) needs skeleton g1skel34, not %s",
            s ? s->name : "(none)");
    return NULL;
  }
  pthread_once(&kx_g1_prep_once, g1_prep_init);
  return &kx_g1_prep;
}

static double angle_kimodo(const hinge_prep *h, const double Lp[9]) {
  /* a has exact zeros for untilted axes; skip those atan2s (0·finite adds nothing) */
  double a = 0.0;
  if (h->af[0] != 0.0)
    a += atan2(Lp[7], Lp[8]) * h->af[0];
  if (h->af[1] != 0.0)
    a += atan2(Lp[2], Lp[0]) * h->af[1];
  if (h->af[2] != 0.0)
    a += atan2(Lp[3], Lp[4]) * h->af[2];
  return a;
}

static double angle_exact(const hinge_prep *h, const double Lp[9]) {
  double q[4];
  kx_mat3_to_quat(Lp, q); /* w >= 0, so 2·atan2(·, w) lies in [-π, π] */
  double a = 2.0 * atan2(q[1] * h->ak[0] + q[2] * h->ak[1] + q[3] * h->ak[2], q[0]);
  /* -π and π are one rotation: report (-π, π]. Compared in float32, the precision the CSV
   * holds, so an angle within half a float32 step of -π (prints as -3.14159274) goes too. */
  if ((float)a <= (float)-M_PI)
    a += 2.0 * M_PI;
  return a;
}

static void frame_row(const kx_motion *m, int t, const double K[9], const hinge_prep *hp, int exact,
                      double row[KX_QPOS_COLUMNS]) {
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
    double L[9], Lp[9];
    kx_mat3_from_f32(m->local_rot_mats + ((size_t)t * J + hp[i].joint) * 9, L);
    kx_mat3_mul(hp[i].F, L, Lp);
    row[7 + i] = exact ? angle_exact(&hp[i], Lp) : angle_kimodo(&hp[i], Lp);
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

int kx_export_qpos_csv(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err) {
  const int exact = kx_options_choice(o, "g1_projection") == 1;
  const int xyzw = kx_options_choice(o, "csv_quat") == 1;
  const g1_prep *g1 = prepare(m, err);
  if (g1 == NULL)
    return -1;
  if (kx_options_bool(o, "csv_header") && write_header(m, xyzw, sink, err) != 0)
    return -1;
  /* rows go out in chunks: one sink call per ~16 KiB */
  char buf[16384];
  size_t len = 0;
  for (int t = 0; t < m->T; t++) {
    double row[KX_QPOS_COLUMNS];
    frame_row(m, t, g1->K, g1->hp, exact, row);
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
