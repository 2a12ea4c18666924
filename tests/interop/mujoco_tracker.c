/* Tracker NPZ files (mjlab's motion.npz) against MuJoCo itself (Debian's libmujoco-dev,
 * 2.2.2): for every frame, MuJoCo's qpos is set from the file (body_pos_w[t,0],
 * body_quat_w[t,0], joint_pos[t]) and its qvel too (body_lin_vel_w[t,0], body_ang_vel_w[t,0]
 * turned into the pelvis frame as a free joint holds it, joint_vel[t]); after mj_forward
 * every body's xpos must equal body_pos_w within 1e-5 m, its xquat body_quat_w within
 * 1e-4 rad, and mj_objectVelocity of its frame (mjOBJ_XBODY: the body frame, not the
 * inertial one; flg_local 0: world orientation; [angular, linear] at the frame's origin)
 * body_ang_vel_w / body_lin_vel_w within 1e-3. The names must be the model's, and the
 * engine's body table (motion/g1_body.h) MuJoCo's compiled bodies. Each file must also fail
 * the velocity check once its hinge rates are left out (the check can fail).
 *
 *   mujoco_tracker --model XML --examples DIR
 *       writes every DIR/g1-* /motion.npz in process with kx_export_tracker and checks it;
 *   mujoco_tracker --model XML FILE.npz ...
 *       checks tracker files written elsewhere (the daemon's, convert's).
 * Exit 0 when every check holds, 1 when one fails, 2 on bad usage or unreadable input. */
#include <dirent.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mujoco.h>

#include "export/formats.h"
#include "import/npz_read.h"
#include "motion/g1_body.h"
#include "motion/motion.h"
#include "motion/rotation.h"
#include "mujoco_replay.h"

#define POS_TOL 1e-5
#define ROT_TOL 1e-4
#define VEL_TOL 1e-3

typedef struct tracker_file {
  kx_npz z;
  int T;
  const float *jp, *jv, *bp, *bq, *bl, *ba;
} tracker_file;

/* The member, float32 of the given trailing shape, or NULL (printed). */
static const float *member(const kx_npz *z, const char *name, int ndim, uint64_t d1, uint64_t d2,
                           int *T) {
  const kx_npz_array *a = kx_npz_get(z, name);
  if (a == NULL || strcmp(a->descr, "<f4") != 0 || a->ndim != ndim || a->shape[1] != d1 ||
      (ndim == 3 && a->shape[2] != d2) || (*T >= 0 && a->shape[0] != (uint64_t)*T)) {
    printf("  FAIL %s: missing or not float32 [T,%llu%s]\n", name, (unsigned long long)d1,
           ndim == 3 ? ",.." : "");
    return NULL;
  }
  *T = (int)a->shape[0];
  return a->data;
}

static int open_file(tracker_file *f) {
  f->T = -1;
  f->jp = member(&f->z, "joint_pos", 2, 29, 0, &f->T);
  f->jv = member(&f->z, "joint_vel", 2, 29, 0, &f->T);
  f->bp = member(&f->z, "body_pos_w", 3, 30, 3, &f->T);
  f->bq = member(&f->z, "body_quat_w", 3, 30, 4, &f->T);
  f->bl = member(&f->z, "body_lin_vel_w", 3, 30, 3, &f->T);
  f->ba = member(&f->z, "body_ang_vel_w", 3, 30, 3, &f->T);
  return f->jp && f->jv && f->bp && f->bq && f->bl && f->ba && f->T > 0 ? 0 : -1;
}

/* The n names of a <U array against the model's names of `type` from id `first`. */
static int check_names(const mjModel *m, const kx_npz *z, const char *key, int type, int first,
                       int n) {
  const kx_npz_array *a = kx_npz_get(z, key);
  if (a == NULL || a->descr[0] != '<' || a->descr[1] != 'U' || a->ndim != 1 ||
      a->shape[0] != (uint64_t)n) {
    printf("  FAIL %s: not a <U array of %d names\n", key, n);
    return 1;
  }
  const size_t units = a->itemsize / 4;
  const uint32_t *u = a->data;
  for (int i = 0; i < n; i++) {
    char name[128];
    size_t k = 0;
    for (; k < units && k + 1 < sizeof name && u[i * units + k]; k++)
      name[k] = (char)u[i * units + k];
    name[k] = '\0';
    const char *want = mj_id2name(m, type, first + i);
    if (want == NULL || strcmp(name, want) != 0) {
      printf("  FAIL %s[%d]: '%s', the model has '%s'\n", key, i, name, want ? want : "?");
      return 1;
    }
  }
  return 0;
}

