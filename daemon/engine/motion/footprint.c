/* What kx_motion_build allocates for one sample, from the arrays' shapes alone; see
 * motion.h. Mirrors build.c: the float32 copies made while validating (those the motion
 * takes and those freed at the end alike), then what normalise allocates besides them. */
#include "motion/motion.h"

#include <string.h>

static int is_float(kx_dtype dt) { return dt == KX_DT_F4 || dt == KX_DT_F8; }

static int given(int n, const kx_array_view *a, const char *name) {
  for (int i = 0; i < n; i++)
    if (strcmp(a[i].name, name) == 0)
      return 1;
  return 0;
}

uint64_t kx_motion_build_bytes(kx_skel_id skeleton, uint64_t T, int n,
                               const kx_array_view *arrays) {
  const kx_skeleton *in = kx_skeleton_get(skeleton);
  if (!in)
    return 0;
  const int soma30 = skeleton == KX_SKEL_SOMA30;
  const int has_local = given(n, arrays, "local_rot_mats");
  const uint64_t f4 = sizeof(float);
  uint64_t total = (uint64_t)n * sizeof(kx_extra_array) + 4096; /* extras table, slack */
  for (int i = 0; i < n; i++) {
    const kx_array_view *a = &arrays[i];
    uint64_t bytes = 0;
    if (kx_shape_bytes(a->ndim, a->shape, kx_dtype_size(a->dtype), &bytes) < 0)
      return UINT64_MAX;
    const uint64_t count = kx_dtype_size(a->dtype) ? bytes / kx_dtype_size(a->dtype) : 0;
    const kx_known_array *k = kx_known_array_find(a->name);
    if (!is_float(a->dtype)) {
      total += count; /* foot_contacts and boolean extras are copied */
      continue;
    }
    /* SOMA30's posed_joints, and its globals beside locals, are only validated */
    int unused =
        soma30 && k &&
        (k->kind == KX_ARRAY_JOINTS || (has_local && strcmp(a->name, "global_rot_mats") == 0));
    if (!unused)
      total += count * f4;
  }
  total += T * 3 * f4; /* root_positions */
  const uint64_t J = (uint64_t)(soma30 ? kx_skeleton_get(KX_SKEL_SOMA77) : in)->num_joints;
  if (soma30)
    /* the 77-joint block, and Kimodo's float32 locals when derived from globals */
    return total + T * J * (9 + 9 + 3 + (has_local ? 0 : 9)) * f4;
  if (!has_local)
    total += T * J * 9 * f4;
  if (!given(n, arrays, "global_rot_mats"))
    total += T * J * 9 * f4;
  if (!given(n, arrays, "posed_joints"))
    total += T * J * 3 * f4;
  return total;
}
