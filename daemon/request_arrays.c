/* The header's arrays: their descriptions, their shapes against the skeleton and one
 * another, and their layout in the payload. */
#include <ctype.h>
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include <cJSON.h>

#include "request_parts.h"

#define KX_J KX_KNOWN_J
#define q(x) kx_quote(x)

/* "[2,150,30,9]" */
static const char *shape_str(char *buf, size_t cap, const uint64_t *shape, int ndim) {
  size_t n = 0;
  buf[n++] = '[';
  for (int i = 0; i < ndim && n < cap; i++)
    n += (size_t)snprintf(buf + n, cap - n, "%s%" PRIu64, i ? "," : "", shape[i]);
  if (n < cap - 1) {
    buf[n++] = ']';
    buf[n] = '\0';
  } else {
    buf[cap - 1] = '\0';
  }
  return buf;
}

/* "[B,T,30,3,3]" (or "[T,J,3]" when J is 0 = not yet known) */
static const char *pattern_str(char *buf, size_t cap, const kx_known_array *k, int batched,
                               uint32_t J) {
  size_t n = (size_t)snprintf(buf, cap, "[%sT", batched ? "B," : "");
  for (int i = 0; i < k->nrest && n < cap; i++) {
    if (k->rest[i] == KX_J && J == 0)
      n += (size_t)snprintf(buf + n, cap - n, ",J");
    else
      n += (size_t)snprintf(buf + n, cap - n, ",%d", k->rest[i] == KX_J ? (int)J : k->rest[i]);
    if (i == k->nrest - 1 && k->alt_width > 0 && n < cap) /* foot_contacts [T,4|6] */
      n += (size_t)snprintf(buf + n, cap - n, "|%d", k->alt_width);
  }
  if (n < cap)
    snprintf(buf + n, cap - n, "]");
  return buf;
}

/* A JSON number that is an exact integer in [0, 2^53]. */
static int as_u53(const cJSON *v, uint64_t *out) {
  if (!cJSON_IsNumber(v))
    return 0;
  double d = v->valuedouble;
  if (!(d >= 0.0) || d > (double)KX_U53_MAX || d != floor(d))
    return 0;
  *out = (uint64_t)d;
  return 1;
}

