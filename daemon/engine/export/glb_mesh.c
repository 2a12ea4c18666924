/* Bone solids for the GLB export; see glb_mesh.h. */
#include "export/glb_mesh.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define BONE_MIN_LENGTH 1e-6
#define WAIST_AT 0.2 /* of the bone's length from its head */

static double clampd(double v, double lo, double hi) { return v < lo ? lo : v > hi ? hi : v; }

static void cross(const double a[3], const double b[3], double out[3]) {
  out[0] = a[1] * b[2] - a[2] * b[1];
  out[1] = a[2] * b[0] - a[0] * b[2];
  out[2] = a[0] * b[1] - a[1] * b[0];
}

static double norm(const double v[3]) { return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }

/* One bone from head to tail: six vertices from v0, eight triangles. u × v = d, so the
 * head's faces (head, r[k+1], r[k]) and the tail's (tail, r[k], r[k+1]) face outwards. */
static void add_bone(kx_glb_mesh *m, int joint, const double head[3], const double tail[3],
                     double len) {
  double d[3], a[3] = {0, 0, 0}, u[3], v[3];
  for (int k = 0; k < 3; k++) d[k] = (tail[k] - head[k]) / len;
  int least = 0; /* the axis least along d keeps u well defined */
  for (int k = 1; k < 3; k++)
    if (fabs(d[k]) < fabs(d[least]))
      least = k;
  a[least] = 1.0;
  cross(d, a, u);
  double nu = norm(u);
  for (int k = 0; k < 3; k++) u[k] /= nu;
  cross(d, u, v);
  const double r = clampd(0.1 * len, 0.002, 0.03);
  double pts[KX_GLB_BONE_VERTS][3];
  for (int k = 0; k < 3; k++) {
    const double c = head[k] + WAIST_AT * (tail[k] - head[k]);
    pts[0][k] = head[k];
    pts[1][k] = c + r * u[k];
    pts[2][k] = c + r * v[k];
    pts[3][k] = c - r * u[k];
    pts[4][k] = c - r * v[k];
    pts[5][k] = tail[k];
  }
  const int v0 = m->n_verts;
  for (int i = 0; i < KX_GLB_BONE_VERTS; i++) {
    float *p = m->positions + (size_t)(v0 + i) * 3;
    for (int k = 0; k < 3; k++) {
      p[k] = (float)pts[i][k];
      if (p[k] < m->min[k])
        m->min[k] = p[k];
      if (p[k] > m->max[k])
        m->max[k] = p[k];
    }
    uint8_t *jn = m->joints + (size_t)(v0 + i) * 4;
    jn[0] = (uint8_t)joint, jn[1] = jn[2] = jn[3] = 0;
    float *w = m->weights + (size_t)(v0 + i) * 4;
    w[0] = 1.0f, w[1] = w[2] = w[3] = 0.0f;
  }
  uint16_t *t = m->indices + (size_t)m->n_tris * 3;
  for (int k = 0; k < 4; k++) {
    const int rk = v0 + 1 + k, rn = v0 + 1 + (k + 1) % 4;
    t[k * 3 + 0] = (uint16_t)v0, t[k * 3 + 1] = (uint16_t)rn, t[k * 3 + 2] = (uint16_t)rk;
    t[12 + k * 3 + 0] = (uint16_t)(v0 + 5), t[12 + k * 3 + 1] = (uint16_t)rk,
                   t[12 + k * 3 + 2] = (uint16_t)rn;
  }
  m->n_verts += KX_GLB_BONE_VERTS;
  m->n_tris += KX_GLB_BONE_TRIS;
}

int kx_glb_mesh_build(const kx_skeleton *s, kx_glb_mesh *out, kx_error *err) {
  memset(out, 0, sizeof *out);
  const int J = s->num_joints;
  if (J > 256 || (size_t)J * KX_GLB_BONE_VERTS > 65535)
    return kx_fail(err, KX_E_INTERNAL, "glb: skeleton %s has too many joints for the mesh",
                   s->name);
  const size_t nv = (size_t)J * KX_GLB_BONE_VERTS, nt = (size_t)J * KX_GLB_BONE_TRIS;
  out->positions = malloc(nv * 3 * sizeof(float));
  out->joints = malloc(nv * 4);
  out->weights = malloc(nv * 4 * sizeof(float));
  out->indices = malloc(nt * 3 * sizeof(uint16_t));
  if (!out->positions || !out->joints || !out->weights || !out->indices) {
    kx_glb_mesh_free(out);
    return kx_fail(err, KX_E_INTERNAL, "glb: out of memory for the mesh");
  }
  for (int k = 0; k < 3; k++) out->min[k] = INFINITY, out->max[k] = -INFINITY;
  for (int c = 0; c < J; c++) {
    const int p = s->parents[c];
    if (p < 0)
      continue;
    const double *head = s->neutral_joints[p], *tail = s->neutral_joints[c];
    const double d[3] = {tail[0] - head[0], tail[1] - head[1], tail[2] - head[2]};
    const double len = norm(d);
    if (len >= BONE_MIN_LENGTH)
      add_bone(out, p, head, tail, len);
  }
  if (out->n_verts == 0) {
    kx_glb_mesh_free(out);
    return kx_fail(err, KX_E_INTERNAL, "glb: skeleton %s has no bone to draw", s->name);
  }
  return 0;
}

void kx_glb_mesh_free(kx_glb_mesh *m) {
  free(m->positions);
  free(m->joints);
  free(m->weights);
  free(m->indices);
  memset(m, 0, sizeof *m);
}
