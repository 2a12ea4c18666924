/* One sample's arrays → a validated kx_motion on the export skeleton.
 *
 * Rules (Kimodo's, see the kimodo README "Conventions" and PROTOCOL.md):
 *   root_positions: given, else posed_joints[:, 0], else neutral_joints[0].
 *   SOMA 30 → 77: relaxed-hands local rotations, the 30 local rotations copied into their
 *   slots, global and posed recomputed on the 77 hierarchy.
 * Values are validated before anything is derived: all floats finite (and, given as <f8,
 * rounding to a finite float32), rotations within KX_ROTATION_TOLERANCE, booleans 0/1.
 * Large but finite positions are accepted: the protocol names no bound, and a client with
 * a kilometre-scale scene should not be refused by a guess of ours.
 * Arrays may be unaligned, so every value is read with memcpy. */
#include "motion/motion.h"

#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "motion/m3.h"
#include "motion/rotation.h"
#include "motion/simd.h"
#include "motion/soma30.h"

#if defined(__x86_64__) || defined(__i386__)
size_t kx_rotations_first_bad_avx(const void *m, size_t n);
#endif

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "build.c reads little-endian arrays with memcpy; add byte swapping for this host"
#endif

/* One array of the sample being normalised. */
typedef struct src {
  const kx_array_view *d;
  const kx_known_array *k; /* NULL for pass-through arrays */
  const uint8_t *base;
  size_t count; /* values in the slice */
  int width;    /* of a known array: values per frame (per joint) */
  int ndim;
  const uint64_t *shape;
  float *f32;        /* float32 copy made while validating (NULL: not needed); owned
                            here until taken by the motion */
  const float *vals; /* the values the build reads: f32, or for an aligned <f4 array read
                        only here (KX_NEED_READ), the payload's own bytes */
  int made;          /* rotations an importer made from angles (kx_motion_build_made): not
                        checked */
} src;

/* What the build does with a validated float array: nothing, keep a float32 copy (the
 * motion takes it), or only read it while building. */
enum { KX_NEED_NONE = 0, KX_NEED_COPY = 1, KX_NEED_READ = 2 };

/* One value of the slice, for the few read from an array that was only validated. */
static double value_at(const src *s, size_t i) {
  const uint8_t *p = s->base + i * kx_dtype_size(s->d->dtype);
  switch (s->d->dtype) {
  case KX_DT_F4: {
    float f;
    memcpy(&f, p, sizeof f);
    return f;
  }
  case KX_DT_F8: {
    double v;
    memcpy(&v, p, sizeof v);
    return v;
  }
  default:
    return *p;
  }
}

static int is_float(kx_dtype dt) { return dt == KX_DT_F4 || dt == KX_DT_F8; }

static int slice(const kx_motion_input *in, const kx_array_view *d, const kx_skeleton *skel, src *s,
                 kx_error *err) {
  memset(s, 0, sizeof *s);
  s->d = d;
  if (d->name == NULL || !kx_array_name_ok(d->name)) /* it may name a file member */
    return kx_fail(err, KX_E_BAD_REQUEST, "arrays: name \"%s\" must be " KX_ARRAY_NAME_RULE,
                   kx_quote(d->name ? d->name : "").s);
  s->k = kx_known_array_find(d->name);
  if (d->ndim < 0 || d->ndim > KX_MAX_DIMS || (d->ndim > 0 && !d->shape))
    return kx_fail(err, KX_E_BAD_SHAPE, "%s: %d dimensions, at most %d", d->name, d->ndim,
                   KX_MAX_DIMS);
  size_t item = kx_dtype_size(d->dtype);
  if (item == 0)
    return kx_fail(err, KX_E_BAD_DTYPE, "%s: unsupported dtype", d->name);
  uint64_t bytes;
  if (kx_shape_bytes(d->ndim, d->shape, item, &bytes) < 0)
    return kx_fail(err, KX_E_BAD_SHAPE, "%s: shape too large", d->name);
  const uint64_t count = bytes / item;
  if (count > SIZE_MAX / item)
    return kx_fail(err, KX_E_BAD_SHAPE, "%s: shape too large", d->name);
  if (count > 0 && !d->data)
    return kx_fail(err, KX_E_INTERNAL, "%s: no data", d->name);
  s->count = (size_t)count;
  s->ndim = d->ndim;
  s->shape = d->shape;
  s->base = d->data;

  if (s->k) { /* the indexing below relies on these */
    s->width = s->ndim >= 2 ? kx_known_array_width(s->k, s->shape[s->ndim - 1]) : 0;
    if (s->width == 0 || s->k->per_joint)
      s->width = s->k->width;
    uint64_t want = (uint64_t)in->T * (s->k->per_joint ? (uint64_t)skel->num_joints : 1) * s->width;
    if (s->ndim < 2 || s->shape[0] != (uint64_t)in->T || count != want)
      return kx_fail(err, KX_E_BAD_SHAPE, "%s: shape does not match T=%d and %d joints", d->name,
                     in->T, skel->num_joints);
    if (s->k->kind == KX_ARRAY_FRAME_BOOL ? is_float(d->dtype) : !is_float(d->dtype))
      return kx_fail(err, KX_E_BAD_DTYPE, "%s: dtype %s not allowed", d->name,
                     kx_dtype_name(d->dtype));
  }
  return 0;
}

