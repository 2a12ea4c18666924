/* What fbx.c, fbx_anim.c and fbx_mesh.c share: the object ids of one file and the parts
 * of the document each writes. Ids are fixed per kind and index (so files are
 * reproducible) and never 0, the scene root's. */
#ifndef KX_FBX_DOC_H
#define KX_FBX_DOC_H

#include <stdint.h>

#include "export/fbx_node.h"
#include "export/glb_mesh.h"
#include "motion/motion.h"

#define KX_FBX_TICKS_PER_SECOND INT64_C(46186158000) /* FBX's KTime unit */
#define KX_FBX_CM_PER_M 100.0                        /* UnitScaleFactor 1: centimetres */

enum {
  FBX_ID_DOCUMENT = 1,
  FBX_ID_STACK,
  FBX_ID_LAYER,
  FBX_ID_POSE,
  FBX_ID_BODY_MODEL,
  FBX_ID_BODY_GEOMETRY,
  FBX_ID_SKIN,
  FBX_ID_ROOT_T_NODE,
  FBX_ID_ROOT_T_CURVE, /* + axis */
};
#define FBX_ID_BASE(kind) ((int64_t)(kind) << 20)
#define FBX_ID_MODEL(j) (FBX_ID_BASE(1) + (j))
#define FBX_ID_ATTR(j) (FBX_ID_BASE(2) + (j))
#define FBX_ID_R_NODE(j) (FBX_ID_BASE(3) + (j))
#define FBX_ID_R_CURVE(j, axis) (FBX_ID_BASE(4) + 3 * (int64_t)(j) + (axis))
#define FBX_ID_CLUSTER(j) (FBX_ID_BASE(5) + (j))

/* Key times of frame t at fps (exact when fps divides the tick rate). */
int64_t kx_fbx_ktime(int t, double fps);

/* fbx_anim.c: the stack, the layer, per joint a rotation curve node with its three
 * curves and the root's translation node and curves, into Objects; their connections
 * into Connections. Returns -1 on out of memory (w->failed set). */
int kx_fbx_write_animation(kx_fbx_w *w, const kx_motion *m);
void kx_fbx_connect_animation(kx_fbx_w *w, const kx_motion *m);

/* fbx_mesh.c: the bone-solid mesh (glb_mesh.c's) as a Mesh model and geometry, a Skin and a
 * Cluster per joint that has vertices. */
int kx_fbx_mesh_clusters(const kx_glb_mesh *mesh, int J);
void kx_fbx_write_mesh(kx_fbx_w *w, const kx_skeleton *s, const kx_glb_mesh *mesh);
void kx_fbx_connect_mesh(kx_fbx_w *w, const kx_skeleton *s, const kx_glb_mesh *mesh);

/* A translation matrix (FBX's 16 doubles, translation in elements 12..14). */
void kx_fbx_translation(const double t[3], double scale, double out[16]);

#endif
