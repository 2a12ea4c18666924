/* Replays G1 qpos CSVs in MuJoCo (Debian's libmujoco-dev, 2.2.2) and compares the robot with
 * the source motion: every body's world position (mj_kinematics xpos) against the Kimodo
 * joint of the same name (<name>_link <-> <name>_skel, pelvis <-> pelvis_skel; a body whose
 * name has no such joint, torso_link, goes by its hinge: waist_pitch_joint -> waist_pitch_skel)
 * in MuJoCo axes (K·p), every body's world orientation (xmat) against K·G·Kᵀ of that joint,
 * the pelvis pose against K·root and K·G_pelvis·Kᵀ, quaternion norms, and the header names
 * (when present) against the model's joint order.
 *
 *   mujoco_replay --model XML --examples DIR
 *       exports every DIR/g1-* /motion.npz in process with kx_export_qpos_csv under both
 *       rules (kimodo, exact) and replays the text;
 *   mujoco_replay --model XML --clip NAME MOTION.npz DEFAULT.csv EXACT.csv [--clip ...]
 *       replays CSV files written elsewhere (the daemon's);
 *   mujoco_replay --model XML --imported MOTION.npz FILE.csv
 *       replays FILE.csv against MOTION.npz, the motion `convert --g1-projection exact` read
 *       from it: MuJoCo's bodies must be the motion's, every position within 0.01 mm and
 *       every orientation within 0.001 degrees (float32 and the CSV's 9 digits);
 *   --mutations: besides, negates each hinge column of the default CSV whose angle exceeds
 *       10 degrees somewhere in the clip and fails unless every such replay fails a check.
 *
 * Checks (exit 1 when one fails): default rule mean <= 3.0 mm and max <= 55 mm per clip
 * (--max-mean-mm, --max-max-mm); default rule orientation per body and clip within the
 * measured projection error + 10 % + 1 degree (rot_limits); exact mean no worse than default on
 * any clip and lower on average; pelvis within 0.01 mm and 0.005 degrees; |q| within 1e-5 of 1. */
#include <dirent.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mujoco.h>

#include "export/formats.h"
#include "motion/motion.h"
#include "motion/skeleton.h"
#include "mujoco_limits.h"
#include "mujoco_replay.h"

#define MAX_CLIPS 32

static int die(const char *fmt, const char *arg) {
  fprintf(stderr, "mujoco_replay: ");
  fprintf(stderr, fmt, arg);
  fprintf(stderr, "\n");
  return 2;
}

static void print_figures(const figures *fg, const char *label) {
  printf("  %-7s mean %6.3f mm  max %7.3f mm (%s, frame %d)  pelvis %.5f mm %.6f deg  "
         "|q|-1 %.1e\n",
         label, fg->mean_mm, fg->max_mm, fg->worst_body ? fg->worst_body : "-", fg->worst_frame,
         fg->root_pos_mm, fg->root_rot_deg, fg->qnorm_err);
  if (fg->failed)
    printf("  FAIL %s: pelvis %.5f mm (<= 0.01), %.6f deg (<= 0.005), |q|-1 %.1e (<= 1e-5)\n",
           label, fg->root_pos_mm, fg->root_rot_deg, fg->qnorm_err);
}

/* The clip exported in process, as the daemon would: locals from the globals. */
static char *export_in_process(const source *src, int exact) {
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_G1SKEL34);
  kx_motion m;
  memset(&m, 0, sizeof m);
  m.skel = s;
  m.input_skeleton = s->id;
  m.T = src->T;
  m.J = 34;
  m.fps = 30;
  m.global_rot_mats = src->global;
  m.root_positions = src->root;
  m.posed_joints = src->posed;
  m.local_rot_mats = malloc((size_t)src->T * 34 * 9 * sizeof(float));
  kx_motion_local_from_global(s, src->T, m.global_rot_mats, m.local_rot_mats);
  kx_option_set opts;
  kx_options_init(&opts);
  kx_options_set_choice(&opts, "g1_projection", exact ? "exact" : "kimodo", NULL);
  kx_options_set_bool(&opts, "csv_header", 1, NULL); /* exercises the header check too */
  kx_mem_sink ms;
  kx_mem_sink_init(&ms);
  kx_error err;
  char *text = NULL;
  if (kx_export_qpos_csv(&m, &opts, &ms.base, &err) != 0) {
    fprintf(stderr, "mujoco_replay: export: %s\n", err.message);
  } else {
    text = malloc(ms.len + 1);
    memcpy(text, ms.data, ms.len);
    text[ms.len] = '\0';
  }
  kx_mem_sink_release(&ms);
  free(m.local_rot_mats);
  return text;
}

