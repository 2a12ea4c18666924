/* BVH export for SOMA motions on somaskel77, laid out as Kimodo's exporter writes it:
 * a `Root` wrapper at the origin, `Hips` with six channels carrying the root motion, the
 * other joints with Z-Y-X rotation channels, everything in centimetres.
 * Rest pose (bvh_rest): "bones_seed" (Kimodo's default) takes the OFFSETs from the BVH rest
 * layout and re-expresses rotations in the standard T-pose that layout is drawn in;
 * "standard_tpose" (Kimodo's --bvh_standard_tpose) takes them from the neutral joints and
 * writes the local rotations as they are (S = identity below).
 * Angles (bvh_euler): "wrapped" (the default) is Kimodo's own text: each frame's atan2
 * angles computed in float32 as Kimodo does (bvh_kimodo.c: from the global rotations for the
 * daemon, as generate.py; from the stored locals for convert, as kimodo_convert) and every
 * number printed as Python's repr(round(v, 6)). "unwrapped" (the files before it) unwraps
 * each channel over the frames (numpy.unwrap) from double-precision angles; "continuous"
 * picks, frame to frame, among the Z-Y-X triples of the same rotation ((z, y, x) and
 * (z+180, 180-y, x+180), each channel shifted by turns) the one nearest the frame before, so
 * the curves do not flip where y passes ±90. Those two print "%.6f".
 * Numbers go through numfmt into a buffer written in blocks of ~64 KB.
 *
 * Kimodo's text keeps a joint's text from the frame before only where its float32 rest-frame
 * local is bit for bit the same (the relaxed-hand joints' are not: Kimodo's own files show
 * their float32 noise), so it formats all 77 joints a frame, about 2.5 times the numbers.
 *
 * Speed: the README's rule G' = G·S, local' = G'[parent]ᵀ G'[j] is computed as
 * S[parent]ᵀ · L[j] · S[j] from the motion's local rotations (the same product, with no
 * float32 rounding of G in between). A joint whose local rotation is bit for bit the one
 * of the frame before has the same angles, so its text is copied from the last frame: for
 * a SOMA 30-joint motion that is the 47 relaxed-hand joints of somaskel77. The angles of a
 * frame's other joints are computed together, their atan2 calls in one vector batch
 * (kx_mat3_to_euler_zyx_deg_n).
 *
 * Kept angles: a motion read from a BVH carries the file's angles (bvh_rotations [T,J,3],
 * float32, plus bvh_rotations_residual, what float32 dropped; bvh_read.c). Where a
 * joint-frame's kept angles rebuild the rotation this exporter would decompose (within
 * KEPT_TOL), they are written instead: near gimbal lock a float32 rotation fixes only z ± x,
 * and elsewhere float32 is coarser than the six decimals, so only the file's own angles give
 * its text back. An edited rotation no longer agrees and is decomposed as usual; arrays of
 * another shape or dtype are ignored here. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "export/bvh.h"
#include "export/bvh_kimodo.h"
#include "export/bvh_out.h"
#include "export/formats.h"
#include "export/numfmt.h"
#include "motion/rotation.h"
#include "motion/simd.h"

/* Largest angle (rad) between a kept triple's rotation and the motion's. After BVH -> NPZ
 * they differ by float32 rounding, mostly that of the T-pose offsets S (|SᵀS − I| up to
 * 7e-7, so S[parent]ᵀ·S[parent]·L'·S[j]ᵀ·S[j] is L' within 1.5e-6 rad on the examples);
 * 1e-5 rad (6e-4°) leaves margin and is far below anything visible. */
#define KEPT_TOL 1e-5

/* numpy.unwrap over frames, as Kimodo applies to its Euler channels so curves stay
 * continuous across the ±180° wrap: corrections accumulate from raw differences. */
static double unwrap_deg(double raw, double *prev_raw, double *correction, int first) {
  if (!first) {
    double dd = raw - *prev_raw;
    if (fabs(dd) >= 180.0) {
      double ddmod = (dd + 180.0) - 360.0 * floor((dd + 180.0) / 360.0) - 180.0;
      if (ddmod == -180.0 && dd > 0)
        ddmod = 180.0;
      *correction += ddmod - dd;
    }
  }
  *prev_raw = raw;
  return raw + *correction;
}

