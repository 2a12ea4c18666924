/* glTF 2.0 binary (GLB) export, every skeleton, one file per sample:
 *   - a node per joint (index = joint index), named and parented as the skeleton, rest
 *     translation the neutral offset from the parent (the root: its neutral position), rest
 *     rotation identity. Kimodo's axes are glTF's (Y up, +Z forward, metres), so nothing is
 *     turned;
 *   - a skin over all joints; with identity rest rotations a joint's bind pose is a pure
 *     translation to its neutral position, so its inverse bind matrix is the translation by
 *     minus that;
 *   - unless glb_mesh is false, a "body" node (a scene root, as glTF wants skinned meshes)
 *     with the bone solids of glb_mesh.c;
 *   - one animation: per joint a rotation sampler (local rotations, x y z w, each key's sign
 *     chosen next to the key before so naive interpolation takes the short way), a
 *     translation sampler on the root (root_positions), key times t / fps, LINEAR.
 * The JSON document is built with kx_jsondoc (cJSON); the binary chunk holds one bufferView per kind of
 * data, each 4-byte aligned.
 * Speed: what depends only on the skeleton (and glb_mesh) — the nodes, the skin and its
 * inverse bind matrices, the mesh, the animation's samplers and channels — is built once
 * per skeleton by the same code, printed by cJSON, and copied into each file after (as raw
 * JSON and bytes): most of the document's numbers, and its only non-integer ones besides
 * fps and the last key time, are printed once. */
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "export/formats.h"
#include "export/glb_mesh.h"
#include "common/kx_jsondoc.h"
#include "motion/rotation.h"

#ifndef KX_ENGINE_VERSION
#define KX_ENGINE_VERSION "unknown"
#endif

_Static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "glb.c writes host floats");

#define GLB_MAGIC 0x46546C67u /* "glTF" */
#define GLB_CHUNK_JSON 0x4E4F534Au
#define GLB_CHUNK_BIN 0x004E4942u
#define GL_UNSIGNED_BYTE 5121
#define GL_UNSIGNED_SHORT 5123
#define GL_FLOAT 5126
#define GL_ARRAY_BUFFER 34962
#define GL_ELEMENT_ARRAY_BUFFER 34963

typedef struct glb_doc {
  kx_jdoc *doc;
  kx_jval *root, *views, *accessors;
  uint8_t *bin; /* the BIN chunk's bytes, sized up front */
  size_t len, cap;
} glb_doc;

static kx_jval *obj(glb_doc *d, kx_jval *p, const char *k) { return kx_jdoc_object(d->doc, p, k); }
static kx_jval *arr(glb_doc *d, kx_jval *p, const char *k) { return kx_jdoc_array(d->doc, p, k); }
static void num(glb_doc *d, kx_jval *p, const char *k, double v) {
  kx_jdoc_number(d->doc, p, k, v);
}
static void str(glb_doc *d, kx_jval *p, const char *k, const char *v) {
  kx_jdoc_string(d->doc, p, k, v);
}

static void floats(glb_doc *d, kx_jval *p, const char *k, const float *v, int n) {
  kx_jval *a = arr(d, p, k);
  for (int i = 0; i < n; i++) num(d, a, NULL, (double)v[i]);
}

static size_t pad4(size_t n) { return (n + 3u) & ~(size_t)3u; }

/* A bufferView of n bytes at the end of the BIN chunk; returns its index and where to fill
 * it (the room was sized by the caller, so this never reallocates). */
static int view(glb_doc *d, size_t n, int target, void **at) {
  if (d->len + pad4(n) > d->cap)
    abort(); /* bin_size() and this file disagree */
  *at = d->bin + d->len;
  kx_jval *v = obj(d, d->views, NULL);
  num(d, v, "buffer", 0);
  num(d, v, "byteOffset", (double)d->len);
  num(d, v, "byteLength", (double)n);
  if (target)
    num(d, v, "target", target);
  memset(d->bin + d->len + n, 0, pad4(n) - n);
  d->len += pad4(n);
  return kx_jdoc_size(d->views) - 1;
}

/* An accessor on view v; min/max (ncomp values each) when given. Returns its index. */
static int accessor(glb_doc *d, int v, size_t byte_offset, int component, int count,
                    const char *type, const float *min, const float *max, int ncomp) {
  kx_jval *a = obj(d, d->accessors, NULL);
  num(d, a, "bufferView", v);
  if (byte_offset)
    num(d, a, "byteOffset", (double)byte_offset);
  num(d, a, "componentType", component);
  num(d, a, "count", count);
  str(d, a, "type", type);
  if (min) {
    floats(d, a, "min", min, ncomp);
    floats(d, a, "max", max, ncomp);
  }
  return kx_jdoc_size(d->accessors) - 1;
}

