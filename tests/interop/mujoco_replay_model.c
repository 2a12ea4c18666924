/* mujoco_replay's MuJoCo side (see mujoco_replay.c for what is checked): the model and
 * its body-to-joint map, the source motion, the CSV text parsed into qpos rows, and each
 * row replayed with mj_kinematics into the figures. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "import/npz_read.h"
#include "motion/rotation.h"
#include "mujoco_replay.h"

char *mr_read_text(const char *path) {
  FILE *f = fopen(path, "rb");
  if (!f)
    return NULL;
  fseek(f, 0, SEEK_END);
  long n = ftell(f);
  fseek(f, 0, SEEK_SET);
  char *s = malloc((size_t)n + 1);
  if (s && fread(s, 1, (size_t)n, f) != (size_t)n) {
    free(s);
    s = NULL;
  }
  if (s)
    s[n] = '\0';
  fclose(f);
  return s;
}

int mr_load_source(const char *path, source *src) {
  kx_npz z;
  kx_error err;
  memset(src, 0, sizeof *src);
  if (kx_npz_read_file(path, &z, &err) != 0) {
    fprintf(stderr, "mujoco_replay: %s\n", err.message);
    return -1;
  }
  const kx_npz_array *p = kx_npz_get(&z, "posed_joints");
  const kx_npz_array *g = kx_npz_get(&z, "global_rot_mats");
  const kx_npz_array *r = kx_npz_get(&z, "root_positions");
  int ok = p && g && strcmp(p->descr, "<f4") == 0 && strcmp(g->descr, "<f4") == 0 && p->ndim == 3 &&
           p->shape[1] == 34 && g->ndim == 4 && g->shape[0] == p->shape[0] &&
           (!r || (strcmp(r->descr, "<f4") == 0 && r->shape[0] == p->shape[0]));
  if (!ok) {
    fprintf(stderr, "mujoco_replay: %s: needs float32 posed_joints [T,34,3], global_rot_mats\n",
            path);
    kx_npz_free(&z);
    return -1;
  }
  src->T = (int)p->shape[0];
  src->posed = malloc(p->nbytes);
  src->global = malloc(g->nbytes);
  src->root = malloc((size_t)src->T * 3 * sizeof(float));
  memcpy(src->posed, p->data, p->nbytes);
  memcpy(src->global, g->data, g->nbytes);
  for (int t = 0; t < src->T; t++)
    for (int c = 0; c < 3; c++)
      src->root[t * 3 + c] = r ? ((const float *)r->data)[t * 3 + c] : src->posed[t * 34 * 3 + c];
  kx_npz_free(&z);
  return 0;
}

void mr_source_free(source *s) {
  free(s->posed);
  free(s->global);
  free(s->root);
}

int mr_replay_open(replay *rp, const char *xml) {
  char err[1024] = "";
  memset(rp, 0, sizeof *rp);
  rp->m = mj_loadXML(xml, NULL, err, sizeof err);
  if (!rp->m) {
    fprintf(stderr, "mujoco_replay: %s: %s\n", xml, err);
    return -1;
  }
  rp->d = mj_makeData(rp->m);
  rp->skel = kx_skeleton_get(KX_SKEL_G1SKEL34);
  for (int r = 0; r < 3; r++)
    for (int c = 0; c < 3; c++) rp->K[r * 3 + c] = rp->skel->kimodo_to_mujoco[r][c];
  if (rp->m->nq != NCOL || rp->m->njnt != 30) {
    fprintf(stderr, "mujoco_replay: model has nq %d, njnt %d (want 36, 30)\n", rp->m->nq,
            rp->m->njnt);
    return -1;
  }
  for (int j = 1; j < rp->m->njnt; j++)
    if (rp->m->jnt_type[j] != mjJNT_HINGE || rp->m->jnt_qposadr[j] != 6 + j) {
      fprintf(stderr, "mujoco_replay: joint %d is not the hinge at qpos %d\n", j, 6 + j);
      return -1;
    }
  for (int b = 1; b < rp->m->nbody; b++) {
    const char *name = mj_id2name(rp->m, mjOBJ_BODY, b);
    char want[128];
    size_t n = strlen(name);
    int k = -1;
    if (strcmp(name, "pelvis") == 0) {
      k = kx_skeleton_joint(rp->skel, "pelvis_skel");
      rp->pelvis = b;
    } else if (n > 5 && strcmp(name + n - 5, "_link") == 0) {
      snprintf(want, sizeof want, "%.*s_skel", (int)(n - 5), name);
      k = kx_skeleton_joint(rp->skel, want);
    }
    if (k < 0 && rp->m->body_jntadr[b] >= 0) { /* by its hinge, as Kimodo maps them */
      const char *jn = mj_id2name(rp->m, mjOBJ_JOINT, rp->m->body_jntadr[b]);
      size_t jl = strlen(jn);
      if (jl > 6 && strcmp(jn + jl - 6, "_joint") == 0) {
        snprintf(want, sizeof want, "%.*s_skel", (int)(jl - 6), jn);
        k = kx_skeleton_joint(rp->skel, want);
      }
    }
    if (k < 0) {
      fprintf(stderr, "mujoco_replay: body %s has no Kimodo joint\n", name);
      return -1;
    }
    rp->body[rp->nbodies] = b;
    rp->joint[rp->nbodies++] = k;
  }
  return 0;
}

void mr_replay_close(replay *rp) {
  if (rp->d)
    mj_deleteData(rp->d);
  if (rp->m)
    mj_deleteModel(rp->m);
}

