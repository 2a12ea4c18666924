/* fbx_mesh: the GLB's bone solids (glb_mesh.c) in FBX: a Mesh model "body" at the origin
 * with its Geometry (vertices in centimetres, triangles), a Skin deformer and, per joint
 * that owns vertices, a Cluster (Indexes, Weights 1, Transform = the joint's rest global
 * matrix inverted, TransformLink = that matrix; rest rotations are identity, so both are
 * translations). */
#include <stdlib.h>

#include "export/fbx_doc.h"

void kx_fbx_translation(const double t[3], double scale, double out[16]) {
  for (int i = 0; i < 16; i++) out[i] = (i % 5 == 0) ? 1.0 : 0.0;
  for (int k = 0; k < 3; k++) out[12 + k] = t[k] * scale;
}

static int owns(const kx_glb_mesh *mesh, int j) {
  for (int v = 0; v < mesh->n_verts; v++)
    if (mesh->joints[(size_t)v * 4] == j)
      return 1;
  return 0;
}

int kx_fbx_mesh_clusters(const kx_glb_mesh *mesh, int J) {
  int n = 0;
  for (int j = 0; j < J; j++) n += owns(mesh, j);
  return n;
}

static void geometry(kx_fbx_w *w, const kx_glb_mesh *mesh) {
  const size_t nv = (size_t)mesh->n_verts, ni = (size_t)mesh->n_tris * 3;
  double *pos = malloc(nv * 3 * sizeof *pos);
  int32_t *idx = malloc(ni * sizeof *idx);
  if (!pos || !idx) {
    free(pos), free(idx);
    w->failed = 1;
    return;
  }
  for (size_t i = 0; i < nv * 3; i++) pos[i] = (double)mesh->positions[i] * KX_FBX_CM_PER_M;
  for (size_t i = 0; i < ni; i++) /* a polygon's last index is stored as -(i + 1) */
    idx[i] = (i % 3 == 2) ? -(int32_t)mesh->indices[i] - 1 : (int32_t)mesh->indices[i];
  kx_fbx_begin(w, "Geometry", 0);
  kx_fbx_i64(w, FBX_ID_BODY_GEOMETRY);
  kx_fbx_name_class(w, "body", "Geometry");
  kx_fbx_str(w, "Mesh");
  kx_fbx_node_i32(w, "GeometryVersion", 124);
  kx_fbx_begin(w, "Vertices", 0);
  kx_fbx_array(w, 'd', pos, (uint32_t)(nv * 3), 8);
  kx_fbx_end(w);
  kx_fbx_begin(w, "PolygonVertexIndex", 0);
  kx_fbx_array(w, 'i', idx, (uint32_t)ni, 4);
  kx_fbx_end(w);
  kx_fbx_end(w);
  free(pos), free(idx);
}

static void body_model(kx_fbx_w *w) {
  static const double zero[3] = {0, 0, 0}, one[3] = {1, 1, 1};
  kx_fbx_begin(w, "Model", 0);
  kx_fbx_i64(w, FBX_ID_BODY_MODEL);
  kx_fbx_name_class(w, "body", "Model");
  kx_fbx_str(w, "Mesh");
  kx_fbx_node_i32(w, "Version", 232);
  kx_fbx_begin(w, "Properties70", 0);
  kx_fbx_p_vec3(w, "Lcl Translation", "Lcl Translation", "", "A", zero);
  kx_fbx_p_vec3(w, "Lcl Rotation", "Lcl Rotation", "", "A", zero);
  kx_fbx_p_vec3(w, "Lcl Scaling", "Lcl Scaling", "", "A", one);
  kx_fbx_end(w);
  kx_fbx_node_str(w, "Culling", "CullingOff");
  kx_fbx_end(w);
}

static void cluster(kx_fbx_w *w, const kx_skeleton *s, const kx_glb_mesh *mesh, int j, int32_t *idx,
                    double *wt) {
  uint32_t n = 0;
  for (int v = 0; v < mesh->n_verts; v++)
    if (mesh->joints[(size_t)v * 4] == j)
      idx[n] = v, wt[n] = 1.0, n++;
  const double *p = s->neutral_joints[j];
  const double minus[3] = {-p[0], -p[1], -p[2]};
  double tr[16], link[16];
  kx_fbx_translation(minus, KX_FBX_CM_PER_M, tr);
  kx_fbx_translation(p, KX_FBX_CM_PER_M, link);
  kx_fbx_begin(w, "Deformer", 0);
  kx_fbx_i64(w, FBX_ID_CLUSTER(j));
  kx_fbx_name_class(w, s->joint_names[j], "SubDeformer");
  kx_fbx_str(w, "Cluster");
  kx_fbx_node_i32(w, "Version", 100);
  kx_fbx_begin(w, "Indexes", 0);
  kx_fbx_array(w, 'i', idx, n, 4);
  kx_fbx_end(w);
  kx_fbx_begin(w, "Weights", 0);
  kx_fbx_array(w, 'd', wt, n, 8);
  kx_fbx_end(w);
  kx_fbx_begin(w, "Transform", 0);
  kx_fbx_array(w, 'd', tr, 16, 8);
  kx_fbx_end(w);
  kx_fbx_begin(w, "TransformLink", 0);
  kx_fbx_array(w, 'd', link, 16, 8);
  kx_fbx_end(w);
  kx_fbx_end(w);
}

void kx_fbx_write_mesh(kx_fbx_w *w, const kx_skeleton *s, const kx_glb_mesh *mesh) {
  geometry(w, mesh);
  body_model(w);
  kx_fbx_begin(w, "Deformer", 0);
  kx_fbx_i64(w, FBX_ID_SKIN);
  kx_fbx_name_class(w, "body", "Deformer");
  kx_fbx_str(w, "Skin");
  kx_fbx_node_i32(w, "Version", 101);
  kx_fbx_node_f64(w, "Link_DeformAcuracy", 50.0);
  kx_fbx_end(w);
  int32_t *idx = malloc((size_t)mesh->n_verts * sizeof *idx);
  double *wt = malloc((size_t)mesh->n_verts * sizeof *wt);
  if (!idx || !wt) {
    w->failed = 1;
  } else {
    for (int j = 0; j < s->num_joints; j++)
      if (owns(mesh, j))
        cluster(w, s, mesh, j, idx, wt);
  }
  free(idx), free(wt);
}

void kx_fbx_connect_mesh(kx_fbx_w *w, const kx_skeleton *s, const kx_glb_mesh *mesh) {
  kx_fbx_connect(w, FBX_ID_BODY_MODEL, 0, NULL);
  kx_fbx_connect(w, FBX_ID_BODY_GEOMETRY, FBX_ID_BODY_MODEL, NULL);
  kx_fbx_connect(w, FBX_ID_SKIN, FBX_ID_BODY_GEOMETRY, NULL);
  for (int j = 0; j < s->num_joints; j++)
    if (owns(mesh, j)) {
      kx_fbx_connect(w, FBX_ID_CLUSTER(j), FBX_ID_SKIN, NULL);
      kx_fbx_connect(w, FBX_ID_MODEL(j), FBX_ID_CLUSTER(j), NULL);
    }
}