/* Bytes of the BIN chunk for this motion, or 0 when over GLB's 32-bit lengths. */
static size_t bin_size(const kx_motion *m, const kx_glb_mesh *mesh) {
  const uint64_t T = (uint64_t)m->T, J = (uint64_t)m->J;
  uint64_t n = pad4(J * 64) + pad4(T * 4) + J * T * 16 + T * 12;
  if (mesh)
    n += (uint64_t)mesh->n_verts * (12 + 4 + 16) + pad4((uint64_t)mesh->n_tris * 6);
  return n > UINT32_MAX - (1u << 20) ? 0 : (size_t)n;
}

static void add_nodes(glb_doc *d, kx_jval *nodes, const kx_skeleton *s) {
  for (int j = 0; j < s->num_joints; j++) {
    kx_jval *n = obj(d, nodes, NULL);
    str(d, n, "name", s->joint_names[j]);
    const int p = s->parents[j];
    float t[3];
    for (int k = 0; k < 3; k++)
      t[k] = (float)(s->neutral_joints[j][k] - (p < 0 ? 0.0 : s->neutral_joints[p][k]));
    floats(d, n, "translation", t, 3);
    kx_jval *children = NULL;
    for (int c = j + 1; c < s->num_joints; c++)
      if (s->parents[c] == j) {
        if (!children)
          children = arr(d, n, "children");
        num(d, children, NULL, c);
      }
  }
}

static void add_skin(glb_doc *d, const kx_skeleton *s) {
  const int J = s->num_joints;
  float *ibm;
  int v = view(d, (size_t)J * 64, 0, (void **)&ibm);
  for (int j = 0; j < J; j++) {
    float *M = ibm + (size_t)j * 16; /* column-major */
    memset(M, 0, 64);
    M[0] = M[5] = M[10] = M[15] = 1.0f;
    for (int k = 0; k < 3; k++) M[12 + k] = (float)-s->neutral_joints[j][k];
  }
  kx_jval *skin = obj(d, arr(d, d->root, "skins"), NULL);
  str(d, skin, "name", s->name);
  num(d, skin, "inverseBindMatrices", accessor(d, v, 0, GL_FLOAT, J, "MAT4", NULL, NULL, 0));
  num(d, skin, "skeleton", 0);
  kx_jval *joints = arr(d, skin, "joints");
  for (int j = 0; j < J; j++) num(d, joints, NULL, j);
}

static void add_mesh(glb_doc *d, kx_jval *nodes, const kx_glb_mesh *mesh) {
  const size_t nv = (size_t)mesh->n_verts;
  void *at;
  int vp = view(d, nv * 12, GL_ARRAY_BUFFER, &at);
  memcpy(at, mesh->positions, nv * 12);
  int vj = view(d, nv * 4, GL_ARRAY_BUFFER, &at);
  memcpy(at, mesh->joints, nv * 4);
  int vw = view(d, nv * 16, GL_ARRAY_BUFFER, &at);
  memcpy(at, mesh->weights, nv * 16);
  int vi = view(d, (size_t)mesh->n_tris * 6, GL_ELEMENT_ARRAY_BUFFER, &at);
  memcpy(at, mesh->indices, (size_t)mesh->n_tris * 6);
  kx_jval *prim = obj(d, arr(d, obj(d, arr(d, d->root, "meshes"), NULL), "primitives"), NULL);
  kx_jval *attr = obj(d, prim, "attributes");
  num(d, attr, "POSITION",
      accessor(d, vp, 0, GL_FLOAT, mesh->n_verts, "VEC3", mesh->min, mesh->max, 3));
  num(d, attr, "JOINTS_0",
      accessor(d, vj, 0, GL_UNSIGNED_BYTE, mesh->n_verts, "VEC4", NULL, NULL, 0));
  num(d, attr, "WEIGHTS_0", accessor(d, vw, 0, GL_FLOAT, mesh->n_verts, "VEC4", NULL, NULL, 0));
  num(d, prim, "indices",
      accessor(d, vi, 0, GL_UNSIGNED_SHORT, mesh->n_tris * 3, "SCALAR", NULL, NULL, 0));
  kx_jval *body = obj(d, nodes, NULL);
  str(d, body, "name", "body");
  num(d, body, "mesh", 0);
  num(d, body, "skin", 0);
}

