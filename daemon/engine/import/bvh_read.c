/* SOMA BVH → motion on somaskel77. Reads Kimodo's own layout (a `Root` wrapper above Hips)
 * and BONES-SEED's (Hips as ROOT, End Site blocks), joints in any order as long as every
 * somaskel77 joint appears once under its Kimodo parent. Channels are taken in the order the
 * file lists them (intrinsic rotations, degrees; positions in centimetres).
 *
 * Rest pose: BONES-SEED's (OFFSETs from bvh_neutral_joints; the file's rotations are
 * re-expressed through the standard T-pose offsets S, so L = S[parent] L' S[j]ᵀ) or Kimodo's
 * standard T-pose (OFFSETs from neutral_joints; L = L'). AUTO picks the one the OFFSETs
 * match. Joint positions come from FK on the skeleton's own rest joints, not the OFFSETs.
 *
 * When every somaskel77 joint's rotation channels are Zrotation Yrotation Xrotation (as
 * Kimodo and our exporter write them), the file's angles are kept too, as pass-through
 * arrays: bvh_rotations [T,77,3] (float32 of each angle) and bvh_rotations_residual (the
 * angle minus that float32, also float32), so the BVH exporter can write the file's own
 * text back where the rotation still agrees (bvh.c); likewise the root's position in
 * centimetres, bvh_root_cm [T,3] and bvh_root_cm_residual (Kimodo's text prints the float32
 * of cm, which the metres of root_positions do not always give back). */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "import/readers.h"
#include "motion/m3.h"
#include "motion/rotation.h"
#include "motion/sincosv.h"
#include "import/text.h"

#define MAX_BVH_JOINTS (KX_MOTION_MAX_JOINTS + 1)
#define OFFSET_TOL_CM 1e-3 /* the exporter writes six decimals */

enum { XPOS, YPOS, ZPOS, XROT, YROT, ZROT };

typedef struct bvh_joint {
  char name[KX_TEXT_TOKEN_MAX];
  int parent; /* index in the file's list, -1 for ROOT */
  int line;
  double offset[3];
  int nch, ch[6];
  int first;  /* index of its first channel in a frame's values */
  int kimodo; /* somaskel77 index, -1 for the wrapper */
  int zyx[3]; /* its Z, Y, X angles' channels when its rotations are exactly those; zyx[0] -1 */

} bvh_joint;

typedef struct parser {
  kx_text t;
  double S[KX_MOTION_MAX_JOINTS][9]; /* the standard T-pose offsets, in double once */
  char tok[KX_TEXT_TOKEN_MAX];
  int line;
  bvh_joint j[MAX_BVH_JOINTS];
  int n, nch;
  kx_error *err;
} parser;

static int next(parser *p, const char *what) {
  int r = kx_text_token(&p->t, p->tok, &p->line, p->err);
  if (r < 0)
    return -1;
  if (r == 0)
    return kx_fail(p->err, KX_E_BAD_REQUEST, "line %d: file ends where %s was expected", p->t.line,
                   what);
  return 0;
}

static int expect(parser *p, const char *word) {
  if (next(p, word) != 0)
    return -1;
  if (strcmp(p->tok, word) != 0)
    return kx_fail(p->err, KX_E_BAD_REQUEST, "line %d: expected '%s', found '%.40s'", p->line, word,
                   p->tok);
  return 0;
}

static int number(parser *p, const char *what, double *v) {
  if (next(p, what) != 0)
    return -1;
  if (kx_text_number(p->tok, v) != 0)
    return kx_fail(p->err, KX_E_BAD_REQUEST, "line %d: %s: '%.40s' is not a number", p->line, what,
                   p->tok);
  return 0;
}

static int channel(const char *s) {
  static const char *const names[6] = {"Xposition", "Yposition", "Zposition",
                                       "Xrotation", "Yrotation", "Zrotation"};
  for (int i = 0; i < 6; i++)
    if (strcmp(s, names[i]) == 0)
      return i;
  return -1;
}

/* j->zyx: where its Z, Y and X angles are when its rotation channels are exactly those. */
static void zyx_of(bvh_joint *j) {
  int n = 0, at[3];
  j->zyx[0] = -1;
  for (int c = 0; c < j->nch; c++) {
    if (j->ch[c] <= ZPOS)
      continue;
    if (n == 3 || j->ch[c] != ZROT - n)
      return;
    at[n++] = j->first + c;
  }
  if (n == 3)
    memcpy(j->zyx, at, sizeof at);
}