/* An angle is atan2's [-180, 180] plus unwrap corrections, multiples of 360 of at most one
 * per frame, so |angle| < 180 + 360·2^31 < 10^12: at most "-dddddddddddd.dddddd" and a
 * separator. */
#define BVH_ANGLE_TEXT_MAX 21
#define BVH_JOINT_TEXT_MAX (3 * BVH_ANGLE_TEXT_MAX)

typedef struct bvh_joint_state {
  float lp[9];      /* kimodo: the last frame's local rotation in the rest frame */
  double s[9];      /* S[j], the T-pose offset, in double */
  const double *sp; /* S[parent]; NULL for the root */
  double prev[3];   /* wrapped: last raw Euler angles; continuous: last written */
  double corr[3];   /* accumulated unwrap corrections */
  int continuous;   /* bvh_euler "continuous" */
  int text_len;     /* the last frame's text of this joint, 0 when not kept */
  char text[BVH_JOINT_TEXT_MAX];
} bvh_joint_state;

/* The Root wrapper's six all-zero channels, written first on every motion line; Kimodo's
 * identity has Y = atan2(-0, 1) = -0. */
static const char bvh_root_zeros[] = "0.000000 0.000000 0.000000 0.000000 0.000000 0.000000 ";
static const char bvh_root_zeros_kimodo[] = "0.0 0.0 0.0 0.0 -0.0 0.0 ";

/* Text bound of one motion line: the Root wrapper, Hips' position (any finite float),
 * three angles per joint, and the bytes kx_fmt_fixed (2) or kx_fmt_round6 (6) may write
 * past its last number. */
static size_t frame_text_max(int J) {
  return sizeof bvh_root_zeros + 3 * (KX_FMT_MAX + 1) + (size_t)J * BVH_JOINT_TEXT_MAX + 6;
}

/* out = a·b with a float32 (the motion's local rotation), b double. Written out: -O2
 * neither unrolls nor vectorises 3-step loops. */
static inline void mul_f32_d(const float *a, const double *b, double *out) {
#define KX_ROW(i)                                                     \
  do {                                                                \
    const double a0 = a[i * 3], a1 = a[i * 3 + 1], a2 = a[i * 3 + 2]; \
    out[i * 3 + 0] = a0 * b[0] + a1 * b[3] + a2 * b[6];               \
    out[i * 3 + 1] = a0 * b[1] + a1 * b[4] + a2 * b[7];               \
    out[i * 3 + 2] = a0 * b[2] + a1 * b[5] + a2 * b[8];               \
  } while (0)
  KX_ROW(0);
  KX_ROW(1);
  KX_ROW(2);
#undef KX_ROW
}

/* out = aᵀ·b */
static inline void mul_tn(const double *a, const double *b, double *out) {
#define KX_ROW(i)                                         \
  do {                                                    \
    const double a0 = a[i], a1 = a[3 + i], a2 = a[6 + i]; \
    out[i * 3 + 0] = a0 * b[0] + a1 * b[3] + a2 * b[6];   \
    out[i * 3 + 1] = a0 * b[1] + a1 * b[4] + a2 * b[7];   \
    out[i * 3 + 2] = a0 * b[2] + a1 * b[5] + a2 * b[8];   \
  } while (0)
  KX_ROW(0);
  KX_ROW(1);
  KX_ROW(2);
#undef KX_ROW
}

/* A joint's local rotation in the BVH's rest frame: S[parent]ᵀ · L[j] · S[j]. */
static void joint_local(const bvh_joint_state *js, const float *L, double *local) {
  double ls[9];
  mul_f32_d(L, js->s, ls);
  if (js->sp)
    mul_tn(js->sp, ls, local);
  else
    memcpy(local, ls, sizeof ls);
}

/* Three angles, each followed by a space; returns the text length, or -1 when a value is
 * not finite (only reachable by bypassing validation). */
static int angles_text(const double *v, int kimodo, char *out) {
  char *p = out;
  double guard = 0.0;
  for (int c = 0; c < 3; c++) {
    guard += v[c] - v[c];
    p += kimodo ? kx_fmt_round6(v[c], p) : kx_fmt_fixed(v[c], BVH_DECIMALS, p);
    *p++ = ' ';
  }
  return guard == 0.0 ? (int)(p - out) : -1;
}