static void channel(glb_doc *d, kx_jval *samplers, kx_jval *channels, int input, int output,
                    int node, const char *path) {
  kx_jval *s = obj(d, samplers, NULL);
  num(d, s, "input", input);
  num(d, s, "output", output);
  str(d, s, "interpolation", "LINEAR");
  kx_jval *c = obj(d, channels, NULL);
  num(d, c, "sampler", kx_jdoc_size(samplers) - 1);
  kx_jval *t = obj(d, c, "target");
  num(d, t, "node", node);
  str(d, t, "path", path);
}

/* The animation's samplers and channels: per joint a rotation from accessor at + 1 + j, then
 * the root's translation from at + 1 + J, all keyed by accessor at (the key times). */
static void add_channels(glb_doc *d, int J, int at) {
  kx_jval *anim = obj(d, arr(d, d->root, "animations"), NULL);
  str(d, anim, "name", "motion");
  kx_jval *samplers = arr(d, anim, "samplers"), *channels = arr(d, anim, "channels");
  for (int j = 0; j < J; j++) channel(d, samplers, channels, at, at + 1 + j, j, "rotation");
  channel(d, samplers, channels, at, at + 1 + J, 0, "translation");
}

/* The key times, the rotations and the root positions with their views and accessors.
 * Returns -1 when the key times do not increase in float32 (a very long clip at a very
 * high rate). */
static int add_samples(glb_doc *d, const kx_motion *m, kx_error *err) {
  const int T = m->T, J = m->J;
  float *times;
  int vt = view(d, (size_t)T * 4, 0, (void **)&times);
  for (int t = 0; t < T; t++) {
    times[t] = (float)((double)t / m->fps);
    if (t > 0 && !(times[t] > times[t - 1]))
      return kx_fail(err, KX_E_BAD_REQUEST,
                     "fps: %d frames at %g fps give key times float32 cannot tell apart", T,
                     m->fps);
  }
  const float tmin = times[0], tmax = times[T - 1];
  accessor(d, vt, 0, GL_FLOAT, T, "SCALAR", &tmin, &tmax, 1);
  float *rot;
  int vr = view(d, (size_t)J * T * 16, 0, (void **)&rot);
  for (int j = 0; j < J; j++) { /* joint-major: one accessor per joint */
    float *q = rot + (size_t)j * T * 4;
    double prev[4] = {0, 0, 0, 1};
    for (int t = 0; t < T; t++) {
      double L[9], wxyz[4];
      const float *Lf = m->local_rot_mats + ((size_t)t * J + j) * 9;
      for (int k = 0; k < 9; k++) L[k] = Lf[k]; /* kx_mat3_from_f32, inlined */
      kx_mat3_to_quat(L, wxyz);
      double x[4] = {wxyz[1], wxyz[2], wxyz[3], wxyz[0]};
      if (x[0] * prev[0] + x[1] * prev[1] + x[2] * prev[2] + x[3] * prev[3] < 0.0)
        for (int k = 0; k < 4; k++) x[k] = -x[k];
      for (int k = 0; k < 4; k++) q[(size_t)t * 4 + k] = (float)x[k], prev[k] = x[k];
    }
  }
  float *pos;
  int vp = view(d, (size_t)T * 12, 0, (void **)&pos);
  memcpy(pos, m->root_positions, (size_t)T * 12);
  for (int j = 0; j < J; j++)
    accessor(d, vr, (size_t)j * T * 16, GL_FLOAT, T, "VEC4", NULL, NULL, 0);
  accessor(d, vp, 0, GL_FLOAT, T, "VEC3", NULL, NULL, 0);
  return 0;
}

/* A skeleton's fixed parts: JSON text as cJSON prints it there, and the BIN chunk's first
 * bytes (inverse bind matrices, then the mesh's views). */
#define GLB_FIXED_MAX 5 /* bufferViews / accessors before the samples': IBM and 4 of the mesh */
typedef struct glb_static {
  int ready;
  int has_mesh;
  kx_glb_mesh mesh;
  uint8_t *bin;
  size_t bin_len;
  char *nodes, *skins, *meshes, *animations;
  char *views[GLB_FIXED_MAX], *accessors[GLB_FIXED_MAX];
  int n_fixed;
} glb_static;

