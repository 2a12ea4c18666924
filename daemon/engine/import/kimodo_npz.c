/* Kimodo NPZ → motions: any subset of Kimodo's seven arrays (with local_rot_mats or
 * global_rot_mats), [T,...] or a batch [B,T,...]; the skeleton from the joint count (30 or
 * 77 SOMA, 34 G1, 22 SMPL-X). Other arrays pass through, sliced per sample when batched
 * with B first. The builder validates every value and names the array at fault. */
#include <math.h>
#include <stdio.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "import/readers.h"

/* IEEE binary16 to double: numpy's float16. */
static double half_value(uint16_t h) {
  const int e = (h >> 10) & 0x1f, f = h & 0x3ff;
  const double sign = (h & 0x8000) ? -1.0 : 1.0;
  if (e == 0)
    return sign * ldexp(f, -24); /* subnormal or zero */
  if (e == 31)
    return f ? NAN : sign * INFINITY;
  return sign * ldexp(f + 1024, e - 25);
}

/* One little-endian number of numpy kind 'f', 'i' or 'u' and that many bytes. */
static double number_at(const uint8_t *p, char kind, size_t size) {
  uint64_t u = 0;
  for (size_t k = 0; k < size; k++) u |= (uint64_t)p[k] << (8 * k);
  if (kind == 'f') {
    if (size == 2)
      return half_value((uint16_t)u);
    if (size == 4) {
      float f;
      uint32_t w = (uint32_t)u;
      memcpy(&f, &w, 4);
      return f;
    }
    double d;
    memcpy(&d, &u, 8);
    return d;
  }
  if (kind == 'i' && size < 8 && (u >> (8 * size - 1)) & 1)
    return (double)(int64_t)(u | ~((UINT64_C(1) << (8 * size)) - 1)); /* sign-extended */
  return kind == 'i' ? (double)(int64_t)u : (double)u;
}

/* Kimodo's converter writes float contacts and numpy any float width: contacts become 0/1
 * (contact where > 0.5), half floats float32. Returns the dtype to build from and, in
 * *owned, a converted copy (NULL: the member's own bytes); COUNT when unsupported. */
static kx_dtype as_buildable(const kx_npz_array *a, void **owned, kx_error *err) {
  *owned = NULL;
  kx_dtype dt = kx_dtype_from_name(a->descr);
  const char kind = a->descr[1];
  const int contacts = strcmp(a->name, "foot_contacts") == 0;
  const size_t n = a->itemsize ? a->nbytes / a->itemsize : 0;
  if (contacts && (kind == 'f' || kind == 'i' || kind == 'u') && dt != KX_DT_U1) {
    uint8_t *c = malloc(n ? n : 1);
    if (!c) {
      kx_fail(err, KX_E_INTERNAL, "%s: out of memory", a->name);
      return KX_DT_COUNT;
    }
    const uint8_t *p = a->data;
    for (size_t i = 0; i < n; i++) c[i] = number_at(p + i * a->itemsize, kind, a->itemsize) > 0.5;
    *owned = c;
    return KX_DT_U1;
  }
  if (strcmp(a->descr, "<f2") == 0) {
    float *f = malloc((n ? n : 1) * sizeof *f);
    if (!f) {
      kx_fail(err, KX_E_INTERNAL, "%s: out of memory", a->name);
      return KX_DT_COUNT;
    }
    const uint8_t *p = a->data;
    for (size_t i = 0; i < n; i++) f[i] = (float)number_at(p + 2 * i, 'f', 2);
    *owned = f;
    return KX_DT_F4;
  }
  if (dt == KX_DT_COUNT)
    kx_fail(err, KX_E_BAD_DTYPE, "%s: dtype %s is not a number or bool numpy writes simply",
            a->name, a->descr);
  return dt;
}

static kx_skel_id skeleton_of(int J) {
  for (int s = 0; s < KX_SKEL_COUNT; s++)
    if (kx_skel_joints((kx_skel_id)s) == J)
      return (kx_skel_id)s;
  return KX_SKEL_COUNT;
}