/* The clip's default-rule figures against every limit; returns the number of failed checks,
 * printing them when verbose (the first one in *why). */
static int judge(const replay *rp, const char *clip, const figures *fg, double max_mean,
                 double max_max, int verbose, char *why, size_t whylen) {
  int n = 0;
  if (why)
    why[0] = '\0';
  if (fg->failed) {
    n++;
    if (why)
      snprintf(why, whylen, "pelvis %.4f mm / %.4f deg", fg->root_pos_mm, fg->root_rot_deg);
  }
  if (fg->mean_mm > max_mean || fg->max_mm > max_max) {
    if (verbose)
      printf("  FAIL kimodo: mean %.3f mm (<= %.1f), max %.3f mm (<= %.1f)\n", fg->mean_mm,
             max_mean, fg->max_mm, max_max);
    if (why && !why[0])
      snprintf(why, whylen, "position mean %.2f max %.2f mm (%s)", fg->mean_mm, fg->max_mm,
               fg->worst_body);
    n++;
  }
  for (int i = 0; i < rp->nbodies; i++) {
    const char *name = mj_id2name(rp->m, mjOBJ_BODY, rp->body[i]);
    double lim = rot_limit_of(clip, name);
    if (fg->rot_max_deg[i] > lim) {
      if (verbose)
        printf("  FAIL kimodo: %s orientation off by %.3f deg (<= %.3f)\n", name,
               fg->rot_max_deg[i], lim);
      if (why && !why[0])
        snprintf(why, whylen, "%s orientation %.2f deg > %.2f", name, fg->rot_max_deg[i], lim);
      n++;
    }
  }
  return n;
}

typedef struct clip {
  char name[256];
  char npz[1024];
  const char *csv[2]; /* files; NULL: export in process */
} clip;

static int cmp_clip(const void *a, const void *b) {
  return strcmp(((const clip *)a)->name, ((const clip *)b)->name);
}

/* Negates every hinge column of the default CSV whose angle exceeds 10 degrees somewhere in
 * the clip and replays it: each must fail a check. Returns the number that passed. */
static int mutations(const replay *rp, const char *clip, const source *src, const double *qpos,
                     double max_mean, double max_max) {
  size_t n = (size_t)src->T * NCOL;
  double *mq = malloc(n * sizeof(double));
  figures fg;
  int tried = 0, survived = 0, small = 0;
  for (int c = 7; c < NCOL; c++) {
    double peak = 0;
    for (int t = 0; t < src->T; t++) peak = fmax(peak, fabs(qpos[(size_t)t * NCOL + c]));
    const char *jn = mj_id2name(rp->m, mjOBJ_JOINT, c - 6);
    if (peak <= 10.0 * M_PI / 180.0) {
      small++;
      continue;
    }
    memcpy(mq, qpos, n * sizeof(double));
    for (int t = 0; t < src->T; t++) mq[(size_t)t * NCOL + c] = -mq[(size_t)t * NCOL + c];
    mr_replay_qpos(rp, src, mq, &fg);
    char why[256];
    int bad = judge(rp, clip, &fg, max_mean, max_max, 0, why, sizeof why);
    tried++;
    if (bad) {
      printf("  -%-26s (peak %5.1f deg): caught, %d checks fail, first: %s\n", jn,
             peak * 180.0 / M_PI, bad, why);
    } else {
      printf("  FAIL -%-21s (peak %5.1f deg): the replay still passes\n", jn, peak * 180.0 / M_PI);
      survived++;
    }
  }
  printf("  %d columns negated, %d caught, %d not (%d columns stay within 10 deg)\n", tried,
         tried - survived, survived, small);
  free(mq);
  return tried == 0 ? 1 : survived;
}