/* angles_text of float32 angles (Kimodo's), through the float32 formatter. */
static int angles_text_f(const float *v, char *out) {
  const float guard = (v[0] - v[0]) + (v[1] - v[1]) + (v[2] - v[2]);
  const size_t len = kx_fmt_round6f_3(v, out);
  return guard == 0.0f ? (int)len : -1;
}

/* One joint's three angles from zyx (degrees from the matrix), unwrapped or continuous. */
static int joint_text(bvh_joint_state *js, const double *zyx, int first, char *out) {
  double v[3];
  if (js->continuous) {
    if (first)
      memcpy(js->prev, zyx, 3 * sizeof *zyx);
    kx_euler_zyx_deg_nearest(zyx, js->prev, v);
  } else {
    for (int c = 0; c < 3; c++) v[c] = unwrap_deg(zyx[c], js->prev + c, js->corr + c, first);
  }
  return angles_text(v, 0, out);
}

/* The kept angles of a joint-frame (float32 plus its residual; 0 stays -0 when no residual). */
static void kept_angles(const float *hi, const float *lo, double *v) {
  for (int c = 0; c < 3; c++) v[c] = lo && lo[c] != 0.0f ? (double)hi[c] + lo[c] : (double)hi[c];
}

/* Whether angles v rebuild rotation local (raw: its own angles). Channel by channel within
 * whole turns of raw is enough, as the angle between two Z-Y-X rotations is at most the sum
 * of the channels' differences; that settles most joint-frames without sin/cos. Else
 * (gimbal lock, the other triple) the matrices: ‖A − B‖²_F = 8 sin²(θ/2) ≈ 2θ². */
static int kept_agrees(const double *v, const double *raw, const double *local) {
  double sum = 0.0;
  for (int c = 0; c < 3; c++)
    if (!(fabs(v[c]) < 1e9)) /* beyond any file's angles; keeps the text within its bound */
      return 0;
  for (int c = 0; c < 3; c++) {
    const double d = v[c] - raw[c];
    sum += fabs(d - 360.0 * nearbyint(d / 360.0));
  }
  if (sum * (M_PI / 180.0) <= KEPT_TOL)
    return 1;
  double r[9], ssd = 0.0;
  kx_euler_zyx_deg_to_mat3(v, r);
  for (int i = 0; i < 9; i++) ssd += (r[i] - local[i]) * (r[i] - local[i]);
  return ssd <= 2.0 * KEPT_TOL * KEPT_TOL;
}

/* Writes kept angles v (raw: the matrix's own angles) and moves the channel state to them,
 * so the frames computed after continue from v: wrapped takes v's whole turns over raw as
 * its correction, continuous v itself as the previous triple. */
static int kept_text(bvh_joint_state *js, const double *v, const double *raw, char *out) {
  for (int c = 0; c < 3; c++) {
    if (js->continuous) {
      js->prev[c] = v[c];
    } else {
      js->corr[c] = 360.0 * nearbyint((v[c] - raw[c]) / 360.0);
      js->prev[c] = v[c] - js->corr[c];
    }
  }
  return angles_text(v, 0, out);
}

/* The file's angles a motion read from a BVH keeps, [T,J,3] float32 each; hi NULL when
 * absent or of another shape or dtype, lo NULL when only hi is usable. */
typedef struct bvh_kept {
  const float *hi, *lo;
  const float *root_hi, *root_lo; /* bvh_root_cm (+ residual) [T,3], or NULL */
} bvh_kept;

/* The pass-through array `name` of shape [T,J,3] (per_joint) or [T,3], float32; else NULL. */
static const float *kept_array(const kx_motion *m, const char *name, int per_joint) {
  for (int i = 0; i < m->n_extras; i++) {
    const kx_extra_array *e = &m->extras[i];
    if (strcmp(e->name, name) == 0 && e->dtype == KX_DT_F4 && e->ndim == 2 + per_joint &&
        e->shape[0] == (uint64_t)m->T && e->shape[1] == (per_joint ? (uint64_t)m->J : 3) &&
        (!per_joint || e->shape[2] == 3))
      return e->data;
  }
  return NULL;
}

