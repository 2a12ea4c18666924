/* mujoco_replay's two halves: the model, the source motion and the CSV text loaded and
 * replayed in MuJoCo (mujoco_replay_model.c), and the clips, limits and mutations judged
 * from the figures (mujoco_replay.c). */
#ifndef KX_MUJOCO_REPLAY_H
#define KX_MUJOCO_REPLAY_H

#include <stddef.h>

#include <mujoco/mujoco.h>

#include "motion/skeleton.h"

#define NCOL 36

typedef struct source {
  int T;
  float *posed;  /* [T,34,3] */
  float *global; /* [T,34,3,3] */
  float *root;   /* [T,3] */
} source;

typedef struct figures {
  double mean_mm, max_mm;
  const char *worst_body;
  int worst_frame;
  double root_pos_mm, root_rot_deg, qnorm_err;
  double rot_max_deg[64], rot_mean_deg[64]; /* per compared body, vs K·G·Kᵀ */
  int failed;
} figures;

typedef struct replay {
  mjModel *m;
  mjData *d;
  const kx_skeleton *skel;
  double K[9];
  int nbodies;
  int body[64];  /* MuJoCo body ids compared */
  int joint[64]; /* Kimodo joint of each */
  int pelvis;
} replay;

/* The whole file as a string; NULL when it cannot be read. */
char *mr_read_text(const char *path);
/* posed_joints, global_rot_mats and root_positions (or the pelvis's) of a G1 Kimodo NPZ. */
int mr_load_source(const char *path, source *src);
void mr_source_free(source *s);
/* Loads the MuJoCo model and maps each body to its Kimodo joint. -1 (printed) when the
 * model is not the G1's 36 qpos / 30 joints or a body has no joint. */
int mr_replay_open(replay *rp, const char *xml);
void mr_replay_close(replay *rp);
/* Parses the CSV text into qpos rows [T,36]; returns the row count or -1. */
int mr_parse_csv(const replay *rp, const source *src, const char *text, const char *label,
                 double *qpos);
/* Replays every row and fills the figures (no limits applied here but the pelvis's). */
void mr_replay_qpos(const replay *rp, const source *src, const double *qpos, figures *fg);

#endif