/* --imported: the CSV's replay is the motion read from it (float32 level). */
static int replay_imported(const char *model, const char *npz, const char *csv) {
  replay rp;
  if (mr_replay_open(&rp, model) != 0) {
    mr_replay_close(&rp);
    return 2;
  }
  source src;
  char *text = NULL;
  double *qpos = NULL;
  int rc = 2;
  if (mr_load_source(npz, &src) != 0)
    goto out;
  text = mr_read_text(csv);
  qpos = malloc((size_t)src.T * NCOL * sizeof(double));
  if (text && qpos && mr_parse_csv(&rp, &src, text, "imported", qpos) >= 0) {
    static figures fg;
    mr_replay_qpos(&rp, &src, qpos, &fg);
    print_figures(&fg, "imported");
    double rot = 0;
    for (int b = 0; b < rp.nbodies; b++) rot = fmax(rot, fg.rot_max_deg[b]);
    printf("  largest body orientation difference %.6f deg\n", rot);
    rc = fg.failed || fg.max_mm > 0.01 || rot > 0.001;
    printf(rc ? "FAILED: MuJoCo's replay is not the imported motion\n"
              : "MuJoCo's replay is the imported motion\n");
  }
  mr_source_free(&src);
out:
  free(text);
  free(qpos);
  mr_replay_close(&rp);
  return rc;
}

/* The command line into *a. Returns 0, or -1 with the exit code in *exit_code when the
 * program is done (--imported ran, or a usage error). */
typedef struct args {
  const char *model, *examples;
  double max_mean, max_max;
  int mutate;
  int nclips;
  clip clips[MAX_CLIPS];
} args;

static int parse_args(int argc, char **argv, args *a, int *exit_code) {
  a->max_mean = 3.0;
  a->max_max = 55.0;
  for (int i = 1; i < argc; i++) {
    if (strcmp(argv[i], "--model") == 0 && i + 1 < argc) {
      a->model = argv[++i];
    } else if (strcmp(argv[i], "--examples") == 0 && i + 1 < argc) {
      a->examples = argv[++i];
    } else if (strcmp(argv[i], "--max-mean-mm") == 0 && i + 1 < argc) {
      a->max_mean = atof(argv[++i]);
    } else if (strcmp(argv[i], "--max-max-mm") == 0 && i + 1 < argc) {
      a->max_max = atof(argv[++i]);
    } else if (strcmp(argv[i], "--imported") == 0 && i + 2 < argc && a->model) {
      *exit_code = replay_imported(a->model, argv[i + 1], argv[i + 2]);
      return -1;
    } else if (strcmp(argv[i], "--mutations") == 0) {
      a->mutate = 1;
    } else if (strcmp(argv[i], "--clip") == 0 && i + 4 < argc && a->nclips < MAX_CLIPS) {
      clip *c = &a->clips[a->nclips++];
      snprintf(c->name, sizeof c->name, "%s", argv[i + 1]);
      snprintf(c->npz, sizeof c->npz, "%s", argv[i + 2]);
      c->csv[0] = argv[i + 3];
      c->csv[1] = argv[i + 4];
      i += 4;
    } else {
      fprintf(stderr, "usage: mujoco_replay --model XML (--examples DIR | --clip NAME NPZ "
                      "DEFAULT.csv EXACT.csv ...) [--max-mean-mm 3] [--max-max-mm 55] "
                      "[--mutations]\n");
      *exit_code = 2;
      return -1;
    }
  }
  return 0;
}

/* Adds DIR/g1-* /motion.npz as clips, sorted by name. */
static int add_examples(args *a) {
  DIR *dir = opendir(a->examples);
  if (!dir)
    return die("cannot open %s", a->examples);
  struct dirent *e;
  while ((e = readdir(dir)) != NULL && a->nclips < MAX_CLIPS) {
    if (strncmp(e->d_name, "g1-", 3) != 0)
      continue;
    clip *c = &a->clips[a->nclips++];
    snprintf(c->name, sizeof c->name, "%s", e->d_name);
    snprintf(c->npz, sizeof c->npz, "%s/%s/motion.npz", a->examples, e->d_name);
    c->csv[0] = c->csv[1] = NULL;
  }
  closedir(dir);
  qsort(a->clips, (size_t)a->nclips, sizeof a->clips[0], cmp_clip);
  return 0;
}

/* What the clips gave: failed checks, clips that could not be read or parsed, negated
 * columns that passed, and the sum of each rule's clip means. */
typedef struct totals {
  int failed, errors, survived;
  double sum_mean[2];
} totals;