/* write_frame_all's numbers a line, rounded up to whole vectors */
#define BVH_LINE_STRIDE ((3 + KX_MOTION_MAX_JOINTS * 3 + 15) / 16 * 16)

/* One frame's work space: the local rotations of the joints that changed and their angles,
 * computed together (kx_mat3_to_euler_zyx_deg_n batches the atan2 calls). */
typedef struct bvh_frame_work {
  double local[KX_MOTION_MAX_JOINTS * 9];
  double zyx[KX_MOTION_MAX_JOINTS * 3];
  int slot[KX_MOTION_MAX_JOINTS]; /* per position in order[]: its row above, -1 unchanged */
  /* kimodo: the rest-frame locals of a block of frames (kx_bvh_kimodo_locals_block), the
   * changed ones' rows and their angles */
  float lp[KX_BVH_KIMODO_LANES * KX_MOTION_MAX_JOINTS * 9];
  /* their angles, when the block computed them (AVX); then, for write_frame_all, the
   * root centimetres as three more rows, and the block's lines of numbers */
  float zyxb[KX_BVH_KIMODO_LANES * (KX_MOTION_MAX_JOINTS * 3 + 3)];
  float lines[KX_BVH_KIMODO_LANES * BVH_LINE_STRIDE];
  int line_rows[3 + KX_MOTION_MAX_JOINTS * 3]; /* the rows of a line's numbers, in order */
  float batch[KX_MOTION_MAX_JOINTS * 9];
  float zyxf[KX_MOTION_MAX_JOINTS * 3];
  float chain[2 * KX_MOTION_MAX_JOINTS * 9]; /* kx_bvh_kimodo_locals' work space */
} bvh_frame_work;

/* One motion line. Room for the whole line is made once; the values were validated finite
 * when the motion was built, so the only check is one sum per joint (v - v is 0 unless v
 * is NaN or infinite), and a failing line is taken back out of the buffer unwritten. */
static int write_frame(bvh_out *o, const kx_motion *m, int t, const int *order, bvh_joint_state *js,
                       const bvh_kept *kept, bvh_frame_work *w, kx_error *err) {
  const int J = m->J;
  const size_t row = (size_t)J * 9, krow = (size_t)J * 3;
  const float *L = m->local_rot_mats + (size_t)t * row;
  const float *khi = kept->hi ? kept->hi + (size_t)t * krow : NULL;
  const float *klo = kept->lo ? kept->lo + (size_t)t * krow : NULL;
  /* a joint whose local rotation (and kept angles) are bit for bit the last frame's keeps
   * its text */
  int n = 0;
  for (int k = 0; k < J; k++) {
    const int j = order[k];
    const float *Lj = L + (size_t)j * 9;
    if (t > 0 && js[j].text_len > 0 && memcmp(Lj, Lj - row, 9 * sizeof(float)) == 0 &&
        (!khi || memcmp(khi + 3 * j, khi + 3 * j - krow, 3 * sizeof(float)) == 0) &&
        (!klo || memcmp(klo + 3 * j, klo + 3 * j - krow, 3 * sizeof(float)) == 0)) {
      w->slot[k] = -1;
      continue;
    }
    joint_local(&js[j], Lj, w->local + 9 * n);
    w->slot[k] = n++;
  }
  kx_mat3_to_euler_zyx_deg_n(w->local, n, w->zyx);

  if (out_room(o, frame_text_max(J), err) < 0)
    return -1;
  const size_t start = o->len;
  out_mem(o, bvh_root_zeros, sizeof bvh_root_zeros - 1);
  for (int k = 0; k < J; k++) {
    bvh_joint_state *st = &js[order[k]];
    if (st->sp == NULL) { /* Hips: the root position first */
      double guard = 0.0;
      for (int c = 0; c < 3; c++) {
        double v = (double)m->root_positions[(size_t)t * 3 + c] * BVH_CM;
        guard += v - v;
        out_num(o, v);
        o->buf[o->len++] = ' ';
      }
      if (guard != 0.0)
        goto bad;
    }
    if (w->slot[k] < 0) {
      memcpy(o->buf + o->len, st->text, (size_t)st->text_len); /* same rotation, same text */
      o->len += (size_t)st->text_len;
      continue;
    }
    const double *local = w->local + 9 * w->slot[k], *zyx = w->zyx + 3 * w->slot[k];
    const int j = order[k];
    double v[3];
    int len;
    if (khi && (kept_angles(khi + 3 * j, klo ? klo + 3 * j : NULL, v), kept_agrees(v, zyx, local)))
      len = kept_text(st, v, zyx, o->buf + o->len);
    else
      len = joint_text(st, zyx, t == 0, o->buf + o->len);
    if (len < 0)
      goto bad;
    memcpy(st->text, o->buf + o->len, (size_t)len);
    st->text_len = len;
    o->len += (size_t)len;
  }
  o->buf[o->len - 1] = '\n'; /* the last separator ends the line */
  return 0;
bad:
  o->len = start;
  return kx_fail(err, KX_E_INTERNAL, "bvh: non-finite value at frame %d", t);
}

