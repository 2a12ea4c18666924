/* The BVH's hierarchy, as Kimodo's exporter writes it (bvh.c): a `Root` wrapper at the
 * origin, then every joint with its OFFSET from its parent in centimetres, built once per
 * skeleton, rest layout and number style (hier_get). */
#include <pthread.h>
#include <stdio.h>

#include "export/bvh_out.h"

static const char *const bvh_six_channels =
    "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation";
static const char *const bvh_three_channels = "CHANNELS 3 Zrotation Yrotation Xrotation";

/* x rounded to float32. Out of line: GCC 12 at -O3 dropped the cast of an inline
 * (float)(a - b) stored back into a double here. */
static __attribute__((noinline)) double to_f32(double x) {
  volatile float f = (float)x;
  return f;
}

/* One line per hierarchy element; a line's longest part is three numbers. */
#define BVH_LINE_MAX (3 * KX_FMT_MAX + 512)

/* JOINT j and its subtree, children in joint-index order; appends j to order[]. */
static int write_joint(bvh_out *o, const kx_skeleton *s, const double (*b)[3], int j, int level,
                       int *order, int *n_order, kx_error *err) {
  const int *par = s->parents;
  order[(*n_order)++] = j;
  if (out_room(o, BVH_LINE_MAX * 4, err) < 0)
    return -1;
  out_indent(o, level);
  out_str(o, "JOINT ");
  out_str(o, s->joint_names[j]);
  out_str(o, "\n");
  out_indent(o, level);
  out_str(o, "{\n");
  double off[3];
  if (par[j] < 0) {
    /* Kimodo: b[root]·100, or 1 m up when that is the origin (somaskel77's BVH layout); the
     * position channels replace it anyway. */
    for (int k = 0; k < 3; k++) off[k] = b[j][k] * BVH_CM;
    if (off[0] == 0.0 && off[1] == 0.0 && off[2] == 0.0)
      off[1] = BVH_CM;
    for (int k = 0; k < 3 && o->kimodo; k++) off[k] = to_f32(off[k]); /* glm.vec3 */
  } else if (o->kimodo) { /* Kimodo: b·100 in double, the difference, a float32 (glm.vec3) */
    for (int k = 0; k < 3; k++) off[k] = to_f32(b[j][k] * BVH_CM - b[par[j]][k] * BVH_CM);
  } else {
    for (int k = 0; k < 3; k++) off[k] = (b[j][k] - b[par[j]][k]) * BVH_CM;
  }
  out_indent(o, level + 1);
  out_str(o, "OFFSET");
  for (int k = 0; k < 3; k++) {
    out_str(o, " ");
    if (o->kimodo) /* a float32 (above): the float32 formatter's text is the same, sooner */
      o->len += kx_fmt_round6f((float)off[k], o->buf + o->len);
    else
      out_num(o, off[k]);
  }
  out_str(o, "\n");
  out_indent(o, level + 1);
  out_str(o, par[j] < 0 ? bvh_six_channels : bvh_three_channels);
  out_str(o, "\n");
  for (int c = j + 1; c < s->num_joints; c++)
    if (par[c] == j && write_joint(o, s, b, c, level + 1, order, n_order, err) < 0)
      return -1;
  if (out_room(o, BVH_LINE_MAX, err) < 0)
    return -1;
  out_indent(o, level);
  out_str(o, "}\n");
  return 0;
}

/* The hierarchy's text before "}\nMOTION" and the joints' order. */
typedef struct bvh_hier {
  int ready;
  char *text;
  size_t len;
  int order[KX_MOTION_MAX_JOINTS];
} bvh_hier;

