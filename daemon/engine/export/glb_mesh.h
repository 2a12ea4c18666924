/* The small body mesh the GLB and FBX exports carry so that every viewer shows the motion: one
 * slim octahedral solid per bone (a joint to each of its children), every vertex weighted
 * fully to the bone's parent joint, in the skeleton's rest layout (neutral joints, metres). */
#ifndef KX_GLB_MESH_H
#define KX_GLB_MESH_H

#include <stdint.h>

#include "common/kx_error.h"
#include "motion/skeleton.h"

#define KX_GLB_BONE_VERTS 6 /* head, four around the waist, tail */
#define KX_GLB_BONE_TRIS 8

typedef struct kx_glb_mesh {
  int n_verts, n_tris;
  float *positions;     /* [n_verts,3] */
  uint8_t *joints;      /* [n_verts,4]: the bone's joint, then unused zeros */
  float *weights;       /* [n_verts,4]: 1 0 0 0 */
  uint16_t *indices;    /* [n_tris,3], counter-clockwise seen from outside */
  float min[3], max[3]; /* of positions */
} kx_glb_mesh;

/* Bones shorter than 1e-6 m get no solid. internal on out of memory or a skeleton too big
 * for byte joint indices / 16-bit vertex indices. */
int kx_glb_mesh_build(const kx_skeleton *s, kx_glb_mesh *out, kx_error *err);
void kx_glb_mesh_free(kx_glb_mesh *m);

#endif