/* Whether joint j's kept angles at frame t give its text (kept_agrees on the double-precision
 * rotation, as the other modes check); v gets them. */
static int kept_use(const kx_motion *m, int t, int j, const bvh_joint_state *st,
                    const bvh_kept *kept, double *v) {
  const size_t k3 = ((size_t)t * m->J + j) * 3;
  double local[9], zyx[3];
  kept_angles(kept->hi + k3, kept->lo ? kept->lo + k3 : NULL, v);
  joint_local(st, m->local_rot_mats + ((size_t)t * m->J + j) * 9, local);
  kx_mat3_to_euler_zyx_deg(local, zyx);
  return kept_agrees(v, zyx, local);
}

/* One motion line of Kimodo's text (bvh_euler "wrapped"): the chain of bvh_kimodo.c, a
 * joint whose float32 rest-frame local is bit for bit the last frame's keeping its text. */
static int write_frame_kimodo(bvh_out *o, const kx_motion *m, int t, const int *order,
                              bvh_joint_state *js, const float *lp, const float *zyx,
                              const bvh_kept *kept, bvh_frame_work *w, kx_error *err) {
  const int J = m->J;
  const size_t krow = (size_t)J * 3;
  const float *khi = kept->hi ? kept->hi + (size_t)t * krow : NULL;
  const float *klo = kept->lo ? kept->lo + (size_t)t * krow : NULL;
  int n = 0;
  for (int k = 0; k < J; k++) {
    const int j = order[k];
    const float *lj = lp + 9 * j;
    if (t > 0 && js[j].text_len > 0 && memcmp(lj, js[j].lp, sizeof js[j].lp) == 0 &&
        (!khi || memcmp(khi + 3 * j, khi + 3 * j - krow, 3 * sizeof(float)) == 0) &&
        (!klo || memcmp(klo + 3 * j, klo + 3 * j - krow, 3 * sizeof(float)) == 0)) {
      w->slot[k] = -1;
      continue;
    }
    memcpy(js[j].lp, lj, sizeof js[j].lp);
    if (!zyx)
      memcpy(w->batch + 9 * n, lj, sizeof js[j].lp);
    w->slot[k] = n++;
  }
  if (!zyx) /* the block did not compute the angles: the changed joints' in one batch */
    kx_bvh_kimodo_euler(w->batch, n, w->zyxf);

  if (out_room(o, frame_text_max(J), err) < 0)
    return -1;
  const size_t start = o->len;
  out_mem(o, bvh_root_zeros_kimodo, sizeof bvh_root_zeros_kimodo - 1);
  for (int k = 0; k < J; k++) {
    bvh_joint_state *st = &js[order[k]];
    if (st->sp == NULL) { /* Hips: the root position, float32 centimetres (numpy's ·100) */
      double guard = 0.0;
      for (int c = 0; c < 3; c++) {
        const size_t i = (size_t)t * 3 + c;
        const float r = m->root_positions[i];
        const float cm = r * 100.0f;
        int in_f32 = isfinite(cm) != 0;
        double v = in_f32 ? (double)cm : (double)r * BVH_CM; /* no float32 overflow */
        /* a file's own centimetres where they still give this root (bvh_read.c's rule):
         * float32 metres do not always give Kimodo's float32 centimetres back */
        const double kv = kept->root_hi
                              ? (double)kept->root_hi[i] + (kept->root_lo ? kept->root_lo[i] : 0.0f)
                              : 0.0;
        if (kept->root_hi && fabs(kv) < 1e9 && (float)(kv / 100.0) == r)
          v = kv, in_f32 = 0;
        guard += v - v;
        if (in_f32)
          o->len += kx_fmt_round6f(cm, o->buf + o->len); /* the same text, in integers */
        else
          out_num(o, v);
        o->buf[o->len++] = ' ';
      }
      if (guard != 0.0)
        goto bad;
    }
    if (w->slot[k] < 0) {
      memcpy(o->buf + o->len, st->text, (size_t)st->text_len); /* same rotation, same text */
      o->len += (size_t)st->text_len;
      continue;
    }
    const float *zf = zyx ? zyx + 3 * order[k] : w->zyxf + 3 * w->slot[k];
    double kv[3];
    const int len = khi && kept_use(m, t, order[k], st, kept, kv)
                        ? angles_text(kv, 1, o->buf + o->len)
                        : angles_text_f(zf, o->buf + o->len);
    if (len < 0)
      goto bad;
    memcpy(st->text, o->buf + o->len, (size_t)len);
    st->text_len = len;
    o->len += (size_t)len;
  }
  o->buf[o->len++] = '\n'; /* bvhio ends the line after its last separator */
  return 0;
bad:
  o->len = start;
  return kx_fail(err, KX_E_INTERNAL, "bvh: non-finite value at frame %d", t);
}

