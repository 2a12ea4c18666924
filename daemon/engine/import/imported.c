/* The motions an importer yields, built through kx_motion_build. */
#include "import/imported.h"

#include <stdlib.h>
#include <string.h>

/* Pass-through arrays an importer may attach (bvh_read.c: 2) */
#define IMPORT_MAX_EXTRA 4

void kx_imported_free(kx_imported *im) {
  if (!im)
    return;
  for (int i = 0; i < im->n; i++) kx_motion_free(&im->motions[i]);
  free(im->motions);
  memset(im, 0, sizeof *im);
}

int kx_import_one(kx_skel_id id, int T, double fps, const float *local, const float *root,
                  kx_imported *out, kx_error *err) {
  return kx_import_one_with(id, T, fps, local, root, 0, NULL, out, err);
}

int kx_import_one_with(kx_skel_id id, int T, double fps, const float *local, const float *root,
                       int n_extra, const kx_array_view *extra, kx_imported *out, kx_error *err) {
  const int J = kx_skel_joints(id);
  const uint64_t shape_l[4] = {(uint64_t)T, (uint64_t)J, 3, 3}, shape_r[2] = {(uint64_t)T, 3};
  kx_array_view arrays[2 + IMPORT_MAX_EXTRA] = {
      {"local_rot_mats", KX_DT_F4, 4, shape_l, local},
      {"root_positions", KX_DT_F4, 2, shape_r, root},
  };
  if (n_extra < 0 || n_extra > IMPORT_MAX_EXTRA)
    return kx_fail(err, KX_E_INTERNAL, "%d extra arrays, at most %d", n_extra, IMPORT_MAX_EXTRA);
  for (int i = 0; i < n_extra; i++) arrays[2 + i] = extra[i];
  const kx_motion_input in = {id, T, fps, 0, 2 + n_extra, arrays, 0};
  out->motions = calloc(1, sizeof *out->motions);
  if (!out->motions)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  if (kx_motion_build(&in, &out->motions[0], err) != 0)
    return -1;
  out->n = 1;
  out->skeleton = id;
  return 0;
}

void kx_imported_hinge_angles(kx_imported *im, double **angles, int rule) {
  if (im->n != 1 || *angles == NULL)
    return;
  im->motions[0].hinge_angles = *angles;
  im->motions[0].hinge_rule = rule;
  *angles = NULL;
}
