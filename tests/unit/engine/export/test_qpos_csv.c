/* G1 MuJoCo qpos CSV exporter: the default (Kimodo) and exact rules against the numpy
 * reference frames (tests/data/reference/csv, made by tests/tools/kimodo_g1_ref.py), the
 * header option (the float formatter: test_numfmt.c), synthetic hinge poses whose angles are
 * known, the root quaternion's sign convention, and refusal for other skeletons. */
#include <float.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "export/formats.h"
#include "motion/motion.h"
#include "import/npz_read.h"
#include "export/numfmt.h"
#include "export/qpos_csv.h"
#include "motion/rotation.h"
#include "motion/skeleton.h"
#include "testutil.h"

#define NCOL KX_QPOS_COLUMNS

/* The format options the exporters get; reset wherever a test makes its motion. */
static kx_option_set opts;

static const char *const clips[] = {"g1-01_single_text_prompt", "g1-03_full_body_keyframes",
                                    "g1-05_root_path", "g1-07_text_terrain"};

/* MJCF document order of g1.xml's hinges, written out independently of the tables */
static const char *const mujoco_joints[29] = {
    "left_hip_pitch_joint",      "left_hip_roll_joint",        "left_hip_yaw_joint",
    "left_knee_joint",           "left_ankle_pitch_joint",     "left_ankle_roll_joint",
    "right_hip_pitch_joint",     "right_hip_roll_joint",       "right_hip_yaw_joint",
    "right_knee_joint",          "right_ankle_pitch_joint",    "right_ankle_roll_joint",
    "waist_yaw_joint",           "waist_roll_joint",           "waist_pitch_joint",
    "left_shoulder_pitch_joint", "left_shoulder_roll_joint",   "left_shoulder_yaw_joint",
    "left_elbow_joint",          "left_wrist_roll_joint",      "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",      "right_shoulder_pitch_joint", "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",  "right_elbow_joint",          "right_wrist_roll_joint",
    "right_wrist_pitch_joint",   "right_wrist_yaw_joint"};

/* ---- motions ----------------------------------------------------------- */

static void motion_alloc(kx_motion *m, const kx_skeleton *s, int T) {
  memset(m, 0, sizeof *m);
  kx_options_init(&opts);
  m->skel = s;
  m->input_skeleton = s->id;
  m->T = T;
  m->J = s->num_joints;
  m->fps = 30.0;
  size_t n = (size_t)T * m->J;
  m->local_rot_mats = calloc(n * 9, sizeof(float));
  m->global_rot_mats = calloc(n * 9, sizeof(float));
  m->posed_joints = calloc(n * 3, sizeof(float));
  m->root_positions = calloc((size_t)T * 3, sizeof(float));
  assert_non_null(m->local_rot_mats);
  assert_non_null(m->global_rot_mats);
  assert_non_null(m->posed_joints);
  assert_non_null(m->root_positions);
}

/* The example clip as the daemon sees it: locals derived from the globals, root from
 * posed_joints[:, 0]. */
static void load_clip(const char *clip, kx_motion *m) {
  char path[1024];
  snprintf(path, sizeof path, "%s/examples/%s/motion.npz", kx_test_data_dir(), clip);
  kx_npz z;
  kx_error err;
  if (kx_npz_read_file(path, &z, &err) != 0)
    fail_msg("%s: %s", path, err.message);
  const kx_npz_array *g = kx_npz_get(&z, "global_rot_mats");
  const kx_npz_array *p = kx_npz_get(&z, "posed_joints");
  assert_non_null(g);
  assert_non_null(p);
  assert_string_equal(g->descr, "<f4");
  assert_int_equal(g->shape[1], 34);
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_G1SKEL34);
  int T = (int)g->shape[0];
  motion_alloc(m, s, T);
  memcpy(m->global_rot_mats, g->data, (size_t)T * 34 * 9 * sizeof(float));
  memcpy(m->posed_joints, p->data, (size_t)T * 34 * 3 * sizeof(float));
  for (int t = 0; t < T; t++)
    memcpy(m->root_positions + t * 3, m->posed_joints + (size_t)t * 34 * 3, 3 * sizeof(float));
  kx_motion_local_from_global(s, T, m->global_rot_mats, m->local_rot_mats);
  kx_npz_free(&z);
}

/* ---- CSV text ---------------------------------------------------------- */

