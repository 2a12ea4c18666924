/* The motions an importer yields, built through kx_motion_build. */
#include "import/imported.h"

#include "import/input_budget.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Pass-through arrays an importer may attach (bvh_read.c: 2) */
#define IMPORT_MAX_EXTRA 4

void kx_imported_free(kx_imported *im) {
  if (!im)
    return;
  for (int i = 0; i < im->n; i++) kx_motion_free(&im->motions[i]);
  free(im->motions);
  if (im->budget)
    kx_input_budget_give(im->budget, im->reserved);
  memset(im, 0, sizeof *im);
}

int kx_import_reserve(const kx_import_options *o, kx_imported *out, uint64_t n, const char *what,
                      kx_error *err) {
  if (!o || !o->input_left)
    return 0;
  if (out->budget && out->budget != o->input_left)
    return kx_fail(err, KX_E_INTERNAL, "%s: reserved from two input caps", what);
  if (!kx_input_budget_take(o->input_left, n))
    return kx_fail(err, KX_E_TOO_LARGE,
                   "%s takes %llu bytes, over the %llu left of the input limit", what,
                   (unsigned long long)n, (unsigned long long)kx_input_budget_left(o->input_left));
  out->budget = o->input_left;
  out->reserved += n;
  return 0;
}

uint64_t kx_import_one_bytes(kx_skel_id id, uint64_t T, uint64_t extra_bytes) {
  const uint64_t J = (uint64_t)kx_skel_joints(id);
  const uint64_t shape_l[4] = {T, J, 3, 3}, shape_r[2] = {T, 3};
  const kx_array_view arrays[2] = {{"local_rot_mats", KX_DT_F4, 4, shape_l, NULL},
                                   {"root_positions", KX_DT_F4, 2, shape_r, NULL}};
  const uint64_t b = kx_motion_build_bytes(id, T, 2, arrays);
  return b > UINT64_MAX - extra_bytes ? UINT64_MAX : b + extra_bytes;
}

int kx_import_one(kx_skel_id id, int T, double fps, const float *local, const float *root,
                  kx_imported *out, kx_error *err) {
  return kx_import_one_with(id, T, fps, local, root, 0, NULL, out, err);
}

static int one_with(kx_skel_id id, int T, double fps, const float *local, const float *root,
                    int n_extra, const kx_array_view *extra, int made, kx_imported *out,
                    kx_error *err);

int kx_import_one_with(kx_skel_id id, int T, double fps, const float *local, const float *root,
                       int n_extra, const kx_array_view *extra, kx_imported *out, kx_error *err) {
  return one_with(id, T, fps, local, root, n_extra, extra, 0, out, err);
}

int kx_import_one_made(kx_skel_id id, int T, double fps, const float *local, const float *root,
                       kx_imported *out, kx_error *err) {
  return one_with(id, T, fps, local, root, 0, NULL, 1, out, err);
}

int kx_import_one_made_with(kx_skel_id id, int T, double fps, const float *local, const float *root,
                            int n_extra, const kx_array_view *extra, kx_imported *out,
                            kx_error *err) {
  return one_with(id, T, fps, local, root, n_extra, extra, 1, out, err);
}

static int one_with(kx_skel_id id, int T, double fps, const float *local, const float *root,
                    int n_extra, const kx_array_view *extra, int made, kx_imported *out,
                    kx_error *err) {
  const int J = kx_skel_joints(id);
  const uint64_t shape_l[4] = {(uint64_t)T, (uint64_t)J, 3, 3}, shape_r[2] = {(uint64_t)T, 3};
  kx_array_view arrays[2 + IMPORT_MAX_EXTRA] = {
      {"local_rot_mats", KX_DT_F4, 4, shape_l, local},
      {"root_positions", KX_DT_F4, 2, shape_r, root},
  };
  if (n_extra < 0 || n_extra > IMPORT_MAX_EXTRA)
    return kx_fail(err, KX_E_INTERNAL, "%d extra arrays, at most %d", n_extra, IMPORT_MAX_EXTRA);
  for (int i = 0; i < n_extra; i++) arrays[2 + i] = extra[i];
  const kx_motion_input in = {id, T, fps, 0, 2 + n_extra, arrays, 0, 0};
  out->motions = calloc(1, sizeof *out->motions);
  if (!out->motions)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  if ((made ? kx_motion_build_made : kx_motion_build)(&in, &out->motions[0], err) != 0)
    return -1;
  out->n = 1;
  out->skeleton = id;
  return 0;
}