static void static_free(glb_static *st) {
  kx_jdoc_free_text(st->nodes);
  kx_jdoc_free_text(st->skins);
  kx_jdoc_free_text(st->meshes);
  kx_jdoc_free_text(st->animations);
  for (int i = 0; i < GLB_FIXED_MAX; i++) {
    kx_jdoc_free_text(st->views[i]);
    kx_jdoc_free_text(st->accessors[i]);
  }
  free(st->bin);
  if (st->has_mesh)
    kx_glb_mesh_free(&st->mesh);
  memset(st, 0, sizeof *st);
}

/* Builds st for skeleton s with the code that wrote them into each file before. */
static int static_build(const kx_skeleton *s, int with_mesh, glb_static *st, kx_error *err) {
  memset(st, 0, sizeof *st);
  if (with_mesh) {
    if (kx_glb_mesh_build(s, &st->mesh, err) < 0)
      return -1;
    st->has_mesh = 1;
  }
  const kx_glb_mesh *mp = with_mesh ? &st->mesh : NULL;
  glb_doc d = {.doc = kx_jdoc_new()};
  d.root = d.doc ? kx_jdoc_root(d.doc) : NULL;
  d.cap = pad4((size_t)s->num_joints * 64) +
          (mp ? (size_t)mp->n_verts * (12 + 4 + 16) + pad4((size_t)mp->n_tris * 6) : 0);
  d.bin = malloc(d.cap);
  int rc = -1;
  if (d.root && d.bin) {
    kx_jval *nodes = arr(&d, d.root, "nodes");
    d.views = arr(&d, d.root, "bufferViews");
    d.accessors = arr(&d, d.root, "accessors");
    add_nodes(&d, nodes, s);
    add_skin(&d, s);
    if (mp)
      add_mesh(&d, nodes, mp);
    add_channels(&d, s->num_joints, kx_jdoc_size(d.accessors));
    st->n_fixed = kx_jdoc_size(d.views);
    int ok = st->n_fixed == kx_jdoc_size(d.accessors) && st->n_fixed <= GLB_FIXED_MAX;
    for (int i = 0; ok && i < st->n_fixed; i++) {
      st->views[i] = kx_jdoc_print_value(kx_jdoc_item(d.views, i));
      st->accessors[i] = kx_jdoc_print_value(kx_jdoc_item(d.accessors, i));
      ok = st->views[i] && st->accessors[i];
    }
    int k = 3; /* the root's items: nodes, bufferViews, accessors, skins, [meshes], animations */
    st->nodes = kx_jdoc_print_value(nodes);
    st->skins = kx_jdoc_print_value(kx_jdoc_item(d.root, k++));
    st->meshes = mp ? kx_jdoc_print_value(kx_jdoc_item(d.root, k++)) : NULL;
    st->animations = kx_jdoc_print_value(kx_jdoc_item(d.root, k));
    if (ok && st->nodes && st->skins && (st->meshes || !mp) && st->animations) {
      st->bin = d.bin, st->bin_len = d.len, d.bin = NULL;
      rc = 0;
    }
  }
  kx_jdoc_free(d.doc);
  free(d.bin);
  if (rc < 0) {
    static_free(st);
    return kx_fail(err, KX_E_INTERNAL, "glb: out of memory for the skeleton's parts");
  }
  st->ready = 1;
  return 0;
}

/* The table's skeletons' fixed parts are built once and kept; any other skeleton's into own
 * (the caller frees it). */
static pthread_mutex_t glb_cache_lock = PTHREAD_MUTEX_INITIALIZER;
static glb_static glb_cache[KX_SKEL_COUNT][2];

static const glb_static *static_get(const kx_skeleton *s, int mesh, glb_static *own,
                                    kx_error *err) {
  if ((unsigned)s->id >= KX_SKEL_COUNT || kx_skeleton_get(s->id) != s)
    return static_build(s, mesh, own, err) < 0 ? NULL : own;
  pthread_mutex_lock(&glb_cache_lock);
  glb_static *st = &glb_cache[s->id][mesh != 0];
  int rc = st->ready ? 0 : static_build(s, mesh, st, err);
  pthread_mutex_unlock(&glb_cache_lock);
  return rc < 0 ? NULL : st;
}