static int hier_build(const kx_skeleton *s, const double (*rest)[3], int kimodo, bvh_hier *h,
                      kx_error *err) {
  if (s->num_joints > KX_MOTION_MAX_JOINTS)
    return kx_fail(err, KX_E_INTERNAL, "bvh: skeleton %s has too many joints", s->name);
  int root = -1;
  for (int j = 0; j < s->num_joints && root < 0; j++)
    if (s->parents[j] < 0)
      root = j;
  if (root < 0)
    return kx_fail(err, KX_E_INTERNAL, "bvh: skeleton %s has no root joint", s->name);
  bvh_out o = {.kimodo = kimodo};
  if (out_room(&o, 16u << 10, err) < 0)
    return -1;
  out_str(&o, kimodo ? "HIERARCHY\nROOT Root\n{\n  OFFSET 0.0 0.0 0.0\n  "
                     : "HIERARCHY\nROOT Root\n{\n  OFFSET 0 0 0\n  ");
  out_str(&o, bvh_six_channels);
  out_str(&o, "\n");
  int n_order = 0;
  if (write_joint(&o, s, rest, root, 1, h->order, &n_order, err) < 0) {
    free(o.own);
    return -1;
  }
  if (n_order != s->num_joints) {
    free(o.own);
    return kx_fail(err, KX_E_INTERNAL, "bvh: skeleton %s is not one tree", s->name);
  }
  h->text = o.own, h->len = o.len, h->ready = 1;
  return 0;
}

/* The table's skeletons' hierarchies (on either rest layout, either number style) are built
 * once and kept: the same text on every export, a thirtieth of a 150-frame file's time. Any
 * other into own (the caller frees its text). */
static pthread_mutex_t hier_lock = PTHREAD_MUTEX_INITIALIZER;
static bvh_hier hier_cache[KX_SKEL_COUNT][2][2];

static const bvh_hier *hier_get(const kx_skeleton *s, const double (*rest)[3], int kimodo,
                                bvh_hier *own, kx_error *err) {
  const int layout = rest == s->neutral_joints ? 0 : rest == s->bvh_neutral_joints ? 1 : -1;
  if ((unsigned)s->id >= KX_SKEL_COUNT || kx_skeleton_get(s->id) != s || layout < 0)
    return hier_build(s, rest, kimodo, own, err) < 0 ? NULL : own;
  pthread_mutex_lock(&hier_lock);
  bvh_hier *h = &hier_cache[s->id][layout][kimodo != 0];
  const int rc = h->ready ? 0 : hier_build(s, rest, kimodo, h, err);
  pthread_mutex_unlock(&hier_lock);
  return rc < 0 ? NULL : h;
}

int kx_bvh_write_header(bvh_out *o, const kx_motion *m, const double (*rest)[3], int *order,
                        kx_error *err) {
  const kx_skeleton *s = m->skel;
  bvh_hier own = {0};
  const bvh_hier *h = hier_get(s, rest, o->kimodo, &own, err);
  if (!h)
    return -1;
  memcpy(order, h->order, sizeof(int) * (size_t)s->num_joints);
  for (size_t off = 0, n; off < h->len; off += n) { /* in pieces a room holds */
    n = h->len - off < (64u << 10) ? h->len - off : (64u << 10);
    if (out_room(o, n, err) < 0) {
      free(own.text);
      return -1;
    }
    out_mem(o, h->text + off, n);
  }
  free(own.text);
  if (out_room(o, BVH_LINE_MAX, err) < 0)
    return -1;
  char num[KX_FMT_MAX];
  kx_fmt_repr(1.0 / m->fps, num); /* Kimodo writes f"{1.0 / fps}", Python's repr */
  char line[KX_FMT_MAX + 64];
  int n = snprintf(line, sizeof line, "}\nMOTION\nFrames: %d\nFrame Time: %s\n", m->T, num);
  out_mem(o, line, (size_t)n);
  return 0;
}

/* write_joint's order without the text */
static void order_from(const kx_skeleton *s, int j, int *order, int *n_order) {
  order[(*n_order)++] = j;
  for (int c = j + 1; c < s->num_joints; c++)
    if (s->parents[c] == j)
      order_from(s, c, order, n_order);
}

int kx_bvh_joint_order(const kx_skeleton *s, int *order, kx_error *err) {
  int root = -1, n_order = 0;
  for (int j = 0; j < s->num_joints && root < 0; j++)
    if (s->parents[j] < 0)
      root = j;
  if (root < 0)
    return kx_fail(err, KX_E_INTERNAL, "bvh: skeleton %s has no root joint", s->name);
  order_from(s, root, order, &n_order);
  if (n_order != s->num_joints)
    return kx_fail(err, KX_E_INTERNAL, "bvh: skeleton %s is not one tree", s->name);
  return 0;
}