/* "name[sample s, frame f, joint j (Name)]" and the like, for value i of the slice. */
static void locate(char *buf, size_t cap, const src *s, int sample, const kx_skeleton *in,
                   uint64_t T, size_t i) {
  int n = snprintf(buf, cap, "%s[sample %d", s->d->name, sample);
  if (n < 0 || (size_t)n >= cap)
    return;
  size_t len = (size_t)n;
  if (s->k) {
    size_t per_frame = (s->k->per_joint ? (size_t)in->num_joints : 1) * (size_t)s->width;
    size_t f = i / per_frame, r = i % per_frame;
    if (s->k->per_joint) {
      size_t j = r / (size_t)s->width;
      snprintf(buf + len, cap - len, ", frame %zu, joint %zu (%s)]", f, j, in->joint_names[j]);
    } else {
      snprintf(buf + len, cap - len, ", frame %zu, index %zu]", f, r);
    }
    return;
  }
  /* pass-through: its first axis is a frame when it has T entries, the rest an index */
  size_t idx[KX_MAX_DIMS], rem = i;
  for (int a = s->ndim - 1; a >= 0; a--) {
    size_t dim = (size_t)s->shape[a];
    idx[a] = dim ? rem % dim : 0;
    rem = dim ? rem / dim : 0;
  }
  int a0 = 0;
  if (s->ndim >= 1 && s->shape[0] == T) {
    n = snprintf(buf + len, cap - len, ", frame %zu", idx[0]);
    if (n < 0 || (size_t)n >= cap - len)
      return;
    len += (size_t)n;
    a0 = 1;
  }
  for (int a = a0; a < s->ndim; a++) {
    n = snprintf(buf + len, cap - len, a == a0 ? ", index (%zu" : ", %zu", idx[a]);
    if (n < 0 || (size_t)n >= cap - len)
      return;
    len += (size_t)n;
  }
  snprintf(buf + len, cap - len, a0 < s->ndim ? ")]" : "]");
}

static void *alloc_array(size_t n, size_t item);

/* The error for the 3x3 r that starts at value b of the slice. */
static int not_a_rotation(const src *s, int sample, const kx_skeleton *in, uint64_t T, size_t b,
                          const double *r, kx_error *err) {
  char where[256];
  double eo, ed;
  kx_mat3_rotation_error(r, &eo, &ed); /* the figures for the message */
  locate(where, sizeof where, s, sample, in, T, b);
  return kx_fail(err, KX_E_BAD_VALUES, "%s: not a rotation (|R\u1d40R\u2212I| = %.3g, det = %.6g)",
                 where, eo, kx_mat3_det(r));
}

/* Reads every value of a float array once: finite (and within float32 for <f8), stored as
 * float32 in dst (NULL: check only), and for rotation arrays each 3x3 checked on the
 * doubles just read. Inlined with a constant f8, so each dtype gets its own loop with no
 * per-value dtype switch. */