/* The header must name root_x..root_qz and then the model's joints in qpos order. */
static int check_header(const replay *rp, const char *line, size_t len) {
  static const char *const root[7] = {"root_x",  "root_y",  "root_z", "root_qw",
                                      "root_qx", "root_qy", "root_qz"};
  char want[4096] = "";
  for (int c = 0; c < NCOL; c++) {
    if (c)
      strcat(want, ",");
    strcat(want, c < 7 ? root[c] : mj_id2name(rp->m, mjOBJ_JOINT, c - 6));
  }
  if (len != strlen(want) || memcmp(line, want, len) != 0) {
    fprintf(stderr, "mujoco_replay: header\n  %.*s\nis not\n  %s\n", (int)len, line, want);
    return -1;
  }
  return 0;
}

/* Parses the CSV text into qpos rows [T,36]; returns the row count or -1. */
int mr_parse_csv(const replay *rp, const source *src, const char *text, const char *label,
                 double *qpos) {
  const char *p = text;
  if (*p && !(*p == '-' || (*p >= '0' && *p <= '9'))) {
    const char *nl = strchr(p, '\n');
    if (!nl || check_header(rp, p, (size_t)(nl - p)) != 0)
      return -1;
    p = nl + 1;
  }
  int t = 0;
  for (; *p; t++) {
    if (t >= src->T) {
      fprintf(stderr, "mujoco_replay: %s: more rows than the motion's %d frames\n", label, src->T);
      return -1;
    }
    for (int c = 0; c < NCOL; c++) {
      char *end;
      qpos[(size_t)t * NCOL + c] = strtod(p, &end);
      if (end == p || *end != (c + 1 < NCOL ? ',' : '\n')) {
        fprintf(stderr, "mujoco_replay: %s: row %d column %d malformed\n", label, t, c);
        return -1;
      }
      p = end + 1;
    }
  }
  if (t != src->T) {
    fprintf(stderr, "mujoco_replay: %s: %d rows for %d frames\n", label, t, src->T);
    return -1;
  }
  return t;
}

/* Replays every row and fills the figures (no limits applied here but the pelvis's). */
void mr_replay_qpos(const replay *rp, const source *src, const double *qpos, figures *fg) {
  memset(fg, 0, sizeof *fg);
  double sum = 0;
  long count = 0;
  mjData *d = rp->d;
  for (int t = 0; t < src->T; t++) {
    memcpy(d->qpos, qpos + (size_t)t * NCOL, NCOL * sizeof(double));
    const double *q = d->qpos + 3;
    double qn = fabs(sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) - 1.0);
    if (qn > fg->qnorm_err)
      fg->qnorm_err = qn;
    mj_kinematics(rp->m, d);
    for (int i = 0; i < rp->nbodies; i++) {
      const float *s = src->posed + ((size_t)t * 34 + rp->joint[i]) * 3;
      double ps[3] = {s[0], s[1], s[2]}, pm[3];
      kx_mat3_vec(rp->K, ps, pm);
      const double *x = d->xpos + 3 * rp->body[i];
      double e = 1000.0 * sqrt((x[0] - pm[0]) * (x[0] - pm[0]) + (x[1] - pm[1]) * (x[1] - pm[1]) +
                               (x[2] - pm[2]) * (x[2] - pm[2]));
      sum += e;
      count++;
      if (e > fg->max_mm) {
        fg->max_mm = e;
        fg->worst_body = mj_id2name(rp->m, mjOBJ_BODY, rp->body[i]);
        fg->worst_frame = t;
      }
      /* Kimodo's G1 joint frames are MuJoCo's body frames in Kimodo axes: xmat = K·G·Kᵀ */
      double G[9], KG[9], Rs[9];
      kx_mat3_from_f32(src->global + ((size_t)t * 34 + rp->joint[i]) * 9, G);
      kx_mat3_mul(rp->K, G, KG);
      kx_mat3_mul_nt(KG, rp->K, Rs);
      double a = kx_mat3_angle_between(d->xmat + 9 * rp->body[i], Rs) * 180.0 / M_PI;
      fg->rot_mean_deg[i] += a / src->T;
      if (a > fg->rot_max_deg[i])
        fg->rot_max_deg[i] = a;
    }
    /* pelvis pose */
    double rs[3] = {src->root[t * 3], src->root[t * 3 + 1], src->root[t * 3 + 2]}, rm[3];
    kx_mat3_vec(rp->K, rs, rm);
    const double *x = d->xpos + 3 * rp->pelvis;
    double dp = 1000.0 * sqrt((x[0] - rm[0]) * (x[0] - rm[0]) + (x[1] - rm[1]) * (x[1] - rm[1]) +
                              (x[2] - rm[2]) * (x[2] - rm[2]));
    if (dp > fg->root_pos_mm)
      fg->root_pos_mm = dp;
    double G[9], KG[9], Rs[9], Rm[9];
    kx_mat3_from_f32(src->global + (size_t)t * 34 * 9, G);
    kx_mat3_mul(rp->K, G, KG);
    kx_mat3_mul_nt(KG, rp->K, Rs);
    memcpy(Rm, d->xmat + 9 * rp->pelvis, sizeof Rm); /* row-major, like ours */
    double da = kx_mat3_angle_between(Rm, Rs) * 180.0 / M_PI;
    if (da > fg->root_rot_deg)
      fg->root_rot_deg = da;
  }
  fg->mean_mm = count ? sum / (double)count : 0;
  if (fg->root_pos_mm > 0.01 || fg->root_rot_deg > 0.005 || fg->qnorm_err > 1e-5)
    fg->failed = 1;
}