/* write_frame_kimodo's line from its numbers v [n] (the block's line: nothing kept from a
 * file; an unchanged joint's kept text is the text it gets anyway) in one kx_fmt_round6f_n
 * call. 1, writing nothing: a value not finite, for write_frame_kimodo (its error, or root
 * centimetres beyond float32). */
static int write_frame_all(bvh_out *o, int J, const float *v, size_t n, kx_error *err) {
  if (out_room(o, frame_text_max(J) + KX_FMT_N_SLACK, err) < 0)
    return -1;
  const size_t start = o->len;
  out_mem(o, bvh_root_zeros_kimodo, sizeof bvh_root_zeros_kimodo - 1);
  const size_t len = kx_fmt_round6f_n(v, n, o->buf + o->len);
  if (len == 0) { /* a value not finite: taken back */
    o->len = start;
    return 1;
  }
  o->len += len;
  o->buf[o->len++] = '\n'; /* bvhio ends the line after its last separator */
  return 0;
}

/* One export's state: checked motion, joint order, channel state, the chain's inputs. */
typedef struct bvh_run {
  const kx_motion *m;
  bvh_out o;
  int tpose, *order;
  bvh_joint_state *js;
  bvh_frame_work *w;
  void *lanes;
  bvh_kept kept;
  kx_bvh_kimodo chain;
  /* write_frame_all may write the lines: kimodo, nothing kept, AVX-512 (its numbers, and
   * a block of angles without the locals) */
  int all;
} bvh_run;

static void run_free(bvh_run *r) {
  free(r->o.own);
  free(r->order);
  free(r->js);
  free(r->w);
  free(r->lanes);
}

/* Checks m, allocates and writes the header into r->o (sink NULL: into a buffer of cap bytes
 * that grows when it must, else into the sink's room; header 0: only the joints' order). */