static inline __attribute__((always_inline)) int check_floats(const src *s, const int f8,
                                                              float *dst, int sample,
                                                              const kx_skeleton *in, uint64_t T,
                                                              kx_error *err) {
  const size_t item = f8 ? sizeof(double) : sizeof(float);
  const int rot = s->k && s->k->kind == KX_ARRAY_ROTATION;
  const size_t block = rot ? 9 : 1; /* slice() checked count = T·J·9 for rotations */
  char where[256];
  for (size_t b = 0; b < s->count; b += block) {
    double r[9];
    for (size_t c = 0; c < block; c++) {
      const uint8_t *p = s->base + (b + c) * item;
      double v;
      if (f8) {
        memcpy(&v, p, sizeof v);
      } else {
        float f;
        memcpy(&f, p, sizeof f);
        v = f;
      }
      if (!isfinite(v)) {
        locate(where, sizeof where, s, sample, in, T, b + c);
        return kx_fail(err, KX_E_BAD_VALUES, "%s: value %g is not finite", where, v);
      }
      if (f8 && fabs(v) >= KX_F32_ROUNDS_TO_INF) {
        locate(where, sizeof where, s, sample, in, T, b + c);
        return kx_fail(err, KX_E_BAD_VALUES, "%s: value %.9g overflows float32", where, v);
      }
      r[c] = v;
      if (dst)
        dst[b + c] = (float)v;
    }
    if (rot && m3_not_rotation(r))
      return not_a_rotation(s, sample, in, T, b, r, err);
  }
  return 0;
}

/* Whether every float32 of the slice is finite, from the exponent bits alone: no branch
 * per value, so the compiler vectorises it. */
static int f4_all_finite(const uint8_t *base, size_t count) {
  uint32_t bad = 0;
  for (size_t i = 0; i < count; i++) {
    uint32_t u;
    memcpy(&u, base + 4 * i, sizeof u);
    bad |= (uint32_t)((u & 0x7f800000u) == 0x7f800000u);
  }
  return bad == 0;
}

/* Where the work is done: par (NULL: here), kx_motion_build_par. */
typedef struct frames_par {
  kx_motion_par_fn run;
  void *ctx;
} frames_par;

#if defined(__x86_64__) || defined(__i386__)
/* The AVX rotation check in chunks of at least KX_CHECK_CHUNK matrices: each chunk's first
 * bad matrix, the first chunk that has one giving the slice's (the same as one pass). */
#define KX_CHECK_CHUNK 1024
#define KX_CHECK_CHUNKS 4
typedef struct rot_check {
  const uint8_t *base;
  size_t n;
  int chunks;
  size_t first[KX_CHECK_CHUNKS];
} rot_check;

static size_t chunk_end(const rot_check *c, int i) {
  return c->n * (size_t)(i + 1) / (size_t)c->chunks;
}

static void rot_check_chunk(void *arg, int i) {
  rot_check *c = arg;
  const size_t a = i == 0 ? 0 : chunk_end(c, i - 1);
  c->first[i] =
      a + kx_rotations_first_bad_avx(c->base + a * 9 * sizeof(float), chunk_end(c, i) - a);
}

static size_t first_bad_rotation(const frames_par *par, const uint8_t *base, size_t n) {
  size_t chunks = n / KX_CHECK_CHUNK;
  chunks = chunks < KX_CHECK_CHUNKS ? chunks : KX_CHECK_CHUNKS;
  if (par->run == NULL || chunks < 2)
    return kx_rotations_first_bad_avx(base, n);
  rot_check c = {.base = base, .n = n, .chunks = (int)chunks};
  par->run(par->ctx, c.chunks, rot_check_chunk, &c);
  for (int i = 0; i < c.chunks; i++)
    if (c.first[i] < chunk_end(&c, i))
      return c.first[i];
  return n;
}
#endif

/* The common case of <f4 data, all finite: the float32 copy is the bytes themselves and only
 * rotations need a look at the values. Returns 1 when it settled the slice (0 or *err set
 * in *rc), 0 when a value is not finite and check_floats must find and name it. */