typedef struct table {
  int rows;
  double (*v)[NCOL];
  char *header; /* first line when it is not numeric, else NULL */
} table;

static char *export_text(const kx_motion *m, size_t *len_out) {
  kx_mem_sink ms;
  kx_mem_sink_init(&ms);
  kx_error err;
  if (kx_export_qpos_csv(m, &opts, &ms.base, &err) != 0)
    fail_msg("export: %s", err.message);
  char *s = malloc(ms.len + 1);
  assert_non_null(s);
  memcpy(s, ms.data, ms.len);
  s[ms.len] = '\0';
  if (len_out)
    *len_out = ms.len;
  kx_mem_sink_release(&ms);
  return s;
}

/* Strict parse: every row exactly NCOL numbers separated by ',', ending in '\n'. Each value
 * must also be what the formatter prints for its float32 (so it reads back as that float). */
static table parse_csv(const char *text) {
  table t = {0, NULL, NULL};
  size_t cap = 0;
  const char *p = text;
  if (*p && !(*p == '-' || (*p >= '0' && *p <= '9'))) {
    const char *nl = strchr(p, '\n');
    assert_non_null(nl);
    t.header = strndup(p, (size_t)(nl - p));
    p = nl + 1;
  }
  while (*p) {
    if ((size_t)t.rows == cap) {
      cap = cap ? cap * 2 : 64;
      t.v = realloc(t.v, cap * sizeof *t.v);
      assert_non_null(t.v);
    }
    for (int c = 0; c < NCOL; c++) {
      char *end;
      double d = strtod(p, &end);
      if (end == p)
        fail_msg("row %d col %d: not a number: %.20s", t.rows, c, p);
      float f = strtof(p, NULL);
      char again[KX_FMT_SIG_MAX];
      size_t n = kx_fmt_sig(f, 9, again);
      if ((size_t)(end - p) != n || memcmp(again, p, n) != 0)
        fail_msg("row %d col %d: '%.*s' is not the canonical text of its float32 ('%s')", t.rows, c,
                 (int)(end - p), p, again);
      t.v[t.rows][c] = d;
      char want = c + 1 < NCOL ? ',' : '\n';
      if (*end != want)
        fail_msg("row %d col %d: expected '%s' after the value", t.rows, c,
                 want == ',' ? "," : "\\n");
      p = end + 1;
    }
    t.rows++;
  }
  return t;
}

static void table_free(table *t) {
  free(t->v);
  free(t->header);
}

/* Reference file: '#' comment lines, then "frame,36 values" per line. */
static int read_reference(const char *clip, const char *rule, int frames[256],
                          double (*vals)[NCOL]) {
  char path[1024];
  snprintf(path, sizeof path, "%s/reference/csv/%s.%s.csv", kx_test_data_dir(), clip, rule);
  FILE *f = fopen(path, "r");
  if (!f)
    fail_msg("cannot open %s", path);
  char line[4096];
  int n = 0;
  while (fgets(line, sizeof line, f)) {
    if (line[0] == '#' || line[0] == '\n')
      continue;
    assert_true(n < 256);
    char *p = line, *end;
    frames[n] = (int)strtol(p, &end, 10);
    for (int c = 0; c < NCOL; c++) {
      assert_true(*end == ',');
      p = end + 1;
      vals[n][c] = strtod(p, &end);
      assert_true(end != p);
    }
    n++;
  }
  fclose(f);
  assert_true(n > 5);
  return n;
}

