/* Skeleton lookup over the generated tables (skeleton_tables.c). */
#include "motion/skeleton.h"

#include <string.h>

extern const kx_skeleton kx_skeleton_somaskel30;
extern const kx_skeleton kx_skeleton_somaskel77;
extern const kx_skeleton kx_skeleton_g1skel34;
extern const kx_skeleton kx_skeleton_smplx22;

const kx_skeleton *kx_skeleton_get(kx_skel_id id) {
  switch (id) {
  case KX_SKEL_SOMA30:
    return &kx_skeleton_somaskel30;
  case KX_SKEL_SOMA77:
    return &kx_skeleton_somaskel77;
  case KX_SKEL_G1SKEL34:
    return &kx_skeleton_g1skel34;
  case KX_SKEL_SMPLX22:
    return &kx_skeleton_smplx22;
  default:
    return NULL;
  }
}

int kx_skeleton_joint(const kx_skeleton *s, const char *name) {
  if (!s || !name)
    return -1;
  for (int j = 0; j < s->num_joints; j++)
    if (strcmp(s->joint_names[j], name) == 0)
      return j;
  return -1;
}

const char *kx_skel_name(kx_skel_id id) {
  const kx_skeleton *s = kx_skeleton_get(id);
  return s ? s->name : NULL;
}

int kx_skel_joints(kx_skel_id id) {
  const kx_skeleton *s = kx_skeleton_get(id);
  return s ? s->num_joints : 0;
}

kx_skel_id kx_skel_from_name(const char *name) {
  for (int i = 0; name != NULL && i < KX_SKEL_COUNT; i++)
    if (strcmp(kx_skel_name((kx_skel_id)i), name) == 0)
      return (kx_skel_id)i;
  return KX_SKEL_COUNT;
}