static int parse_desc(const cJSON *e, kx_array_desc *a, kx_error *err) {
  static const char *const keys[] = {"dtype", "shape", "offset"};
  const char *nm = a->name;
  if (!cJSON_IsObject(e))
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be an object with dtype, shape, offset", nm);
  char where[KX_NAME_MAX + 2];
  snprintf(where, sizeof where, "%s.", nm);
  if (kx_request_check_unique(e, keys, 3, where, err) < 0)
    return -1;

  const cJSON *dt = cJSON_GetObjectItemCaseSensitive(e, "dtype");
  if (dt == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s.dtype: required", nm);
  if (!cJSON_IsString(dt) || dt->valuestring == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s.dtype: must be a string", nm);
  a->dtype = kx_dtype_from_name(dt->valuestring);
  if (a->dtype == KX_DT_COUNT)
    return kx_fail(err, KX_E_BAD_DTYPE, "%s: unknown dtype \"%s\" (<f4, <f8, |b1, |u1)", nm,
                   q(dt->valuestring).s);
  const kx_known_array *k = kx_known_array_find(nm);
  if (k != NULL && k->kind != KX_ARRAY_FRAME_BOOL && a->dtype != KX_DT_F4 && a->dtype != KX_DT_F8)
    return kx_fail(err, KX_E_BAD_DTYPE, "%s: dtype \"%s\" not allowed (<f4 or <f8)", nm,
                   kx_dtype_name(a->dtype));
  if (k != NULL && k->kind == KX_ARRAY_FRAME_BOOL && a->dtype != KX_DT_B1 && a->dtype != KX_DT_U1)
    return kx_fail(err, KX_E_BAD_DTYPE, "%s: dtype \"%s\" not allowed (|b1 or |u1)", nm,
                   kx_dtype_name(a->dtype));

  const cJSON *sh = cJSON_GetObjectItemCaseSensitive(e, "shape");
  if (sh == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s.shape: required", nm);
  if (!cJSON_IsArray(sh))
    return kx_fail(err, KX_E_BAD_REQUEST, "%s.shape: must be an array of integers", nm);
  int nd = cJSON_GetArraySize(sh);
  if (nd < 1 || nd > KX_MAX_DIMS)
    return kx_fail(err, KX_E_BAD_SHAPE, "%s: shape must have 1 to %d dimensions, got %d", nm,
                   KX_MAX_DIMS, nd);
  a->ndim = nd;
  int i = 0;
  for (const cJSON *d = sh->child; d != NULL; d = d->next, i++) {
    if (!cJSON_IsNumber(d))
      return kx_fail(err, KX_E_BAD_REQUEST, "%s.shape[%d]: must be an integer", nm, i);
    if (!as_u53(d, &a->shape[i]))
      return kx_fail(err, KX_E_BAD_SHAPE,
                     "%s.shape[%d]: must be an integer from 0 to 2^53, got %.17g", nm, i,
                     d->valuedouble);
  }

  const cJSON *off = cJSON_GetObjectItemCaseSensitive(e, "offset");
  if (off == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s.offset: required", nm);
  if (!as_u53(off, &a->offset))
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "%s.offset: must be a non-negative integer (at most 2^53)", nm);

  /* nbytes = itemsize * prod(shape); an empty dimension makes the array empty whatever
   * the others are. */
  if (kx_shape_bytes(nd, a->shape, kx_dtype_size(a->dtype), &a->nbytes) < 0)
    return kx_fail(err, KX_E_BAD_SHAPE, "%s: shape too large (byte size overflows)", nm);
  return 0;
}

int kx_request_parse_arrays(const cJSON *root, kx_request *req, kx_error *err) {
  const cJSON *arr = cJSON_GetObjectItemCaseSensitive(root, "arrays");
  if (arr == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "arrays: required");
  if (!cJSON_IsObject(arr))
    return kx_fail(err, KX_E_BAD_REQUEST, "arrays: must be an object");
  int n = cJSON_GetArraySize(arr);
  if (n > KX_MAX_ARRAYS)
    return kx_fail(err, KX_E_BAD_REQUEST, "arrays: %d arrays, at most %d allowed", n,
                   KX_MAX_ARRAYS);
  for (const cJSON *e = arr->child; e != NULL; e = e->next) {
    const char *name = e->string ? e->string : "";
    if (!kx_array_name_ok(name))
      return kx_fail(err, KX_E_BAD_REQUEST, "arrays: name \"%s\" must be " KX_ARRAY_NAME_RULE,
                     q(name).s);
    if (kx_request_array(req, name) != NULL)
      return kx_fail(err, KX_E_BAD_REQUEST, "arrays.%s: given more than once", name);
    kx_array_desc *a = &req->arrays[req->n_arrays];
    memset(a, 0, sizeof *a);
    strcpy(a->name, name);
    if (parse_desc(e, a, err) < 0)
      return -1;
    req->n_arrays++;
  }
  return 0;
}

/* Every array inside the payload, no two sharing a byte. Checked after the shapes, so a
 * wrong shape is reported as such rather than as the overlap it causes. */
int kx_request_check_layout(const kx_request *req, uint64_t payload_len, kx_error *err) {
  for (int i = 0; i < req->n_arrays; i++) {
    const kx_array_desc *a = &req->arrays[i];
    uint64_t end;
    if (__builtin_add_overflow(a->offset, a->nbytes, &end))
      return kx_fail(err, KX_E_BAD_REQUEST,
                     "%s: %" PRIu64 " bytes at offset %" PRIu64 " outside payload of %" PRIu64
                     " bytes",
                     a->name, a->nbytes, a->offset, payload_len);
    if (end > payload_len)
      return kx_fail(err, KX_E_BAD_REQUEST,
                     "%s: bytes [%" PRIu64 ", %" PRIu64 ") outside payload of %" PRIu64 " bytes",
                     a->name, a->offset, end, payload_len);
  }
  /* Pairwise overlap of non-empty byte ranges (n <= 32); all ends fit, checked above. */
  for (int i = 0; i < req->n_arrays; i++)
    for (int j = i + 1; j < req->n_arrays; j++) {
      const kx_array_desc *a = &req->arrays[i], *b = &req->arrays[j];
      if (a->nbytes == 0 || b->nbytes == 0)
        continue;
      if (a->offset < b->offset + b->nbytes && b->offset < a->offset + a->nbytes)
        return kx_fail(
            err, KX_E_BAD_REQUEST,
            "%s: bytes [%" PRIu64 ", %" PRIu64 ") overlap %s: bytes [%" PRIu64 ", %" PRIu64 ")",
            b->name, b->offset, b->offset + b->nbytes, a->name, a->offset, a->offset + a->nbytes);
    }
  return 0;
}

/* ---- arrays: shape rules ---------------------------------------------- */

/* Does the shape have the known array's structure, batched or not (J not compared)? */
static int structure_matches(const kx_array_desc *a, const kx_known_array *k, int batched) {
  int lead = batched ? 2 : 1;
  if (a->ndim != lead + k->nrest)
    return 0;
  for (int i = 0; i < k->nrest; i++)
    if (k->rest[i] != KX_J && a->shape[lead + i] != (uint64_t)k->rest[i] &&
        !(i == k->nrest - 1 && kx_known_array_width(k, a->shape[lead + i]) > 0))
      return 0;
  return 1;
}

static int shape_error(const kx_array_desc *a, const kx_known_array *k, int batched, int decided,
                       uint32_t J, kx_error *err) {
  char got[160], p1[64], p2[64];
  shape_str(got, sizeof got, a->shape, a->ndim);
  pattern_str(p1, sizeof p1, k, batched, J);
  if (decided)
    return kx_fail(err, KX_E_BAD_SHAPE, "%s: expected %s, got %s", a->name, p1, got);
  pattern_str(p2, sizeof p2, k, !batched, J);
  return kx_fail(err, KX_E_BAD_SHAPE, "%s: expected %s or %s, got %s", a->name, p1, p2, got);
}

/* Which skeletons a joint count fits, for a shape refused against an explicit skeleton:
 * "30 joints fit somaskel30", or the counts every skeleton takes. */
static const char *joint_hint(uint64_t joints, char *out, size_t cap) {
  size_t len = (size_t)snprintf(out, cap, "%" PRIu64 " joints fit ", joints);
  int found = 0;
  for (int s = 0; s < KX_SKEL_COUNT && len < cap; s++)
    if ((uint64_t)kx_skel_joints((kx_skel_id)s) == joints)
      len += (size_t)snprintf(out + len, cap - len, "%s%s", found++ ? " or " : "",
                              kx_skel_name((kx_skel_id)s));
  if (found)
    return out;
  len = (size_t)snprintf(out, cap, "no skeleton has %" PRIu64 " joints (", joints);
  for (int s = 0; s < KX_SKEL_COUNT && len < cap; s++)
    len += (size_t)snprintf(out + len, cap - len, "%s%s %d", s ? ", " : "",
                            kx_skel_name((kx_skel_id)s), kx_skel_joints((kx_skel_id)s));
  if (len < cap)
    snprintf(out + len, cap - len, ")");
  return out;
}

int kx_request_check_shapes(kx_request *req, int have_skel, kx_error *err) {
  const kx_array_desc *ref = NULL; /* the array B and T are taken from */
  int batched = 0;
  uint32_t J = have_skel ? (uint32_t)kx_skel_joints(req->skeleton) : 0;

  /* Batched or not: decided by the first known array whose structure fits either way, so
   * a wrong array is reported against the layout the others use. */
  for (int i = 0; i < req->n_arrays && ref == NULL; i++) {
    const kx_known_array *k = kx_known_array_find(req->arrays[i].name);
    if (k == NULL)
      continue;
    for (int b = 1; b >= 0 && ref == NULL; b--)
      if (structure_matches(&req->arrays[i], k, b)) {
        ref = &req->arrays[i];
        batched = b;
      }
  }
  if (ref == NULL) {
    for (int i = 0; i < req->n_arrays; i++) {
      const kx_known_array *k = kx_known_array_find(req->arrays[i].name);
      if (k != NULL)
        return shape_error(&req->arrays[i], k, 1, 0, J, err);
    }
    return kx_fail(err, KX_E_INTERNAL, "arrays: no known array"); /* checked by the caller */
  }
  uint64_t B = batched ? ref->shape[0] : 1, T = ref->shape[batched ? 1 : 0];
  if (B < 1)
    return kx_fail(err, KX_E_BAD_SHAPE, "%s: B must be at least 1, got 0", ref->name);
  if (T < 1)
    return kx_fail(err, KX_E_BAD_SHAPE, "%s: T must be at least 1, got 0", ref->name);
  if (B > INT32_MAX || T > INT32_MAX)
    return kx_fail(err, KX_E_BAD_SHAPE, "%s: B and T must be below 2^31", ref->name);

  const kx_array_desc *jref = NULL; /* the array J was taken from when only a model fixed it */
  for (int i = 0; i < req->n_arrays; i++) {
    const kx_array_desc *a = &req->arrays[i];
    const kx_known_array *k = kx_known_array_find(a->name);
    if (k == NULL)
      continue;
    if (!structure_matches(a, k, batched)) {
      if (structure_matches(a, k, !batched)) {
        char got[160], rs[160];
        return kx_fail(err, KX_E_BAD_SHAPE, "%s: shape %s is %s but %s %s is %s", a->name,
                       shape_str(got, sizeof got, a->shape, a->ndim),
                       batched ? "unbatched" : "batched", ref->name,
                       shape_str(rs, sizeof rs, ref->shape, ref->ndim),
                       batched ? "batched" : "unbatched");
      }
      return shape_error(a, k, batched, 1, J, err);
    }
    int lead = batched ? 2 : 1;
    if (batched && a->shape[0] != B)
      return kx_fail(err, KX_E_BAD_SHAPE, "%s: B=%" PRIu64 " disagrees with %s (B=%" PRIu64 ")",
                     a->name, a->shape[0], ref->name, B);
    if (a->shape[lead - 1] != T)
      return kx_fail(err, KX_E_BAD_SHAPE, "%s: T=%" PRIu64 " disagrees with %s (T=%" PRIu64 ")",
                     a->name, a->shape[lead - 1], ref->name, T);
    if (k->rest[0] != KX_J)
      continue;
    uint64_t aj = a->shape[lead];
    if (J == 0) { /* a SOMA model: the first joint-bearing array tells 30 from 77 */
      if (aj != 30 && aj != 77) {
        char got[160];
        return kx_fail(err, KX_E_BAD_SHAPE,
                       "%s: %" PRIu64 " joints in %s, a SOMA model takes 30 (somaskel30) or 77 "
                       "(somaskel77)",
                       a->name, aj, shape_str(got, sizeof got, a->shape, a->ndim));
      }
      J = (uint32_t)aj;
      jref = a;
      req->skeleton = aj == 30 ? KX_SKEL_SOMA30 : KX_SKEL_SOMA77;
    } else if (aj != J) {
      if (jref != NULL) {
        char got[160];
        return kx_fail(err, KX_E_BAD_SHAPE,
                       "%s: %" PRIu64 " joints in %s disagrees with %s (%" PRIu32 " joints)",
                       a->name, aj, shape_str(got, sizeof got, a->shape, a->ndim), jref->name, J);
      }
      char got[160], want[64], hint[128];
      shape_str(got, sizeof got, a->shape, a->ndim);
      pattern_str(want, sizeof want, k, batched, J);
      return kx_fail(err, KX_E_BAD_SHAPE, "%s: expected %s, got %s; %s", a->name, want, got,
                     joint_hint(aj, hint, sizeof hint));
    }
  }

  /* Other arrays pass through per sample; in a batch each must be split along B. */
  for (int i = 0; i < req->n_arrays && batched; i++) {
    const kx_array_desc *a = &req->arrays[i];
    if (kx_known_array_find(a->name) != NULL)
      continue;
    if (a->shape[0] != B) {
      char got[160];
      return kx_fail(err, KX_E_BAD_SHAPE,
                     "%s: leading dimension of %s must be B=%" PRIu64 " in a batched request",
                     a->name, shape_str(got, sizeof got, a->shape, a->ndim), B);
    }
  }
  req->batched = batched;
  req->B = (uint32_t)B;
  req->T = (uint32_t)T;
  req->J = J;
  return 0;
}