static void check_clip(const char *clip, int exact) {
  kx_motion m;
  load_clip(clip, &m);
  kx_options_set_choice(&opts, "g1_projection", exact ? "exact" : "kimodo", NULL);
  char *text = export_text(&m, NULL);
  table t = parse_csv(text);
  assert_null(t.header);
  assert_int_equal(t.rows, m.T);

  static int frames[256];
  static double ref[256][NCOL];
  int n = read_reference(clip, exact ? "exact" : "kimodo", frames, ref);
  double worst_ang = 0, worst_pos = 0, worst_q = 0;
  for (int i = 0; i < n; i++) {
    assert_true(frames[i] >= 0 && frames[i] < t.rows);
    const double *got = t.v[frames[i]];
    for (int c = 0; c < NCOL; c++) {
      double d = fabs(got[c] - ref[i][c]);
      if (c < 3) {
        if (d > worst_pos)
          worst_pos = d;
        if (d > 1e-6)
          fail_msg("%s frame %d col %d: %.9g vs reference %.9g", clip, frames[i], c, got[c],
                   ref[i][c]);
      } else if (c < 7) {
        if (d > worst_q)
          worst_q = d;
        if (d > 1e-6)
          fail_msg("%s frame %d quat %d: %.9g vs reference %.9g", clip, frames[i], c, got[c],
                   ref[i][c]);
      } else {
        if (d > worst_ang)
          worst_ang = d;
        if (d > 1e-5)
          fail_msg("%s frame %d %s: %.9g vs reference %.9g", clip, frames[i], mujoco_joints[c - 7],
                   got[c], ref[i][c]);
      }
    }
  }
  for (int r = 0; r < t.rows; r++) {
    const double *q = t.v[r] + 3;
    double norm = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    if (fabs(norm - 1.0) > 1e-5)
      fail_msg("%s row %d: quaternion norm %.9g", clip, r, norm);
  }
  printf("  %s %-6s %d frames vs reference: max |d| pos %.2g m, quat %.2g, angle %.2g rad\n", clip,
         exact ? "exact" : "kimodo", n, worst_pos, worst_q, worst_ang);
  table_free(&t);
  free(text);
  kx_motion_free(&m);
}

static void test_reference_kimodo(void **state) {
  (void)state;
  for (size_t i = 0; i < sizeof clips / sizeof clips[0]; i++) check_clip(clips[i], 0);
}

static void test_reference_exact(void **state) {
  (void)state;
  for (size_t i = 0; i < sizeof clips / sizeof clips[0]; i++) check_clip(clips[i], 1);
}

static void test_header(void **state) {
  (void)state;
  kx_motion m;
  load_clip(clips[0], &m);
  char *plain = export_text(&m, NULL);
  kx_options_set_bool(&opts, "csv_header", 1, NULL);
  char *with = export_text(&m, NULL);
  char want[2048] = "root_x,root_y,root_z,root_qw,root_qx,root_qy,root_qz";
  for (int i = 0; i < 29; i++) {
    strcat(want, ",");
    strcat(want, mujoco_joints[i]);
  }
  strcat(want, "\n");
  size_t hl = strlen(want);
  assert_true(strncmp(with, want, hl) == 0);
  assert_string_equal(with + hl, plain); /* the rows are unchanged */
  table t = parse_csv(with);
  assert_non_null(t.header);
  assert_int_equal(t.rows, m.T);
  /* 36 names */
  int commas = 0;
  for (const char *p = t.header; *p; p++) commas += *p == ',';
  assert_int_equal(commas + 1, NCOL);
  table_free(&t);
  free(plain);
  free(with);
  kx_motion_free(&m);
}

static uint64_t rng_next(uint64_t *s) {
  *s ^= *s << 13;
  *s ^= *s >> 7;
  *s ^= *s << 17;
  return *s;
}