/* The engine's body table is MuJoCo's compiled model. */
static int check_table(const mjModel *m) {
  const kx_g1_body *b = kx_g1_body_table();
  if (m->nbody != KX_G1_BODIES + 1 || m->nq != KX_G1_QPOS || m->nv != KX_G1_QVEL) {
    printf("FAIL model: %d bodies, nq %d, nv %d\n", m->nbody, m->nq, m->nv);
    return 1;
  }
  for (int i = 0; i < KX_G1_BODIES; i++) {
    const int id = i + 1, jnt = m->body_jntadr[id];
    double d = 0;
    for (int k = 0; k < 3 && i > 0; k++) d = fmax(d, fabs(m->body_pos[3 * id + k] - b[i].pos[k]));
    for (int k = 0; k < 4; k++) d = fmax(d, fabs(m->body_quat[4 * id + k] - b[i].quat[k]));
    int ok = d < 1e-9 && m->body_parentid[id] == b[i].parent + 1 && m->body_jntnum[id] == 1 &&
             strcmp(mj_id2name(m, mjOBJ_BODY, id), b[i].name) == 0 &&
             strcmp(mj_id2name(m, mjOBJ_JOINT, jnt), b[i].joint) == 0;
    for (int k = 0; ok && i > 0 && k < 3; k++)
      ok = m->jnt_axis[3 * jnt + k] == (k == b[i].axis ? 1.0 : 0.0) && m->jnt_pos[3 * jnt + k] == 0;
    if (!ok) {
      printf("FAIL body table: %s differs from the model (%.3g)\n", b[i].name, d);
      return 1;
    }
  }
  return 0;
}

typedef struct errors {
  double pos, rot, lin, ang;
} errors;

/* The angle of the rotation between a and b: 2·atan2(|v|, |w|) of a* ⊗ b, which keeps its
 * precision near 0 (an acos of the dot product would not). */
static double angle_between(const double a[4], const float bf[4]) {
  const double b[4] = {bf[0], bf[1], bf[2], bf[3]};
  const double w = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
  const double x = a[0] * b[1] - a[1] * b[0] - a[2] * b[3] + a[3] * b[2];
  const double y = a[0] * b[2] + a[1] * b[3] - a[2] * b[0] - a[3] * b[1];
  const double z = a[0] * b[3] - a[1] * b[2] + a[2] * b[1] - a[3] * b[0];
  return 2.0 * atan2(sqrt(x * x + y * y + z * z), fabs(w));
}

/* Frame t set into MuJoCo, compared body by body; rates 0 leaves the hinge rates out. */
static void replay_frame(const mjModel *m, mjData *d, const tracker_file *f, int t, int rates,
                         errors *e) {
  const float *bp = f->bp + (size_t)t * 90, *bq = f->bq + (size_t)t * 120;
  const float *bl = f->bl + (size_t)t * 90, *ba = f->ba + (size_t)t * 90;
  for (int k = 0; k < 3; k++) d->qpos[k] = bp[k];
  for (int k = 0; k < 4; k++) d->qpos[3 + k] = bq[k];
  for (int j = 0; j < 29; j++) d->qpos[7 + j] = f->jp[(size_t)t * 29 + j];
  double q[4] = {bq[0], bq[1], bq[2], bq[3]}, R[9], w[3] = {ba[0], ba[1], ba[2]}, wl[3];
  kx_quat_to_mat3(q, R);
  for (int k = 0; k < 3; k++) wl[k] = R[k] * w[0] + R[3 + k] * w[1] + R[6 + k] * w[2]; /* Rᵀw */
  for (int k = 0; k < 3; k++) d->qvel[k] = bl[k], d->qvel[3 + k] = wl[k];
  for (int j = 0; j < 29; j++) d->qvel[6 + j] = rates ? f->jv[(size_t)t * 29 + j] : 0.0;
  mj_forward(m, d);
  for (int i = 0; i < KX_G1_BODIES; i++) {
    const int id = i + 1;
    double v[6];
    for (int k = 0; k < 3; k++) e->pos = fmax(e->pos, fabs(d->xpos[3 * id + k] - bp[i * 3 + k]));
    e->rot = fmax(e->rot, angle_between(d->xquat + 4 * id, bq + i * 4));
    mj_objectVelocity(m, d, mjOBJ_XBODY, id, v, 0);
    for (int k = 0; k < 3; k++) {
      e->ang = fmax(e->ang, fabs(v[k] - ba[i * 3 + k]));
      e->lin = fmax(e->lin, fabs(v[3 + k] - bl[i * 3 + k]));
    }
  }
}