/* After "ROOT name" or "JOINT name": the block. */
static int joint_block(parser *p, int parent, int depth) {
  if (p->n >= MAX_BVH_JOINTS)
    return kx_fail(p->err, KX_E_BAD_REQUEST, "line %d: more than %d joints", p->line,
                   MAX_BVH_JOINTS);
  if (depth > MAX_BVH_JOINTS)
    return kx_fail(p->err, KX_E_BAD_REQUEST, "line %d: hierarchy too deep", p->line);
  bvh_joint *j = &p->j[p->n];
  const int self = p->n++;
  memcpy(j->name, p->tok, sizeof j->name);
  j->parent = parent;
  j->line = p->line;
  if (expect(p, "{") || expect(p, "OFFSET"))
    return -1;
  for (int c = 0; c < 3; c++)
    if (number(p, "OFFSET", &j->offset[c]))
      return -1;
  if (expect(p, "CHANNELS"))
    return -1;
  double nch;
  if (number(p, "CHANNELS", &nch))
    return -1;
  if (nch < 0 || nch > 6 || nch != floor(nch))
    return kx_fail(p->err, KX_E_BAD_REQUEST, "line %d: joint %.40s: %g channels, 0 to 6", p->line,
                   j->name, nch);
  j->nch = (int)nch;
  j->first = p->nch;
  p->nch += j->nch;
  for (int c = 0; c < j->nch; c++) {
    if (next(p, "a channel"))
      return -1;
    if ((j->ch[c] = channel(p->tok)) < 0)
      return kx_fail(p->err, KX_E_BAD_REQUEST, "line %d: joint %.40s: unknown channel '%.40s'",
                     p->line, j->name, p->tok);
  }
  zyx_of(j);
  for (;;) {
    if (next(p, "JOINT, End Site or }"))
      return -1;
    if (strcmp(p->tok, "}") == 0)
      return 0;
    if (strcmp(p->tok, "JOINT") == 0) {
      if (next(p, "a joint name") || joint_block(p, self, depth + 1))
        return -1;
    } else if (strcmp(p->tok, "End") == 0) {
      double v;
      if (expect(p, "Site") || expect(p, "{") || expect(p, "OFFSET"))
        return -1;
      for (int c = 0; c < 3; c++)
        if (number(p, "OFFSET", &v))
          return -1;
      if (expect(p, "}"))
        return -1;
    } else {
      return kx_fail(p->err, KX_E_BAD_REQUEST,
                     "line %d: expected JOINT, End Site or }, found '%.40s'", p->line, p->tok);
    }
  }
}

/* Each file joint to its somaskel77 joint; the first that differs is named. */
static int match_hierarchy(parser *p, const kx_skeleton *s, int *by_kimodo, kx_error *err) {
  for (int k = 0; k < s->num_joints; k++) by_kimodo[k] = -1;
  int start = 0;
  if (p->n > 0 && strcmp(p->j[0].name, "Root") == 0 && kx_skeleton_joint(s, "Root") < 0) {
    p->j[0].kimodo = -1; /* Kimodo's wrapper */
    start = 1;
  }
  for (int i = start; i < p->n; i++) {
    bvh_joint *j = &p->j[i];
    int k = kx_skeleton_joint(s, j->name);
    if (k < 0)
      return kx_fail(err, KX_E_BAD_REQUEST, "line %d: joint '%.40s' is not a somaskel77 joint",
                     j->line, j->name);
    if (by_kimodo[k] >= 0)
      return kx_fail(err, KX_E_BAD_REQUEST, "line %d: joint '%.40s' appears twice", j->line,
                     j->name);
    const int want = s->parents[k];
    const int got = j->parent >= start ? p->j[j->parent].kimodo : -1;
    if (got != want)
      return kx_fail(err, KX_E_BAD_REQUEST,
                     "line %d: joint '%.40s' has parent '%.40s', somaskel77 has '%s'", j->line,
                     j->name, j->parent >= 0 ? p->j[j->parent].name : "(none)",
                     want >= 0 ? s->joint_names[want] : "(none)");
    j->kimodo = k;
    by_kimodo[k] = i;
  }
  for (int k = 0; k < s->num_joints; k++)
    if (by_kimodo[k] < 0)
      return kx_fail(err, KX_E_BAD_REQUEST, "joint '%s' of somaskel77 is missing",
                     s->joint_names[k]);
  return 0;
}