/* csv_quat "xyzw": the same rows with root_qw after root_qz, and the header to match. */
static void test_quat_xyzw(void **state) {
  (void)state;
  kx_motion m;
  load_clip(clips[1], &m);
  kx_options_set_bool(&opts, "csv_header", 1, NULL);
  char *def = export_text(&m, NULL);
  kx_options_set_choice(&opts, "csv_quat", "xyzw", NULL);
  char *xyzw = export_text(&m, NULL);
  kx_options_init(&opts);
  table a = parse_csv(def), b = parse_csv(xyzw);
  assert_int_equal(b.rows, a.rows);
  assert_non_null(strstr(b.header, "root_z,root_qx,root_qy,root_qz,root_qw,left_hip_pitch"));
  assert_string_equal(strchr(strstr(b.header, "root_qw"), ','),
                      strchr(strstr(a.header, "root_qz"), ','));
  static const int from[NCOL - 29] = {0, 1, 2, 4, 5, 6, 3};
  for (int t = 0; t < a.rows; t++)
    for (int c = 0; c < NCOL; c++) {
      double want = c < 7 ? a.v[t][from[c]] : a.v[t][c];
      if (b.v[t][c] != want)
        fail_msg("row %d col %d: %.9g, want %.9g", t, c, b.v[t][c], want);
    }
  kx_error err = {0};
  assert_int_equal(kx_options_set_choice(&opts, "csv_quat", "wzyx", &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  assert_non_null(strstr(err.message, "csv_quat"));
  table_free(&a);
  table_free(&b);
  free(def);
  free(xyzw);
  kx_motion_free(&m);
}

/* Kimodo axes of MuJoCo's basis: K^T u */
static void mj_axis_to_kimodo(const kx_skeleton *s, const double u[3], double a[3]) {
  for (int c = 0; c < 3; c++)
    a[c] = s->kimodo_to_mujoco[0][c] * u[0] + s->kimodo_to_mujoco[1][c] * u[1] +
           s->kimodo_to_mujoco[2][c] * u[2];
}

/* Poses the robot can reach: L = rest_pose_local_rots[j] · R(θ, a_k). The exact rule must
 * give θ back; Kimodo's rule gives θ on untilted hinges and θ·(a·a_k) on the four tilted
 * ones (hip roll, shoulder pitch), where its weights a = F a_k differ from the true axis. */
/* Half turns about each hinge axis: the exact rule reports them at the top of its range,
 * (-π, π], never below -π or above π (-π and π are one rotation). */
static void test_exact_half_turn(void **state) {
  (void)state;
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_G1SKEL34);
  const int T = 2, J = s->num_joints;
  kx_motion m;
  motion_alloc(&m, s, T);
  for (int t = 0; t < T; t++) {
    for (int j = 0; j < J; j++)
      memcpy(m.local_rot_mats + ((size_t)t * J + j) * 9, s->rest_pose_local_rots[j],
             9 * sizeof(float));
    for (int i = 0; i < 29; i++) {
      const kx_g1_hinge *h = &s->hinges[i];
      double ak[3], rest[9], Rh[9], L[9];
      mj_axis_to_kimodo(s, h->axis_mujoco, ak);
      for (int c = 0; c < 3; c++) ak[c] *= t == 0 ? M_PI : -M_PI;
      kx_axis_angle_to_mat3(ak, Rh);
      kx_mat3_from_f32(s->rest_pose_local_rots[h->kimodo_index], rest);
      kx_mat3_mul(rest, Rh, L);
      kx_mat3_to_f32(L, m.local_rot_mats + ((size_t)t * J + h->kimodo_index) * 9);
    }
  }
  kx_motion_global_from_local(s, T, m.local_rot_mats, m.global_rot_mats);
  kx_options_set_choice(&opts, "g1_projection", "exact", NULL);
  char *text = export_text(&m, NULL);
  table ex = parse_csv(text);
  free(text);
  assert_int_equal(ex.rows, T);
  for (int t = 0; t < T; t++)
    for (int i = 0; i < 29; i++) {
      double a = ex.v[t][7 + i];
      /* the CSV holds float32: π rounds to 3.14159274 > M_PI, so compare in float32 */
      if (!((float)a > (float)-M_PI && (float)a <= (float)M_PI) || fabs(fabs(a) - M_PI) > 1e-6)
        fail_msg("%s half turn %d: %.9g outside (-pi, pi]", s->hinges[i].mujoco_joint, t, a);
    }
  table_free(&ex);
  kx_motion_free(&m);
}

static void test_reachable_pose(void **state) {
  (void)state;
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_G1SKEL34);
  const int T = 40, J = s->num_joints;
  kx_motion m;
  motion_alloc(&m, s, T);
  static double theta[40][29];
  uint64_t rs = 12345;
  for (int t = 0; t < T; t++) {
    for (int j = 0; j < J; j++)
      memcpy(m.local_rot_mats + ((size_t)t * J + j) * 9, s->rest_pose_local_rots[j],
             9 * sizeof(float));
    /* the root: any rotation */
    double aa[3], R[9];
    for (int c = 0; c < 3; c++)
      aa[c] = ((double)(rng_next(&rs) >> 11) / 9007199254740992.0 - 0.5) * 4.0;
    kx_axis_angle_to_mat3(aa, R);
    kx_mat3_to_f32(R, m.local_rot_mats + (size_t)t * J * 9);
    for (int i = 0; i < 29; i++) {
      const kx_g1_hinge *h = &s->hinges[i];
      double th = ((double)(rng_next(&rs) >> 11) / 9007199254740992.0 - 0.5) * 3.0;
      theta[t][i] = th;
      double ak[3], rest[9], Rh[9], L[9];
      mj_axis_to_kimodo(s, h->axis_mujoco, ak);
      for (int c = 0; c < 3; c++) ak[c] *= th;
      kx_axis_angle_to_mat3(ak, Rh);
      kx_mat3_from_f32(s->rest_pose_local_rots[h->kimodo_index], rest);
      kx_mat3_mul(rest, Rh, L);
      kx_mat3_to_f32(L, m.local_rot_mats + ((size_t)t * J + h->kimodo_index) * 9);
    }
    m.root_positions[t * 3 + 0] = 0.1f * (float)t;
    m.root_positions[t * 3 + 1] = 0.8f;
    m.root_positions[t * 3 + 2] = -0.05f * (float)t;
  }
  kx_motion_global_from_local(s, T, m.local_rot_mats, m.global_rot_mats);

  kx_options_set_choice(&opts, "g1_projection", "exact", NULL);
  char *text = export_text(&m, NULL);
  table ex = parse_csv(text);
  free(text);
  kx_options_set_choice(&opts, "g1_projection", "kimodo", NULL);
  text = export_text(&m, NULL);
  table km = parse_csv(text);
  free(text);
  assert_int_equal(ex.rows, T);
  assert_int_equal(km.rows, T);

  int tilted = 0;
  for (int i = 0; i < 29; i++) {
    const kx_g1_hinge *h = &s->hinges[i];
    double ak[3], Q[9];
    mj_axis_to_kimodo(s, h->axis_mujoco, ak);
    /* F a_k with F = (K^T Q K)^T: in Kimodo axes, Q's rotation is K^T Q K */
    kx_quat_to_mat3(h->body_quat_wxyz, Q);
    double Kd[9], KtQ[9], Qk[9];
    for (int r = 0; r < 3; r++)
      for (int c = 0; c < 3; c++) Kd[r * 3 + c] = s->kimodo_to_mujoco[r][c];
    kx_mat3_mul_tn(Kd, Q, KtQ);
    kx_mat3_mul(KtQ, Kd, Qk);
    /* F a_k = Qkᵀ a_k */
    double Fa[3] = {Qk[0] * ak[0] + Qk[3] * ak[1] + Qk[6] * ak[2],
                    Qk[1] * ak[0] + Qk[4] * ak[1] + Qk[7] * ak[2],
                    Qk[2] * ak[0] + Qk[5] * ak[1] + Qk[8] * ak[2]};
    double cosine = Fa[0] * ak[0] + Fa[1] * ak[1] + Fa[2] * ak[2];
    if (cosine < 0.9999)
      tilted++;
    for (int t = 0; t < T; t++) {
      double th = theta[t][i];
      if (fabs(ex.v[t][7 + i] - th) > 2e-6)
        fail_msg("exact %s frame %d: %.9g, posed %.9g", h->mujoco_joint, t, ex.v[t][7 + i], th);
      if (fabs(km.v[t][7 + i] - th * cosine) > 2e-6)
        fail_msg("kimodo %s frame %d: %.9g, expected %.9g", h->mujoco_joint, t, km.v[t][7 + i],
                 th * cosine);
    }
  }
  assert_int_equal(tilted, 4);

  /* root: position K p, quaternion rebuilds K G0 K^T, unit norm */
  for (int t = 0; t < T; t++) {
    const double *row = ex.v[t];
    assert_true(fabs(row[0] - (double)m.root_positions[t * 3 + 2]) < 1e-7); /* x <- Kimodo z */
    assert_true(fabs(row[1] - (double)m.root_positions[t * 3 + 0]) < 1e-7); /* y <- Kimodo x */
    assert_true(fabs(row[2] - (double)m.root_positions[t * 3 + 1]) < 1e-7); /* z <- Kimodo y */
    double q[4] = {row[3], row[4], row[5], row[6]}, Rq[9], G[9], KG[9], Rm[9], Kd[9];
    for (int r = 0; r < 3; r++)
      for (int c = 0; c < 3; c++) Kd[r * 3 + c] = s->kimodo_to_mujoco[r][c];
    kx_mat3_from_f32(m.global_rot_mats + (size_t)t * J * 9, G);
    kx_mat3_mul(Kd, G, KG);
    kx_mat3_mul_nt(KG, Kd, Rm);
    kx_quat_to_mat3(q, Rq);
    assert_true(kx_mat3_angle_between(Rq, Rm) < 1e-6);
    assert_true(fabs(sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) - 1.0) < 1e-6);
    /* Kimodo's sign: the largest-magnitude component is positive */
    int k = 0;
    for (int c = 1; c < 4; c++)
      if (fabs(q[c]) > fabs(q[k]))
        k = c;
    assert_true(q[k] > 0);
  }
  table_free(&ex);
  table_free(&km);
  kx_motion_free(&m);
}