static int check_f4_fast(const src *s, const frames_par *par, float *dst, int sample,
                         const kx_skeleton *in, uint64_t T, int *rc, kx_error *err) {
  const int rot = s->k && s->k->kind == KX_ARRAY_ROTATION && !s->made;
#if defined(__x86_64__) || defined(__i386__)
  /* The AVX check's verdicts are the scalar one's (kinematics_avx.c), and it also stops at a
   * value that is not finite, so rotations need no finite pass of their own; check_floats
   * names what it stopped at (every matrix before it is a finite rotation). */
  if (rot && kx_simd_avx()) {
    if (first_bad_rotation(par, s->base, s->count / 9) < s->count / 9)
      return 0;
    if (dst)
      memcpy(dst, s->base, s->count * sizeof(float));
    *rc = 0;
    return 1;
  }
#endif
  if (!f4_all_finite(s->base, s->count))
    return 0;
  if (dst)
    memcpy(dst, s->base, s->count * sizeof(float));
  *rc = 0;
  if (!rot)
    return 1;
  for (size_t b = 0; b < s->count; b += 9) {
    float f[9];
    double r[9];
    memcpy(f, s->base + b * sizeof(float), sizeof f);
    m3_from_f32(f, r);
    if (m3_not_rotation(r)) {
      *rc = not_a_rotation(s, sample, in, T, b, r, err);
      return 1;
    }
  }
  return 1;
}

/* Validates a slice; for float arrays the motion uses (need), also converts it to s->f32,
 * or, for an aligned <f4 array it only reads, points s->vals at the payload (no copy). */
static int validate(src *s, const frames_par *par, int sample, const kx_skeleton *in, uint64_t T,
                    int need, kx_error *err) {
  char where[256];
  if (!is_float(s->d->dtype)) {
    for (size_t i = 0; i < s->count; i++) {
      uint8_t b = s->base[i];
      if (b > 1) {
        locate(where, sizeof where, s, sample, in, T, i);
        return kx_fail(err, KX_E_BAD_VALUES, "%s: %u is not a boolean (0 or 1)", where, b);
      }
    }
    return 0;
  }
  const int borrow = need == KX_NEED_READ && s->d->dtype == KX_DT_F4 &&
                     (uintptr_t)s->base % _Alignof(float) == 0;
  if (need && !borrow && !(s->f32 = alloc_array(s->count, sizeof(float))))
    return kx_fail(err, KX_E_INTERNAL, "%s: out of memory", s->d->name);
  s->vals = borrow ? (const float *)(const void *)s->base : s->f32;
  int rc;
  if (s->d->dtype == KX_DT_F4 && check_f4_fast(s, par, s->f32, sample, in, T, &rc, err))
    return rc;
  return s->d->dtype == KX_DT_F8 ? check_floats(s, 1, s->f32, sample, in, T, err)
                                 : check_floats(s, 0, s->f32, sample, in, T, err);
}

static void *alloc_array(size_t n, size_t item) {
  if (n != 0 && item > SIZE_MAX / n)
    return NULL;
  size_t bytes = n * item;
  return malloc(bytes ? bytes : 1);
}

/* ---- normalisation ------------------------------------------------------ */

void kx_motion_free_frames(kx_motion *m) {
  if (m->block) {
    free(m->block);
  } else {
    free(m->local_rot_mats);
    free(m->global_rot_mats);
    free(m->posed_joints);
  }
  free(m->root_positions);
  free(m->hinge_angles);
  free(m->root_rot_mats);
  m->hinge_angles = NULL;
  m->root_rot_mats = NULL;
  m->block = NULL;
  m->kimodo_local = NULL;
  m->local_rot_mats = m->global_rot_mats = m->posed_joints = m->root_positions = NULL;
}

void kx_motion_free(kx_motion *m) {
  if (!m)
    return;
  kx_motion_free_frames(m);
  free(m->foot_contacts);
  free(m->smooth_root_pos);
  free(m->global_root_heading);
  for (int i = 0; i < m->n_extras; i++) free(m->extras[i].data);
  free(m->extras);
  memset(m, 0, sizeof *m);
}

static src *find_src(src *srcs, int n, const char *name) {
  for (int i = 0; i < n; i++)
    if (strcmp(srcs[i].d->name, name) == 0)
      return &srcs[i];
  return NULL;
}

/* The slice's float32 copy, now owned by the caller. */
static float *take(src *s) {
  float *p = s->f32;
  s->f32 = NULL;
  return p;
}