/* Largest OFFSET difference (cm) from rest layout b over the non-root joints, and where. */
static double offset_error(const parser *p, const kx_skeleton *s, const double (*b)[3],
                           const char **worst) {
  double e = 0.0;
  *worst = NULL;
  for (int i = 0; i < p->n; i++) {
    const bvh_joint *j = &p->j[i];
    if (j->kimodo <= 0)
      continue;
    const int par = s->parents[j->kimodo];
    for (int c = 0; c < 3; c++) {
      double d = fabs(j->offset[c] - (b[j->kimodo][c] - b[par][c]) * 100.0);
      if (d > e)
        e = d, *worst = j->name;
    }
  }
  return e;
}

static int rest_pose(const parser *p, const kx_skeleton *s, kx_bvh_rest want, kx_bvh_rest *out,
                     kx_error *err) {
  if (want != KX_BVH_REST_AUTO) {
    *out = want;
    return 0;
  }
  const char *wb, *ws;
  double eb = offset_error(p, s, s->bvh_neutral_joints, &wb);
  double es = offset_error(p, s, s->neutral_joints, &ws);
  if (eb <= OFFSET_TOL_CM)
    return *out = KX_BVH_REST_BONES, 0;
  if (es <= OFFSET_TOL_CM)
    return *out = KX_BVH_REST_STANDARD, 0;
  return kx_fail(err, KX_E_BAD_REQUEST,
                 "OFFSETs match neither rest pose (joint '%.40s' is %.3g cm from BONES-SEED's, "
                 "'%.40s' %.3g cm from the standard T-pose): give bvh_rest",
                 wb ? wb : "?", eb, ws ? ws : "?", es);
}

/* Where each somaskel77 joint's Z, Y and X angles are in a frame's values; 0 when some
 * joint's rotation channels are not exactly Zrotation Yrotation Xrotation in that order. */
static int zyx_channels(const parser *p, const int *by_kimodo, int J, int *at) {
  for (int k = 0; k < J; k++) {
    const bvh_joint *j = &p->j[by_kimodo[k]];
    if (j->zyx[0] < 0)
      return 0;
    memcpy(at + k * 3, j->zyx, sizeof j->zyx);
  }
  return 1;
}

static const int NEXT_AXIS[3] = {1, 2, 0}; /* (ax + 1) % 3 without the division */

/* E, the rotation by (cs, sn) about axis ax. */
static void axis_matrix(int ax, double cs, double sn, double E[9]) {
  const int u = NEXT_AXIS[ax], w = NEXT_AXIS[u];
  static const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  memcpy(E, I, sizeof I);
  E[u * 3 + u] = cs, E[u * 3 + w] = -sn, E[w * 3 + u] = sn, E[w * 3 + w] = cs;
}

/* R · E for E the rotation by (cs, sn) about axis ax, with kx_mat3_mul's bits. Its sums
 * run over k = 0, 1, 2, and a column of E has one exact zero (two in column ax); adding an
 * exact zero changes nothing but the sign of a zero result, so the other terms summed in
 * the same order are the value, save where that is zero: there the full sum is taken. */
static void rotate_axis(double R[9], int ax, double cs, double sn) {
  const int u = NEXT_AXIS[ax], w = NEXT_AXIS[u];
  double t[9];
  for (int i = 0; i < 3; i++) {
    const double *r = R + i * 3;
    const double pu = r[u] * cs, pw = r[w] * sn, qu = r[u] * -sn, qw = r[w] * cs;
    double *o = t + i * 3;
    o[ax] = r[ax];
    o[u] = u < w ? pu + pw : pw + pu;
    o[w] = u < w ? qu + qw : qw + qu;
    if (o[0] == 0.0 || o[1] == 0.0 || o[2] == 0.0) {
      double E[9];
      axis_matrix(ax, cs, sn, E);
      for (int j = 0; j < 3; j++) o[j] = r[0] * E[j] + r[1] * E[3 + j] + r[2] * E[6 + j];
    }
  }
  memcpy(R, t, sizeof t);
}

/* I · E with kx_mat3_mul's bits: each entry is the sum of E(i,j) and two products
 * 0 · E(k,j), one of which is 0 · (+0) (a zero of E's row ax or column ax), so a zero result
 * is +0 and any other is E(i,j): E + 0.0. A value that is not finite takes the product. */