/* Pelvis turned ±170° about up: the yaw component dominates and stays positive, so the
 * -170° turn has w < 0 (Kimodo's convention, not w >= 0). */
static void test_root_quaternion_sign(void **state) {
  (void)state;
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_G1SKEL34);
  const int J = s->num_joints;
  const double yaw[3] = {170.0, -170.0, 30.0};
  kx_motion m;
  motion_alloc(&m, s, 3);
  for (int t = 0; t < 3; t++) {
    for (int j = 0; j < J; j++)
      memcpy(m.local_rot_mats + ((size_t)t * J + j) * 9, s->rest_pose_local_rots[j],
             9 * sizeof(float));
    double aa[3] = {0, yaw[t] * M_PI / 180.0, 0}, R[9]; /* Kimodo y = up = MuJoCo z */
    kx_axis_angle_to_mat3(aa, R);
    kx_mat3_to_f32(R, m.local_rot_mats + (size_t)t * J * 9);
  }
  kx_motion_global_from_local(s, 3, m.local_rot_mats, m.global_rot_mats);
  char *text = export_text(&m, NULL);
  table t = parse_csv(text);
  double h170 = 85.0 * M_PI / 180.0, h15 = 15.0 * M_PI / 180.0;
  const double want[3][4] = {
      {cos(h170), 0, 0, sin(h170)}, {-cos(h170), 0, 0, sin(h170)}, {cos(h15), 0, 0, sin(h15)}};
  for (int r = 0; r < 3; r++)
    for (int c = 0; c < 4; c++)
      if (fabs(t.v[r][3 + c] - want[r][c]) > 1e-6)
        fail_msg("yaw %g: q[%d] = %.9g, expected %.9g", yaw[r], c, t.v[r][3 + c], want[r][c]);
  /* the rest pose is MuJoCo's qpos = 0 */
  for (int r = 0; r < 3; r++)
    for (int c = 7; c < NCOL; c++) assert_true(fabs(t.v[r][c]) < 1e-6);
  table_free(&t);
  free(text);
  kx_motion_free(&m);
}

