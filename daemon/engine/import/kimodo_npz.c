/* Kimodo NPZ → motions: any subset of Kimodo's seven arrays (with local_rot_mats or
 * global_rot_mats), [T,...] or a batch [B,T,...]; the skeleton from the joint count (30 or
 * 77 SOMA, 34 G1, 22 SMPL-X). Other arrays pass through, sliced per sample when batched
 * with B first. The builder validates every value and names the array at fault. */
#include <stdlib.h>
#include <string.h>

#include "import/readers.h"

static kx_skel_id skeleton_of(int J) {
  for (int s = 0; s < KX_SKEL_COUNT; s++)
    if (kx_skel_joints((kx_skel_id)s) == J)
      return (kx_skel_id)s;
  return KX_SKEL_COUNT;
}

int kx_import_kimodo_npz(const kx_npz *z, const kx_import_options *o, kx_imported *out,
                         kx_error *err) {
  const kx_npz_array *rot = kx_npz_get(z, "local_rot_mats");
  if (!rot)
    rot = kx_npz_get(z, "global_rot_mats");
  if (!rot)
    return kx_fail(err, KX_E_BAD_REQUEST, "no local_rot_mats or global_rot_mats: not a Kimodo NPZ");
  if (rot->ndim != 4 && rot->ndim != 5)
    return kx_fail(err, KX_E_BAD_SHAPE, "%s: %d dimensions, [T,J,3,3] or [B,T,J,3,3]", rot->name,
                   rot->ndim);
  const int batched = rot->ndim == 5;
  const uint64_t B = batched ? rot->shape[0] : 1, T = rot->shape[batched];
  const uint64_t J = rot->shape[batched + 1];
  const kx_skel_id id = J <= 1000 ? skeleton_of((int)J) : KX_SKEL_COUNT;
  if (id == KX_SKEL_COUNT)
    return kx_fail(err, KX_E_UNKNOWN_SKELETON, "%s: %llu joints fit no Kimodo skeleton", rot->name,
                   (unsigned long long)J);
  if (B < 1 || B > 4096 || T < 1 || T > KX_IMPORT_MAX_FRAMES)
    return kx_fail(err, KX_E_BAD_SHAPE, "%s: %llu samples of %llu frames", rot->name,
                   (unsigned long long)B, (unsigned long long)T);
  if (z->n > KX_MOTION_MAX_ARRAYS)
    return kx_fail(err, KX_E_BAD_REQUEST, "%d arrays, at most %d", z->n, KX_MOTION_MAX_ARRAYS);
  kx_array_view views[KX_MOTION_MAX_ARRAYS];
  for (int i = 0; i < z->n; i++) {
    const kx_npz_array *a = &z->arrays[i];
    kx_dtype dt = kx_dtype_from_name(a->descr);
    if (dt == KX_DT_COUNT)
      return kx_fail(err, KX_E_BAD_DTYPE, "%s: dtype %s is not one of <f4 <f8 |b1 |u1", a->name,
                     a->descr);
    views[i].name = a->name;
    views[i].dtype = dt;
  }
  out->motions = calloc((size_t)B, sizeof *out->motions);
  if (!out->motions)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  out->skeleton = id;
  for (uint64_t b = 0; b < B; b++) {
    for (int i = 0; i < z->n; i++) {
      const kx_npz_array *a = &z->arrays[i];
      const int sliced = batched && a->ndim >= 1 && a->shape[0] == B &&
                         (kx_known_array_find(a->name) || B > 1);
      if (batched && kx_known_array_find(a->name) && !sliced)
        return kx_fail(err, KX_E_BAD_SHAPE, "%s: no batch axis of %llu samples", a->name,
                       (unsigned long long)B);
      views[i].ndim = a->ndim - sliced;
      views[i].shape = a->shape + sliced;
      views[i].data = (const uint8_t *)a->data + (sliced ? a->nbytes / B * b : 0);
    }
    const kx_motion_input in = {
        id, (int)T, o->source_fps > 0 ? o->source_fps : 30.0, (int)b, z->n, views, 0};
    if (kx_motion_build(&in, &out->motions[b], err) != 0)
      return -1;
    out->n++;
  }
  return 0;
}