/* Every check on one file; returns the failures. */
static int check_file(const mjModel *m, mjData *d, tracker_file *f, const char *label) {
  if (open_file(f) != 0)
    return 1;
  int fails = check_names(m, &f->z, "body_names", mjOBJ_BODY, 1, 30) +
              check_names(m, &f->z, "joint_names", mjOBJ_JOINT, 1, 29);
  errors e = {0, 0, 0, 0}, bare = {0, 0, 0, 0};
  for (int t = 0; t < f->T; t++) {
    replay_frame(m, d, f, t, 1, &e);
    replay_frame(m, d, f, t, 0, &bare);
  }
  const int bad = e.pos > POS_TOL || e.rot > ROT_TOL || e.lin > VEL_TOL || e.ang > VEL_TOL;
  printf("  %-28s %4d frames  pos %.2e m  rot %.2e rad  lin %.2e  ang %.2e m/s, rad/s%s\n", label,
         f->T, e.pos, e.rot, e.lin, e.ang, bad ? "  FAIL" : "");
  if (fmax(bare.lin, bare.ang) <= VEL_TOL) {
    printf("  FAIL %s: without the hinge rates the velocities still agree (%.2e)\n", label,
           fmax(bare.lin, bare.ang));
    fails++;
  }
  return fails + bad;
}

/* The clip written in process, as convert does: locals from the globals, 30 fps. */
static int export_example(const char *path, tracker_file *f) {
  source src;
  if (mr_load_source(path, &src) != 0)
    return -1;
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_G1SKEL34);
  kx_motion mo;
  memset(&mo, 0, sizeof mo);
  mo.skel = s;
  mo.input_skeleton = s->id;
  mo.T = src.T;
  mo.J = 34;
  mo.fps = 30;
  mo.global_rot_mats = src.global;
  mo.root_positions = src.root;
  mo.posed_joints = src.posed;
  mo.local_rot_mats = malloc((size_t)src.T * 34 * 9 * sizeof(float));
  kx_motion_local_from_global(s, src.T, mo.global_rot_mats, mo.local_rot_mats);
  kx_option_set opts;
  kx_options_init(&opts);
  kx_mem_sink ms;
  kx_mem_sink_init(&ms);
  kx_error err;
  int rc = kx_export_tracker(&mo, &opts, &ms.base, &err);
  if (rc != 0)
    fprintf(stderr, "mujoco_tracker: %s: %s\n", path, err.message);
  else if ((rc = kx_npz_read_mem(ms.data, ms.len, &f->z, &err)) != 0)
    fprintf(stderr, "mujoco_tracker: %s: read back: %s\n", path, err.message);
  kx_mem_sink_release(&ms);
  free(mo.local_rot_mats);
  mr_source_free(&src);
  return rc;
}

static int run_examples(const mjModel *m, mjData *d, const char *dir) {
  DIR *dd = opendir(dir);
  if (dd == NULL)
    return -1;
  int fails = 0, n = 0;
  struct dirent *de;
  while ((de = readdir(dd)) != NULL) {
    if (strncmp(de->d_name, "g1-", 3) != 0)
      continue;
    char path[4096];
    snprintf(path, sizeof path, "%s/%s/motion.npz", dir, de->d_name);
    tracker_file f;
    memset(&f, 0, sizeof f);
    if (export_example(path, &f) != 0)
      return -1;
    fails += check_file(m, d, &f, de->d_name);
    kx_npz_free(&f.z);
    n++;
  }
  closedir(dd);
  return n == 0 ? -1 : fails;
}

int main(int argc, char **argv) {
  if (argc < 4 || strcmp(argv[1], "--model") != 0) {
    fprintf(stderr, "usage: mujoco_tracker --model XML (--examples DIR | FILE.npz ...)\n");
    return 2;
  }
  char msg[1000];
  mjModel *m = mj_loadXML(argv[2], NULL, msg, sizeof msg);
  if (m == NULL) {
    fprintf(stderr, "mujoco_tracker: %s: %s\n", argv[2], msg);
    return 2;
  }
  mjData *d = mj_makeData(m);
  int fails = check_table(m);
  if (strcmp(argv[3], "--examples") == 0 && argc == 5) {
    const int r = run_examples(m, d, argv[4]);
    if (r < 0) {
      fprintf(stderr, "mujoco_tracker: no G1 example could be written from %s\n", argv[4]);
      fails = -1;
    } else {
      fails += r;
    }
  } else {
    for (int i = 3; i < argc && fails >= 0; i++) {
      tracker_file f;
      memset(&f, 0, sizeof f);
      kx_error err;
      if (kx_npz_read_file(argv[i], &f.z, &err) != 0) {
        fprintf(stderr, "mujoco_tracker: %s\n", err.message);
        fails = -1;
        break;
      }
      const char *slash = strrchr(argv[i], '/');
      fails += check_file(m, d, &f, slash ? slash + 1 : argv[i]);
      kx_npz_free(&f.z);
    }
  }
  mj_deleteData(d);
  mj_deleteModel(m);
  if (fails < 0)
    return 2;
  printf("%s: %d failed check(s)\n", fails ? "FAIL" : "ok", fails);
  return fails ? 1 : 0;
}