static void test_other_skeleton_refused(void **state) {
  (void)state;
  kx_skel_id others[] = {KX_SKEL_SOMA77, KX_SKEL_SMPLX22};
  for (size_t i = 0; i < 2; i++) {
    const kx_skeleton *s = kx_skeleton_get(others[i]);
    kx_motion m;
    motion_alloc(&m, s, 2);
    kx_mem_sink ms;
    kx_mem_sink_init(&ms);
    kx_error err;
    memset(&err, 0, sizeof err);
    assert_int_equal(kx_export_qpos_csv(&m, &opts, &ms.base, &err), -1);
    assert_int_equal(err.code, KX_E_UNSUPPORTED_FORMAT);
    assert_non_null(strstr(err.message, "csv"));
    assert_int_equal(ms.len, 0);
    kx_mem_sink_release(&ms);
    kx_motion_free(&m);
  }
  /* the format table: csv is G1 only, and written by default for G1 */
  const kx_format_desc *f = kx_format_find("csv");
  assert_non_null(f);
  assert_true(f->export_fn == kx_export_qpos_csv);
  assert_int_equal(f->skeletons, KX_SKEL_BIT(KX_SKEL_G1SKEL34));
  assert_int_equal(f->defaults, KX_SKEL_BIT(KX_SKEL_G1SKEL34));
  assert_string_equal(f->single_suffix, ".csv");
  assert_string_equal(f->multi_ext, ".csv");
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_reference_kimodo),
      cmocka_unit_test(test_reference_exact),
      cmocka_unit_test(test_header),
      cmocka_unit_test(test_reachable_pose),
      cmocka_unit_test(test_exact_half_turn),
      cmocka_unit_test(test_root_quaternion_sign),
      cmocka_unit_test(test_other_skeleton_refused),
      cmocka_unit_test(test_quat_xyzw),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