static int run_begin(bvh_run *r, const kx_motion *m, const kx_option_set *opts, kx_sink *sink,
                     size_t cap, int header, kx_error *err) {
  const kx_skeleton *s = m->skel;
  const int euler = kx_options_choice(opts, "bvh_euler"); /* wrapped, continuous, unwrapped */
  *r = (bvh_run){.m = m, .tpose = kx_options_choice(opts, "bvh_rest") == 1};
  if (!s || s->id != KX_SKEL_SOMA77 || !s->bvh_neutral_joints || !s->t_pose_global_offsets)
    return kx_fail(err, KX_E_UNSUPPORTED_FORMAT, "formats: bvh is for SOMA skeletons only, not %s",
                   s ? s->name : "(none)");
  if (m->J != s->num_joints || m->T < 1 || !m->local_rot_mats || !m->root_positions)
    return kx_fail(err, KX_E_INTERNAL, "bvh: motion is not a normalised %s motion", s->name);
  if (m->J > KX_MOTION_MAX_JOINTS || frame_text_max(m->J) + KX_FMT_N_SLACK > BVH_OUT_ROOM)
    return kx_fail(err, KX_E_INTERNAL, "bvh: %d joints do not fit the line buffer", m->J);
  if (!(m->fps > 0.0) || !isfinite(1.0 / m->fps))
    return kx_fail(err, KX_E_INTERNAL, "bvh: fps %g gives no frame time", m->fps);

  const int J = m->J;
  const int no_out = out_init(&r->o, sink, cap, !euler) < 0;
  r->order = malloc(sizeof(int) * (size_t)J);
  r->js = calloc((size_t)J, sizeof *r->js);
  r->w = malloc(sizeof *r->w);
  r->lanes = r->o.kimodo ? aligned_alloc(64, kx_bvh_kimodo_block_work(J)) : NULL;
  if (no_out || !r->order || !r->js || !r->w || (r->o.kimodo && !r->lanes))
    return kx_fail(err, KX_E_INTERNAL, "bvh: out of memory");
  static const double identity[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  for (int j = 0; j < J; j++) {
    if (r->tpose)
      memcpy(r->js[j].s, identity, sizeof identity);
    else
      kx_mat3_from_f32(s->t_pose_global_offsets[j], r->js[j].s);
    r->js[j].continuous = euler == 1;
  }
  for (int j = 0; j < J; j++) r->js[j].sp = s->parents[j] < 0 ? NULL : r->js[s->parents[j]].s;
  r->kept =
      (bvh_kept){kept_array(m, "bvh_rotations", 1), NULL, kept_array(m, "bvh_root_cm", 0), NULL};
  if (r->kept.hi)
    r->kept.lo = kept_array(m, "bvh_rotations_residual", 1);
  if (r->kept.root_hi)
    r->kept.root_lo = kept_array(m, "bvh_root_cm_residual", 0);
  r->all = r->o.kimodo && !r->kept.hi && !r->kept.root_hi && kx_simd_avx512();
  /* Kimodo's locals: its float32 ones where ours were derived in double */
  r->chain = (kx_bvh_kimodo){.J = J,
                             .parents = s->parents,
                             .S = r->tpose ? NULL : s->t_pose_global_offsets,
                             .from_globals = m->bvh_from_globals,
                             .local = m->kimodo_local ? m->kimodo_local : m->local_rot_mats,
                             .global = m->kimodo_local ? NULL : m->global_rot_mats};
  if (!header) /* a later part: the joints' order only */
    return kx_bvh_joint_order(s, r->order, err);
  if (sink && out_room(&r->o, 1, err) < 0) /* the sink's first room, for the header */
    return -1;
  return kx_bvh_write_header(&r->o, m, r->tpose ? s->neutral_joints : s->bvh_neutral_joints,
                             r->order, err);
}

/* The motion lines of frames [t0, t1). Kimodo's text reads nothing of the frames before t0
 * (a joint's kept text only saves work), so any t0 gives the lines of the whole file. */
static int run_frames(bvh_run *r, int t0, int t1, kx_error *err) {
  const kx_motion *m = r->m;
  const int J = m->J;
  int block_angles = 0, n_line = 0, *rows = r->w->line_rows;
  for (int k = 0; k < J && r->all; k++) { /* a line: Hips' root position, then its angles */
    const int j = r->order[k];
    for (int c = 0; c < 3 && r->js[j].sp == NULL; c++) rows[n_line++] = 3 * J + c;
    for (int c = 0; c < 3; c++) rows[n_line++] = 3 * j + c;
  }
  for (int t = t0; t < t1; t++) {
    const int b = (t - t0) % KX_BVH_KIMODO_LANES; /* kimodo: the chain a block at once */
    const int n = t1 - t < KX_BVH_KIMODO_LANES ? t1 - t : KX_BVH_KIMODO_LANES;
    if (r->o.kimodo && b == 0) /* write_frame_all needs only the angles */
      block_angles = kx_bvh_kimodo_locals_block(&r->chain, t, n, r->lanes, r->all ? NULL : r->w->lp,
                                                r->w->zyxb);
    if (r->all && b == 0) { /* the root rows (float32 centimetres, numpy's ·100), the lines */
      float *root = r->w->zyxb + (size_t)3 * J * KX_BVH_KIMODO_LANES;
      for (int l = 0; l < KX_BVH_KIMODO_LANES; l++)
        for (int c = 0; c < 3; c++)
          root[c * KX_BVH_KIMODO_LANES + l] =
              m->root_positions[(size_t)(t + (l < n ? l : n - 1)) * 3 + c] * 100.0f;
      kx_bvh_kimodo_lines(r->w->zyxb, rows, n_line, r->w->lines, BVH_LINE_STRIDE);
    }
    /* the block's angles of frame t: angle c of joint j at zyx[(3j + c)·stride] */
    const size_t stride = block_angles == 2 ? KX_BVH_KIMODO_LANES : 1;
    const float *zyx = !block_angles       ? NULL
                       : block_angles == 2 ? r->w->zyxb + b
                                           : r->w->zyxb + (size_t)b * J * 3;
    if (zyx && r->all) {
      const int rc =
          write_frame_all(&r->o, J, r->w->lines + (size_t)b * BVH_LINE_STRIDE, (size_t)n_line, err);
      if (rc < 0)
        return -1;
      if (rc == 0)
        continue;
      /* write_frame_kimodo's line: this frame's locals (the block's bits) */
      kx_bvh_kimodo_locals(&r->chain, t, r->w->chain, r->w->lp + (size_t)b * J * 9);
    }
    if (stride > 1) { /* write_frame_kimodo reads [J][3] */
      for (int i = 0; i < 3 * J; i++) r->w->zyxf[i] = zyx[(size_t)i * stride];
      zyx = r->w->zyxf;
    }
    if ((r->o.kimodo ? write_frame_kimodo(&r->o, m, t, r->order, r->js,
                                          r->w->lp + (size_t)b * J * 9, zyx, &r->kept, r->w, err)
                     : write_frame(&r->o, m, t, r->order, r->js, &r->kept, r->w, err)) < 0)
      return -1;
  }
  return 0;
}

int kx_export_bvh(const kx_motion *m, const kx_option_set *opts, kx_sink *sink, kx_error *err) {
  bvh_run r;
  int rc = -1;
  if (run_begin(&r, m, opts, sink, 0, 1, err) == 0 && run_frames(&r, 0, m->T, err) == 0)
    rc = out_flush(&r.o, err);
  run_free(&r);
  return rc;
}

int kx_bvh_parts_ok(const kx_option_set *opts) { return kx_options_choice(opts, "bvh_euler") == 0; }

int kx_bvh_part(const kx_motion *m, const kx_option_set *opts, int part, int n_parts, char **text,
                size_t *len, kx_error *err) {
  *text = NULL, *len = 0;
  if (!kx_bvh_parts_ok(opts) || n_parts < 1 || part < 0 || part >= n_parts || n_parts > m->T)
    return kx_fail(err, KX_E_INTERNAL, "bvh: part %d of %d of %d frames in bvh_euler %d", part,
                   n_parts, m->T, kx_options_choice(opts, "bvh_euler"));
  const int t0 = (int)((int64_t)m->T * part / n_parts);
  const int t1 = (int)((int64_t)m->T * (part + 1) / n_parts);
  bvh_run r;
  /* room for the header and every line: the buffer is not moved while the lines go in */
  int rc = run_begin(&r, m, opts, NULL,
                     ((size_t)64 << 10) + (size_t)(t1 - t0) * KX_BVH_PART_BYTES_PER_FRAME,
                     part == 0, err); /* the header is part 0's */
  if (rc == 0 && frame_text_max(m->J) > KX_BVH_PART_BYTES_PER_FRAME)
    rc =
        kx_fail(err, KX_E_INTERNAL, "bvh: a motion line of %d joints is over a part's bound", m->J);
  if (rc == 0)
    rc = run_frames(&r, t0, t1, err);
  if (rc == 0) {
    *text = r.o.own, *len = r.o.len;
    r.o.own = NULL;
  }
  run_free(&r);
  return rc;
}