static void first_axis(double R[9], int ax, double cs, double sn) {
  static const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  const int u = NEXT_AXIS[ax], w = NEXT_AXIS[u];
  if (!isfinite(cs) || !isfinite(sn)) {
    double E[9];
    axis_matrix(ax, cs, sn, E);
    kx_mat3_mul(I, E, R);
    return;
  }
  memcpy(R, I, sizeof I);
  R[u * 3 + u] = cs + 0.0, R[u * 3 + w] = -sn + 0.0, R[w * 3 + u] = sn + 0.0;
  R[w * 3 + w] = cs + 0.0;
}

/* Ez·Ey·Ex for a joint's Z, Y, X angles (degrees), with the bits of the products below.
 * The closed form's sums keep the products' terms less the exact zeros, which change nothing
 * but the sign of a zero result: it holds when no entry is zero (NaN fails the test too);
 * otherwise the products, from the same sines and cosines. Three zero angles give I with +0s,
 * as the products do. */
static void zyx_rotation(const double *v, const double *cs, const double *sn, const int at[3],
                         double R[9]) {
  static const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  const double dz = v[at[0]], dy = v[at[1]], dx = v[at[2]];
  if (dz == 0.0 && dy == 0.0 && dx == 0.0) {
    memcpy(R, I, sizeof I);
    return;
  }
  const double cz = cs[at[0]], sz = sn[at[0]], cy = cs[at[1]], sy = sn[at[1]], cx = cs[at[2]],
               sx = sn[at[2]];
  const double a = cz * sy, b = sz * sy; /* Ez·Ey's rows 0 and 1, column 2 */
  R[0] = cz * cy, R[1] = -sz * cx + a * sx, R[2] = -sz * -sx + a * cx;
  R[3] = sz * cy, R[4] = cz * cx + b * sx, R[5] = cz * -sx + b * cx;
  R[6] = -sy, R[7] = cy * sx, R[8] = cy * cx;
  int ok = 1;
  for (int i = 0; i < 9; i++) ok &= fabs(R[i]) > 0.0;
  if (ok)
    return;
  first_axis(R, 2, cz, sz);
  rotate_axis(R, 1, cy, sy);
  rotate_axis(R, 0, cx, sx);
}

/* A joint's rotation and translation (cm) in one frame, channels in file order. */
static void joint_frame(const bvh_joint *j, const double *v, const double *cs, const double *sn,
                        double R[9], double pos[3]) {
  static const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  if (j->zyx[0] >= 0) {
    zyx_rotation(v, cs, sn, j->zyx, R);
    memcpy(pos, j->offset, 3 * sizeof(double));
    for (int c = 0; c < j->nch; c++)
      if (j->ch[c] <= ZPOS)
        pos[j->ch[c]] = v[j->first + c];
    return;
  }
  memcpy(R, I, sizeof I);
  memcpy(pos, j->offset, 3 * sizeof(double));
  int first = 1;
  for (int c = 0; c < j->nch; c++) {
    const double a = v[j->first + c];
    if (j->ch[c] <= ZPOS) {
      pos[j->ch[c]] = a;
      continue;
    }
    const int ax = j->ch[c] - XROT, i = j->first + c;
    if (first) /* I · E: its zeros as kx_mat3_mul makes them */
      first_axis(R, ax, cs[i], sn[i]);
    else
      rotate_axis(R, ax, cs[i], sn[i]);
    first = 0;
  }
}

/* kx_mat3_mul_nt's and kx_mat3_mul's sums written out (a loop here is neither unrolled nor
 * cheaper than the call): the same terms in the same order, so the same bits. */
static inline void mul_nt(const double *a, const double *b, double *o) { /* a bᵀ */
  o[0] = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  o[1] = a[0] * b[3] + a[1] * b[4] + a[2] * b[5];
  o[2] = a[0] * b[6] + a[1] * b[7] + a[2] * b[8];
  o[3] = a[3] * b[0] + a[4] * b[1] + a[5] * b[2];
  o[4] = a[3] * b[3] + a[4] * b[4] + a[5] * b[5];
  o[5] = a[3] * b[6] + a[4] * b[7] + a[5] * b[8];
  o[6] = a[6] * b[0] + a[7] * b[1] + a[8] * b[2];
  o[7] = a[6] * b[3] + a[7] * b[4] + a[8] * b[5];
  o[8] = a[6] * b[6] + a[7] * b[7] + a[8] * b[8];
}