static int copy_extras(kx_motion *m, src *srcs, int n, kx_error *err) {
  int n_extras = 0;
  for (int i = 0; i < n; i++) n_extras += srcs[i].k == NULL;
  if (n_extras == 0)
    return 0;
  m->extras = calloc((size_t)n_extras, sizeof *m->extras);
  if (!m->extras)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  for (int i = 0; i < n; i++) {
    src *s = &srcs[i];
    if (s->k)
      continue;
    kx_extra_array *e = &m->extras[m->n_extras];
    snprintf(e->name, sizeof e->name, "%s", s->d->name);
    e->dtype = s->d->dtype == KX_DT_F8 ? KX_DT_F4 : s->d->dtype;
    e->ndim = s->ndim;
    for (int a = 0; a < s->ndim; a++) e->shape[a] = s->shape[a];
    size_t item = kx_dtype_size(e->dtype);
    e->data = is_float(s->d->dtype) ? take(s) : alloc_array(s->count, item);
    if (!e->data)
      return kx_fail(err, KX_E_INTERNAL, "%s: out of memory", s->d->name);
    e->nbytes = s->count * item;
    m->n_extras++;
    if (!is_float(s->d->dtype))
      memcpy(e->data, s->base, s->count);
  }
  return 0;
}

static int normalise(const kx_motion_input *mi, const frames_par *par, const kx_skeleton *in,
                     src *srcs, int n, kx_motion *m, kx_error *err) {
  const int T = mi->T, Jin = in->num_joints;
  src *s_local = find_src(srcs, n, "local_rot_mats");
  src *s_global = find_src(srcs, n, "global_rot_mats");
  src *s_posed = find_src(srcs, n, "posed_joints");
  src *s_root = find_src(srcs, n, "root_positions");
  src *s_fc = find_src(srcs, n, "foot_contacts");
  src *s_smooth = find_src(srcs, n, "smooth_root_pos");
  src *s_head = find_src(srcs, n, "global_root_heading");
  if (!s_local && !s_global)
    return kx_fail(err, KX_E_BAD_REQUEST, "arrays: local_rot_mats or global_rot_mats is required");
  const size_t rot_n = (size_t)T * Jin * 9;

  m->root_positions = alloc_array((size_t)T * 3, sizeof(float));
  if (!m->root_positions)
    goto oom;
  for (int t = 0; t < T; t++)
    for (int c = 0; c < 3; c++) {
      float v;
      if (s_root)
        v = s_root->f32[(size_t)t * 3 + c];
      else if (s_posed) /* SOMA30 only validates posed_joints: read its root column */
        v = s_posed->f32 ? s_posed->f32[(size_t)t * Jin * 3 + c]
                         : (float)value_at(s_posed, (size_t)t * Jin * 3 + c);
      else
        v = (float)in->neutral_joints[0][c];
      m->root_positions[(size_t)t * 3 + c] = v;
    }

  if (in->id == KX_SKEL_SOMA30) {
    if (kx_soma30_to_77(in, T, mi->frames_unused, s_local ? s_local->vals : NULL,
                        s_global ? s_global->vals : NULL, par->run, par->ctx, m) != 0)
      goto oom;
  } else {
    /* on the input skeleton: what was sent is copied, the other derived */
    m->skel = in;
    m->local_rot_mats = s_local ? take(s_local) : alloc_array(rot_n, sizeof(float));
    m->global_rot_mats = s_global ? take(s_global) : alloc_array(rot_n, sizeof(float));
    if (!m->local_rot_mats || !m->global_rot_mats)
      goto oom;
    if (!s_local)
      kx_motion_local_from_global(in, T, m->global_rot_mats, m->local_rot_mats);
    if (!s_global)
      kx_motion_global_from_local(in, T, m->local_rot_mats, m->global_rot_mats);
    if (s_posed) {
      m->posed_joints = take(s_posed);
      if (!m->posed_joints)
        goto oom;
    } else {
      m->posed_joints = alloc_array((size_t)T * Jin * 3, sizeof(float));
      if (!m->posed_joints)
        goto oom;
      kx_motion_fk(in, T, m->global_rot_mats, m->root_positions, m->posed_joints);
    }
    m->frames_derived = !s_global && !s_posed;
  }
  m->J = m->skel->num_joints;

  if (s_fc) {
    m->foot_contacts = alloc_array(s_fc->count, 1);
    if (!m->foot_contacts)
      goto oom;
    memcpy(m->foot_contacts, s_fc->base, s_fc->count); /* validated 0/1 */
    m->contacts_width = s_fc->width;
  }
  if (s_smooth)
    m->smooth_root_pos = take(s_smooth);
  if (s_head)
    m->global_root_heading = take(s_head);
  return copy_extras(m, srcs, n, err);

oom: /* the caller frees what the motion holds */
  return kx_fail(err, KX_E_INTERNAL, "out of memory normalising sample %d", m->sample);
}