static int write_glb(kx_sink *sink, const char *json, const glb_doc *d, kx_error *err) {
  const size_t jlen = strlen(json), jpad = pad4(jlen);
  const uint64_t total = 12 + 8 + jpad + 8 + d->len;
  if (total > UINT32_MAX)
    return kx_fail(err, KX_E_TOO_LARGE, "glb: %llu bytes exceed GLB's 4 GiB limit",
                   (unsigned long long)total);
  const uint32_t head[5] = {GLB_MAGIC, 2, (uint32_t)total, (uint32_t)jpad, GLB_CHUNK_JSON};
  const uint32_t bin_head[2] = {(uint32_t)d->len, GLB_CHUNK_BIN};
  static const char spaces[4] = {' ', ' ', ' ', ' '};
  if (kx_sink_write(sink, head, sizeof head, err) < 0 || kx_sink_write(sink, json, jlen, err) < 0 ||
      kx_sink_write(sink, spaces, jpad - jlen, err) < 0 ||
      kx_sink_write(sink, bin_head, sizeof bin_head, err) < 0)
    return -1;
  return kx_sink_write(sink, d->bin, d->len, err);
}

int kx_export_glb(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err) {
  const kx_skeleton *s = m->skel;
  if (!s || m->J != s->num_joints || m->T < 1 || !m->local_rot_mats || !m->root_positions)
    return kx_fail(err, KX_E_INTERNAL, "glb: motion is not a normalised motion");
  if (s->parents[0] >= 0)
    return kx_fail(err, KX_E_INTERNAL, "glb: skeleton %s does not start at its root", s->name);
  if (!(m->fps > 0.0) || !isfinite(m->fps))
    return kx_fail(err, KX_E_INTERNAL, "glb: fps %g", m->fps);
  glb_static own = {0};
  const glb_static *st = static_get(s, kx_options_bool(o, "glb_mesh"), &own, err);
  if (!st)
    return -1;
  int rc = -1;
  char *json = NULL;
  glb_doc d = {.doc = kx_jdoc_new()};
  d.root = d.doc ? kx_jdoc_root(d.doc) : NULL;
  d.cap = bin_size(m, st->has_mesh ? &st->mesh : NULL);
  if (d.cap == 0) {
    kx_fail(err, KX_E_TOO_LARGE, "glb: %d frames of %d joints exceed GLB's 4 GiB limit", m->T,
            m->J);
    goto out;
  }
  d.bin = malloc(d.cap);
  if (!d.root || !d.bin)
    goto oom;
  memcpy(d.bin, st->bin, st->bin_len);
  d.len = st->bin_len;

  kx_jval *asset = obj(&d, d.root, "asset");
  str(&d, asset, "version", "2.0");
  str(&d, asset, "generator", "kimodo-exportd " KX_ENGINE_VERSION);
  kx_jval *extras = obj(&d, asset, "extras");
  str(&d, extras, "skeleton", s->name);
  num(&d, extras, "fps", m->fps);
  num(&d, d.root, "scene", 0);
  kx_jval *scene = obj(&d, arr(&d, d.root, "scenes"), NULL);
  kx_jval *scene_nodes = arr(&d, scene, "nodes");
  num(&d, scene_nodes, NULL, 0);
  if (st->has_mesh)
    num(&d, scene_nodes, NULL, s->num_joints);
  kx_jdoc_raw(d.doc, d.root, "nodes", st->nodes);
  d.views = arr(&d, d.root, "bufferViews");
  d.accessors = arr(&d, d.root, "accessors");
  for (int i = 0; i < st->n_fixed; i++) {
    kx_jdoc_raw(d.doc, d.views, NULL, st->views[i]);
    kx_jdoc_raw(d.doc, d.accessors, NULL, st->accessors[i]);
  }
  kx_jdoc_raw(d.doc, d.root, "skins", st->skins);
  if (st->has_mesh)
    kx_jdoc_raw(d.doc, d.root, "meshes", st->meshes);
  if (add_samples(&d, m, err) < 0)
    goto out;
  kx_jdoc_raw(d.doc, d.root, "animations", st->animations);
  num(&d, obj(&d, arr(&d, d.root, "buffers"), NULL), "byteLength", (double)d.len);
  if (!(json = kx_jdoc_print(d.doc)))
    goto oom;
  rc = write_glb(sink, json, &d, err);
  goto out;
oom:
  kx_fail(err, KX_E_INTERNAL, "glb: out of memory");
out:
  kx_jdoc_free_text(json);
  kx_jdoc_free(d.doc);
  free(d.bin);
  if (st == &own)
    static_free(&own);
  return rc;
}