int kx_import_angles_only(int T, double fps, float **root_rot, float **root, double **angles,
                          int rule, kx_imported *out, kx_error *err) {
  /* what kx_motion_build checks of these */
  const int bad_fps = !(fps >= KX_FPS_MIN && fps <= KX_FPS_MAX);
  kx_motion *m = T >= 1 && !bad_fps ? calloc(1, sizeof *m) : NULL;
  if (!m) {
    free(*root_rot), free(*root), free(*angles);
    *root_rot = *root = NULL, *angles = NULL;
    return T < 1     ? kx_fail(err, KX_E_BAD_SHAPE, "arrays: T must be at least 1")
           : bad_fps ? kx_fail(err, KX_E_BAD_REQUEST, "fps: %g is outside [%g, %g]", fps,
                               KX_FPS_MIN, KX_FPS_MAX)
                     : kx_fail(err, KX_E_INTERNAL, "out of memory");
  }
  m->skel = kx_skeleton_get(KX_SKEL_G1SKEL34);
  m->input_skeleton = KX_SKEL_G1SKEL34;
  m->T = T;
  m->J = m->skel->num_joints;
  m->fps = fps;
  m->angles_only = 1;
  m->root_rot_mats = *root_rot;
  m->root_positions = *root;
  m->hinge_angles = *angles;
  m->hinge_rule = rule;
  *root_rot = *root = NULL, *angles = NULL;
  out->motions = m;
  out->n = 1;
  out->skeleton = KX_SKEL_G1SKEL34;
  return 0;
}

int kx_g1_rowbuf_alloc(kx_g1_rowbuf *b, const kx_import_options *o, size_t cap, const char *what,
                       kx_imported *out, kx_error *err) {
  const int J = kx_skeleton_get(KX_SKEL_G1SKEL34)->num_joints;
  memset(b, 0, sizeof *b);
  char msg[64]; /* the rows' arrays here, then the motion built of them */
  snprintf(msg, sizeof msg, "%zu %s of %d joints", cap, what, J);
  if (kx_import_reserve(o, out,
                        (uint64_t)cap * (36u * (uint64_t)J + 12) +
                            kx_import_one_bytes(KX_SKEL_G1SKEL34, cap, 0),
                        msg, err) != 0)
    return -1;
  b->Jl = kx_import_g1_lean(o) ? 1 : J;
  b->local = malloc(sizeof(float) * 9 * (size_t)b->Jl * cap);
  b->root = malloc(sizeof(float) * 3 * cap);
  if (o->csv_rebuild != KX_CSV_REBUILD_KIMODO)
    b->ang = malloc(sizeof(double) * KX_G1_HINGES * cap);
  if (!b->local || !b->root || (!b->ang && o->csv_rebuild != KX_CSV_REBUILD_KIMODO))
    return kx_fail(err, KX_E_INTERNAL, "out of memory for %zu %s", cap, what);
  return 0;
}

void kx_g1_rowbuf_free(kx_g1_rowbuf *b) {
  free(b->local);
  free(b->root);
  free(b->ang);
  memset(b, 0, sizeof *b);
}

int kx_import_g1_rows(const kx_import_options *o, int T, double fps, float **local, float **root,
                      double **angles, kx_imported *out, kx_error *err) {
  if (kx_import_g1_lean(o))
    return kx_import_angles_only(T, fps, local, root, angles, o->g1_rule, out, err);
  if (kx_import_one_made(KX_SKEL_G1SKEL34, T, fps, *local, *root, out, err) < 0)
    return -1;
  if (out->n == 1 && *angles != NULL) { /* the motion's hinge_angles from now on */
    out->motions[0].hinge_angles = *angles;
    out->motions[0].hinge_rule = o->g1_rule;
    *angles = NULL;
  }
  return 0;
}