/* One clip: both rules replayed and judged (and mutated with --mutations). */
static void run_clip(const replay *rp, const args *a, const clip *cl, totals *tot) {
  source src;
  if (mr_load_source(cl->npz, &src) != 0) {
    tot->errors++;
    return;
  }
  printf("%s (%d frames)\n", cl->name, src.T);
  static figures fg[2];
  static const char *const rule[2] = {"kimodo", "exact"};
  double *qpos[2] = {NULL, NULL};
  int ok = 1;
  for (int r = 0; r < 2 && ok; r++) {
    char *text = cl->csv[r] ? mr_read_text(cl->csv[r]) : export_in_process(&src, r);
    if (!text) {
      fprintf(stderr, "mujoco_replay: cannot read %s\n", cl->csv[r] ? cl->csv[r] : "export");
      ok = 0;
      break;
    }
    qpos[r] = malloc((size_t)src.T * NCOL * sizeof(double));
    if (mr_parse_csv(rp, &src, text, rule[r], qpos[r]) < 0) {
      ok = 0;
    } else {
      mr_replay_qpos(rp, &src, qpos[r], &fg[r]);
      print_figures(&fg[r], rule[r]);
    }
    free(text);
  }
  if (ok) {
    printf("  orientation error per body, max (mean) deg: kimodo | exact | limit\n");
    for (int b = 0; b < rp->nbodies; b++) {
      const char *name = mj_id2name(rp->m, mjOBJ_BODY, rp->body[b]);
      printf("    %-26s %7.3f (%6.3f) | %7.3f (%6.3f) | %7.3f\n", name, fg[0].rot_max_deg[b],
             fg[0].rot_mean_deg[b], fg[1].rot_max_deg[b], fg[1].rot_mean_deg[b],
             rot_limit_of(cl->name, name));
    }
    tot->failed += judge(rp, cl->name, &fg[0], a->max_mean, a->max_max, 1, NULL, 0) + fg[1].failed;
    tot->sum_mean[0] += fg[0].mean_mm;
    tot->sum_mean[1] += fg[1].mean_mm;
    if (fg[1].mean_mm > fg[0].mean_mm + 1e-9) {
      printf("  FAIL exact mean %.4f mm is worse than kimodo's %.4f mm\n", fg[1].mean_mm,
             fg[0].mean_mm);
      tot->failed++;
    }
    if (a->mutate)
      tot->survived += mutations(rp, cl->name, &src, qpos[0], a->max_mean, a->max_max);
  } else {
    tot->errors++;
  }
  free(qpos[0]);
  free(qpos[1]);
  mr_source_free(&src);
}

/* Every body of the model has an orientation limit. */
static int check_limits(const replay *rp) {
  for (int i = 0; i < rp->nbodies; i++)
    if (rot_limit_of(NULL, mj_id2name(rp->m, mjOBJ_BODY, rp->body[i])) < 0) {
      fprintf(stderr, "mujoco_replay: body %s has no orientation limit\n",
              mj_id2name(rp->m, mjOBJ_BODY, rp->body[i]));
      return -1;
    }
  return 0;
}

int main(int argc, char **argv) {
  static args a;
  int exit_code = 0;
  if (parse_args(argc, argv, &a, &exit_code) < 0)
    return exit_code;
  if (!a.model)
    return die("%s", "--model is required");
  if (a.examples && add_examples(&a) != 0)
    return 2;
  if (a.nclips == 0)
    return die("%s", "no clips (--examples DIR with g1-*/motion.npz, or --clip)");

  printf("MuJoCo %d, model %s\n", mj_version(), a.model);
  replay rp;
  if (mr_replay_open(&rp, a.model) != 0 || check_limits(&rp) != 0) {
    mr_replay_close(&rp);
    return 2;
  }
  printf("%d bodies compared per frame (position and orientation)\n", rp.nbodies);
  totals tot = {0};
  for (int i = 0; i < a.nclips; i++) run_clip(&rp, &a, &a.clips[i], &tot);
  if (tot.errors == 0) {
    printf("average of clip means: kimodo %.3f mm, exact %.3f mm\n", tot.sum_mean[0] / a.nclips,
           tot.sum_mean[1] / a.nclips);
    if (!(tot.sum_mean[1] < tot.sum_mean[0])) {
      printf("FAIL exact is not lower than kimodo on average\n");
      tot.failed++;
    }
  }
  mr_replay_close(&rp);
  if (tot.errors)
    return 2;
  if (a.mutate) {
    printf(tot.survived ? "FAILED: %d negated columns (or clips without one) passed the replay\n"
                        : "every negated column fails the replay\n",
           tot.survived);
    if (tot.failed)
      printf("FAILED: the unmutated replay fails %d checks\n", tot.failed);
    return (tot.survived || tot.failed) ? 1 : 0;
  }
  printf(tot.failed ? "FAILED (%d checks)\n" : "all checks passed\n", tot.failed);
  return tot.failed ? 1 : 0;
}