/* views of sample b of z's members (or of their converted copies). */
static int sample_views(const kx_npz *z, int B, int b, int batched, kx_array_view *views,
                        void *const *owned, kx_error *err) {
  for (int i = 0; i < z->n; i++) {
    const kx_npz_array *a = &z->arrays[i];
    const int sliced = batched && a->ndim >= 1 && a->shape[0] == (uint64_t)B &&
                       (kx_known_array_find(a->name) || B > 1);
    if (batched && kx_known_array_find(a->name) && !sliced)
      return kx_fail(err, KX_E_BAD_SHAPE, "%s: no batch axis of %d samples", a->name, B);
    views[i].ndim = a->ndim - sliced;
    views[i].shape = a->shape + sliced;
    const uint8_t *data = owned[i] ? owned[i] : a->data;
    const size_t count = a->itemsize ? a->nbytes / a->itemsize : 0;
    const size_t per_sample = count / (size_t)B * kx_dtype_size(views[i].dtype);
    views[i].data = data + (sliced ? per_sample * (size_t)b : 0);
  }
  return 0;
}

/* The B motions of z, from views of its members (or of their converted copies); what
 * building them takes is reserved of the input cap first. */
static int build_all(const kx_npz *z, const kx_import_options *o, kx_skel_id id, int B, int T,
                     int batched, kx_array_view *views, void **owned, kx_imported *out,
                     kx_error *err) {
  for (int i = 0; i < z->n; i++) {
    views[i].name = z->arrays[i].name;
    views[i].dtype = as_buildable(&z->arrays[i], &owned[i], err);
    if (views[i].dtype == KX_DT_COUNT)
      return -1;
  }
  if (sample_views(z, B, 0, batched, views, owned, err) != 0)
    return -1;
  const uint64_t one = kx_motion_build_bytes(id, (uint64_t)T, z->n, views);
  char what[96];
  snprintf(what, sizeof what, "building %d sample%s of %d frames", B, B > 1 ? "s" : "", T);
  if (kx_import_reserve(o, out, one > UINT64_MAX / (uint64_t)B ? UINT64_MAX : one * (uint64_t)B,
                        what, err) != 0)
    return -1;
  out->motions = calloc((size_t)B, sizeof *out->motions);
  if (!out->motions)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  out->skeleton = id;
  for (int b = 0; b < B; b++) {
    if (sample_views(z, B, b, batched, views, owned, err) != 0)
      return -1;
    const kx_motion_input in = {
        id, T, o->source_fps > 0 ? o->source_fps : 30.0, b, z->n, views, 0, o->frames_unused};
    if (kx_motion_build(&in, &out->motions[b], err) != 0)
      return -1;
    out->n++;
  }
  return 0;
}

int kx_import_kimodo_npz(const kx_npz *z, const kx_import_options *o, kx_imported *out,
                         kx_error *err) {
  memset(out, 0, sizeof *out); /* nothing reserved yet (kx_import_reserve) */
  const kx_npz_array *rot = kx_npz_get(z, "local_rot_mats");
  if (!rot)
    rot = kx_npz_get(z, "global_rot_mats");
  if (!rot)
    return kx_fail(err, KX_E_BAD_REQUEST, "no local_rot_mats or global_rot_mats: not a Kimodo NPZ");
  if (rot->ndim != 4 && rot->ndim != 5)
    return kx_fail(err, KX_E_BAD_SHAPE, "%s: %d dimensions, [T,J,3,3] or [B,T,J,3,3]", rot->name,
                   rot->ndim);
  const int batched = rot->ndim == 5;
  const uint64_t B = batched ? rot->shape[0] : 1, T = rot->shape[batched];
  const uint64_t J = rot->shape[batched + 1];
  const kx_skel_id id = J <= 1000 ? skeleton_of((int)J) : KX_SKEL_COUNT;
  if (id == KX_SKEL_COUNT)
    return kx_fail(err, KX_E_UNKNOWN_SKELETON, "%s: %llu joints fit no Kimodo skeleton", rot->name,
                   (unsigned long long)J);
  if (B < 1 || B > 4096 || T < 1 || T > KX_IMPORT_MAX_FRAMES)
    return kx_fail(err, KX_E_BAD_SHAPE, "%s: %llu samples of %llu frames", rot->name,
                   (unsigned long long)B, (unsigned long long)T);
  if (z->n > KX_MOTION_MAX_ARRAYS)
    return kx_fail(err, KX_E_BAD_REQUEST, "%d arrays, at most %d", z->n, KX_MOTION_MAX_ARRAYS);
  kx_array_view views[KX_MOTION_MAX_ARRAYS];
  void *owned[KX_MOTION_MAX_ARRAYS] = {0};
  int rc = build_all(z, o, id, (int)B, (int)T, batched, views, owned, out, err);
  for (int i = 0; i < z->n; i++) free(owned[i]);
  return rc;
}