static int has_array(const kx_motion_input *in, const char *name) {
  for (int i = 0; i < in->n_arrays; i++)
    if (strcmp(in->arrays[i].name, name) == 0)
      return 1;
  return 0;
}

static int build(const kx_motion_input *mi, int made, const frames_par *par, kx_motion *out,
                 kx_error *err);

int kx_motion_build(const kx_motion_input *mi, kx_motion *out, kx_error *err) {
  return build(mi, 0, &(frames_par){0}, out, err);
}

int kx_motion_build_made(const kx_motion_input *mi, kx_motion *out, kx_error *err) {
  return build(mi, 1, &(frames_par){0}, out, err);
}

int kx_motion_build_par(const kx_motion_input *mi, kx_motion_par_fn run, void *par_ctx,
                        kx_motion *out, kx_error *err) {
  return build(mi, 0, &(frames_par){run, par_ctx}, out, err);
}

static int build(const kx_motion_input *mi, int made, const frames_par *par, kx_motion *out,
                 kx_error *err) {
  if (!out)
    return kx_fail(err, KX_E_INTERNAL, "motion: no output");
  memset(out, 0, sizeof *out);
  if (!mi)
    return kx_fail(err, KX_E_INTERNAL, "motion: no input");
  const kx_skeleton *in = kx_skeleton_get(mi->skeleton);
  if (!in)
    return kx_fail(err, KX_E_UNKNOWN_SKELETON, "skeleton: unknown skeleton");
  if (mi->T < 1)
    return kx_fail(err, KX_E_BAD_SHAPE, "arrays: T must be at least 1");
  if (!(mi->fps >= KX_FPS_MIN && mi->fps <= KX_FPS_MAX))
    return kx_fail(err, KX_E_BAD_REQUEST, "fps: %g is outside [%g, %g]", mi->fps, KX_FPS_MIN,
                   KX_FPS_MAX);
  if (mi->n_arrays < 0 || mi->n_arrays > KX_MOTION_MAX_ARRAYS || (mi->n_arrays > 0 && !mi->arrays))
    return kx_fail(err, KX_E_BAD_REQUEST, "arrays: at most %d arrays", KX_MOTION_MAX_ARRAYS);
  for (int i = 0; i < mi->n_arrays; i++)
    for (int k = 0; k < i; k++)
      if (strcmp(mi->arrays[i].name, mi->arrays[k].name) == 0)
        return kx_fail(err, KX_E_BAD_REQUEST, "arrays: %s given twice", mi->arrays[i].name);

  src srcs[KX_MOTION_MAX_ARRAYS];
  const int n = mi->n_arrays, sample = mi->sample;
  for (int i = 0; i < n; i++) {
    if (slice(mi, &mi->arrays[i], in, &srcs[i], err) != 0)
      return -1;
    srcs[i].made = made;
  }
  /* SOMA30 is rebuilt on 77 joints from the local rotations: its posed_joints, and its
   * globals when locals came too, are validated but not converted */
  const int soma30 = in->id == KX_SKEL_SOMA30;
  const int has_local = has_array(mi, "local_rot_mats");
  int rc = 0;
  for (int i = 0; i < n && rc == 0; i++) {
    const src *s = &srcs[i];
    int unused = soma30 && s->k &&
                 (s->k->kind == KX_ARRAY_JOINTS ||
                  (has_local && strcmp(s->d->name, "global_rot_mats") == 0));
    /* SOMA30's rotations are read into the 77-joint arrays, never kept */
    int read_only = soma30 && s->k && s->k->kind == KX_ARRAY_ROTATION;
    rc = validate(&srcs[i], par, sample, in, (uint64_t)mi->T,
                  unused      ? KX_NEED_NONE
                  : read_only ? KX_NEED_READ
                              : KX_NEED_COPY,
                  err);
  }

  out->input_skeleton = mi->skeleton;
  out->sample = sample;
  out->T = mi->T;
  out->fps = mi->fps;
  out->bvh_from_globals = mi->bvh_from_globals;
  if (rc == 0)
    rc = normalise(mi, par, in, srcs, n, out, err);
  if (rc != 0)
    kx_motion_free(out);
  for (int i = 0; i < n; i++) free(srcs[i].f32); /* what the motion did not take */
  return rc;
}