static inline void mul(const double *a, const double *b, double *o) { /* a b */
  o[0] = a[0] * b[0] + a[1] * b[3] + a[2] * b[6];
  o[1] = a[0] * b[1] + a[1] * b[4] + a[2] * b[7];
  o[2] = a[0] * b[2] + a[1] * b[5] + a[2] * b[8];
  o[3] = a[3] * b[0] + a[4] * b[3] + a[5] * b[6];
  o[4] = a[3] * b[1] + a[4] * b[4] + a[5] * b[7];
  o[5] = a[3] * b[2] + a[4] * b[5] + a[5] * b[8];
  o[6] = a[6] * b[0] + a[7] * b[3] + a[8] * b[6];
  o[7] = a[6] * b[1] + a[7] * b[4] + a[8] * b[7];
  o[8] = a[6] * b[2] + a[7] * b[5] + a[8] * b[8];
}

/* Frame t's local rotations on the Kimodo skeleton (in its rest pose: BONES-SEED's
 * re-expressed through the T-pose offsets) and its root in metres; with rootcm, the root's
 * centimetres as the file has them (float32 + residual, rows T on). */
static void frame_locals(const parser *p, const kx_skeleton *s, kx_bvh_rest rest,
                         const int *by_kimodo, const double *vals, int T, int t, float *local,
                         float *root, float *rootcm) {
  const int J = s->num_joints;
  const double *cs = vals + p->nch, *sn = vals + 2 * p->nch; /* kx_sincosv_deg's */
  double Rw[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, pw[3] = {0, 0, 0};
  if (p->j[0].kimodo < 0)
    joint_frame(&p->j[0], vals, cs, sn, Rw, pw);
  for (int k = 0; k < J; k++) {
    double R[9], pos[3], L[9], a[9];
    const bvh_joint *j = &p->j[by_kimodo[k]];
    const int par = s->parents[k];
    if (par >= 0 && j->zyx[0] >= 0) /* only the root's translation is used */
      zyx_rotation(vals, cs, sn, j->zyx, R);
    else
      joint_frame(j, vals, cs, sn, R, pos);
    if (par < 0) {
      double q[3];
      kx_mat3_mul(Rw, R, a);
      memcpy(R, a, sizeof a);
      kx_mat3_vec(Rw, pos, q);
      for (int c = 0; c < 3; c++) {
        const double cm = pw[c] + q[c];
        root[(size_t)t * 3 + c] = (float)(cm / 100.0);
        if (rootcm) { /* the root's centimetres as the file has them, float32 + residual */
          rootcm[(size_t)t * 3 + c] = (float)cm;
          rootcm[(size_t)(T + t) * 3 + c] = (float)(cm - (double)(float)cm);
        }
      }
    }
    if (rest == KX_BVH_REST_BONES) {
      mul_nt(R, p->S[k], a); /* L' S[j]ᵀ */
      if (par >= 0) {
        mul(p->S[par], a, L);
      } else {
        memcpy(L, a, sizeof a);
      }
    } else {
      memcpy(L, R, sizeof L);
    }
    m3_to_f32(L, local + ((size_t)t * J + k) * 9);
  }
}

int kx_import_bvh(const char *text, size_t len, const kx_import_options *o, kx_imported *out,
                  kx_error *err) {
  memset(out, 0, sizeof *out); /* nothing reserved yet (kx_import_reserve) */
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_SOMA77);
  parser *p = calloc(1, sizeof *p);
  if (!p)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  p->err = err;
  kx_text_init(&p->t, text, len);
  float *local = NULL, *root = NULL, *ang = NULL, *res = NULL, *rootcm = NULL;
  double *vals = NULL;
  int rc = -1, by_kimodo[KX_MOTION_MAX_JOINTS], at[KX_MOTION_MAX_JOINTS * 3];
  kx_bvh_rest rest = KX_BVH_REST_BONES;
  double frames, ft;
  if (expect(p, "HIERARCHY") || expect(p, "ROOT") || next(p, "a joint name") ||
      joint_block(p, -1, 0))
    goto done;
  if (match_hierarchy(p, s, by_kimodo, err) || rest_pose(p, s, o->bvh_rest, &rest, err))
    goto done;
  if (expect(p, "MOTION") || expect(p, "Frames:") || number(p, "Frames", &frames) ||
      expect(p, "Frame") || expect(p, "Time:") || number(p, "Frame Time", &ft))
    goto done;
  /* each value takes at least two bytes, so the text bounds the frames it can hold */
  const double room = (double)(p->t.end - p->t.p) / 2.0 / (p->nch ? p->nch : 1);
  if (frames < 1 || frames != floor(frames) || frames > KX_IMPORT_MAX_FRAMES || frames > room + 1) {
    kx_fail(err, KX_E_BAD_REQUEST, "line %d: Frames: %.0f, but the file holds at most %.0f",
            p->line, frames, floor(room + 1));
    goto done;
  }
  if (!(ft > 0.0)) {
    kx_fail(err, KX_E_BAD_REQUEST, "line %d: Frame Time %g must be positive", p->line, ft);
    goto done;
  }
  const int T = (int)frames, J = s->num_joints;
  const uint64_t need = (uint64_t)T * (uint64_t)J * KX_IMPORT_BYTES_PER_JOINT_FRAME;
  char what[64]; /* few values, many frames: what the frames take, not the text */
  snprintf(what, sizeof what, "line %d: Frames: %d of %d joints", p->line, T, J);
  if (kx_import_reserve(o, out, need, what, err) != 0)
    goto done;
  local = malloc(sizeof(float) * 9 * (size_t)T * J);
  root = malloc(sizeof(float) * 3 * (size_t)T);
  vals = malloc(sizeof(double) * 3 * (size_t)(p->nch ? p->nch : 1)); /* values, cos, sin */
  int keep = zyx_channels(p, by_kimodo, J, at);
  for (int k = 0; k < J; k++) kx_mat3_from_f32(s->t_pose_global_offsets[k], p->S[k]);
  if (keep) {
    ang = malloc(sizeof(float) * 3 * (size_t)T * J);
    res = malloc(sizeof(float) * 3 * (size_t)T * J);
    rootcm = malloc(sizeof(float) * 6 * (size_t)T);
  }
  if (!local || !root || !vals || (keep && (!ang || !res || !rootcm))) {
    kx_fail(err, KX_E_INTERNAL, "out of memory for %d frames", T);
    goto done;
  }
  for (int t = 0; t < T; t++) {
    for (int c = 0; c < p->nch; c++) {
      int r = kx_text_next_number(&p->t, p->tok, &vals[c], &p->line, err);
      if (r < 0)
        goto done;
      if (r == 0) {
        kx_fail(err, KX_E_BAD_REQUEST, "line %d: frame %d of %d: file ends after %d of %d values",
                p->t.line, t, T, c, p->nch);
        goto done;
      }
      if (r == 2) {
        kx_fail(err, KX_E_BAD_REQUEST, "line %d: frame %d: '%.40s' is not a number", p->line, t,
                p->tok);
        goto done;
      }
    }
    if (keep) {
      float *a = ang + (size_t)t * J * 3, *r = res + (size_t)t * J * 3;
      int finite = 1; /* no branch a value */
      for (int i = 0; i < J * 3; i++) {
        const double v = vals[at[i]];
        const float f = (float)v;
        a[i] = f, r[i] = (float)(v - (double)f);
        finite &= fabsf(f) <= FLT_MAX;
      }
      keep = finite; /* beyond float32: the rotations are still read, the angles not kept */
    }
    /* the values' (as degrees, positions' too) sines and cosines after them */
    kx_sincosv_deg(vals, vals + 2 * p->nch, vals + p->nch, (size_t)p->nch);
    frame_locals(p, s, rest, by_kimodo, vals, T, t, local, root, keep ? rootcm : NULL);
  }
  int more = kx_text_token(&p->t, p->tok, &p->line, err);
  if (more != 0) {
    if (more > 0)
      kx_fail(err, KX_E_BAD_REQUEST, "line %d: values after the %d frames the header gives",
              p->line, T);
    goto done;
  }
  const double fps = o->source_fps > 0 ? o->source_fps : 1.0 / ft;
  const uint64_t shape[3] = {(uint64_t)T, (uint64_t)J, 3}, shape_p[2] = {(uint64_t)T, 3};
  const kx_array_view kept[4] = {
      {"bvh_rotations", KX_DT_F4, 3, shape, ang},
      {"bvh_rotations_residual", KX_DT_F4, 3, shape, res},
      {"bvh_root_cm", KX_DT_F4, 2, shape_p, rootcm},
      {"bvh_root_cm_residual", KX_DT_F4, 2, shape_p, rootcm ? rootcm + (size_t)T * 3 : NULL},
  };
  /* every rotation is a product of axis rotations (and the rest's float32 rotations), a
   * rotation within float rounding for any finite angle; a value that is not finite is still
   * found and named by the build */
  rc = kx_import_one_made_with(KX_SKEL_SOMA77, T, fps, local, root, keep ? 4 : 0, kept, out, err);
done:
  free(ang);
  free(res);
  free(rootcm);
  free(local);
  free(root);
  free(vals);
  free(p);
  return rc;
}
