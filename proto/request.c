/* JSON header -> typed kx_request, validated field by field against the payload length.
 * Codes: wrong JSON type -> bad_request; a value outside its set -> the specific code
 * (unknown_op, unknown_skeleton, bad_dtype, bad_shape, ...). Every message names the field.
 * The rules are written out in proto/PROTOCOL.md, "Request validation". */
#include <ctype.h>
#include <inttypes.h>
#include <math.h>
#include <float.h>
#include <stdio.h>
#include <string.h>
#include <strings.h>

#include <cJSON.h>

#include "kxp.h"
#include "utf8.h"

#define KX_FPS_MAX 1000.0
/* fps below this would make 1/fps (BVH frame time) or T/fps (AMASS length) overflow, or
 * round to nonsense; nothing real is that slow (a frame every 1000 s). */
#define KX_FPS_MIN 0.001
#define KX_U53_MAX (UINT64_C(1) << 53) /* largest integer a JSON double holds exactly */

/* ---- small tables ----------------------------------------------------- */

static const struct {
  const char *name;
  int joints;
} kx_skels[KX_SKEL_COUNT] = {
    [KX_SKEL_SOMA30] = {"somaskel30", 30},
    [KX_SKEL_SOMA77] = {"somaskel77", 77},
    [KX_SKEL_G1SKEL34] = {"g1skel34", 34},
    [KX_SKEL_SMPLX22] = {"smplx22", 22},
};

static const char *const kx_dtype_names[] = {
    [KX_DT_F4] = "<f4", [KX_DT_F8] = "<f8", [KX_DT_B1] = "|b1", [KX_DT_U1] = "|u1"};
static const size_t kx_dtype_sizes[] = {
    [KX_DT_F4] = 4, [KX_DT_F8] = 8, [KX_DT_B1] = 1, [KX_DT_U1] = 1};
#define KX_DT_COUNT 4

const char *kx_skel_name(kx_skel_id id) {
  return ((int)id >= 0 && id < KX_SKEL_COUNT) ? kx_skels[id].name : NULL;
}

int kx_skel_joints(kx_skel_id id) {
  return ((int)id >= 0 && id < KX_SKEL_COUNT) ? kx_skels[id].joints : 0;
}

size_t kx_dtype_size(kx_dtype dt) {
  return ((int)dt >= 0 && dt < KX_DT_COUNT) ? kx_dtype_sizes[dt] : 0;
}

const char *kx_dtype_name(kx_dtype dt) {
  return ((int)dt >= 0 && dt < KX_DT_COUNT) ? kx_dtype_names[dt] : NULL;
}

const kx_array_desc *kx_request_array(const kx_request *req, const char *name) {
  for (int i = 0; i < req->n_arrays; i++)
    if (strcmp(req->arrays[i].name, name) == 0)
      return &req->arrays[i];
  return NULL;
}

/* Known arrays: trailing dims after [B,]T; KX_J stands for the joint count. The one table
 * of them (the motion normaliser reads it through kx_known_array_find). */
#define KX_J KX_KNOWN_J
static const kx_known_array kx_known[] = {
    {"posed_joints", KX_ARRAY_JOINTS, 1, 3, 2, {KX_J, 3}},
    {"global_rot_mats", KX_ARRAY_ROTATION, 1, 9, 3, {KX_J, 3, 3}},
    {"local_rot_mats", KX_ARRAY_ROTATION, 1, 9, 3, {KX_J, 3, 3}},
    {"foot_contacts", KX_ARRAY_FRAME_BOOL, 0, 4, 1, {4}},
    {"smooth_root_pos", KX_ARRAY_FRAME, 0, 3, 1, {3}},
    {"root_positions", KX_ARRAY_FRAME, 0, 3, 1, {3}},
    {"global_root_heading", KX_ARRAY_FRAME, 0, 2, 1, {2}},
};
#define KX_N_KNOWN ((int)(sizeof kx_known / sizeof kx_known[0]))

const kx_known_array *kx_known_array_find(const char *name) {
  for (int i = 0; i < KX_N_KNOWN; i++)
    if (strcmp(kx_known[i].name, name) == 0)
      return &kx_known[i];
  return NULL;
}

/* ---- message helpers -------------------------------------------------- */

/* A client string made safe to quote in a message: printable ASCII only, bounded. */
typedef struct {
  char s[56];
} quoted;

static quoted q(const char *in) {
  quoted o;
  size_t n = 0, i = 0;
  for (; in[i] != '\0' && n < 48; i++)
    o.s[n++] = (in[i] >= 0x20 && in[i] < 0x7f && in[i] != '"' && in[i] != '\\') ? in[i] : '?';
  if (in[i] != '\0') {
    memcpy(o.s + n, "...", 3);
    n += 3;
  }
  o.s[n] = '\0';
  return o;
}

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
  }
  if (n < cap)
    snprintf(buf + n, cap - n, "]");
  return buf;
}

/* ---- JSON field helpers ---------------------------------------------- */

/* Keys read at the top level; each may appear once (cJSON keeps duplicates and would
 * silently use the first, while another parser might use the last). */
static const char *const kx_top_keys[] = {
    "op",      "id",         "token",      "skeleton",      "model", "fps",  "output", "formats",
    "overwrite", "compress", "csv_header", "amass_z_up", "g1_projection", "betas", "arrays"};

static int check_unique(const cJSON *obj, const char *const *keys, int nkeys, const char *where,
                        kx_error *err) {
  for (int k = 0; k < nkeys; k++) {
    int seen = 0;
    for (const cJSON *c = obj->child; c != NULL; c = c->next)
      if (c->string != NULL && strcmp(c->string, keys[k]) == 0 && ++seen > 1)
        return kx_fail(err, KX_E_BAD_REQUEST, "%s%s: given more than once", where, keys[k]);
  }
  return 0;
}

/* Optional string field copied into out[cap]. Returns 1 when present, 0 absent, -1 error.
 * code_long is the code for a value that does not fit. */
static int get_string(const cJSON *obj, const char *key, char *out, size_t cap,
                      kx_code code_long, kx_error *err) {
  const cJSON *v = cJSON_GetObjectItemCaseSensitive(obj, key);
  if (v == NULL)
    return 0;
  if (!cJSON_IsString(v) || v->valuestring == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be a string", key);
  size_t len = strlen(v->valuestring);
  if (len >= cap)
    return kx_fail(err, code_long, "%s: longer than %zu bytes (%zu)", key, cap - 1, len);
  memcpy(out, v->valuestring, len + 1);
  return 1;
}

static int get_bool(const cJSON *obj, const char *key, int *out, kx_error *err) {
  const cJSON *v = cJSON_GetObjectItemCaseSensitive(obj, key);
  if (v == NULL)
    return 0;
  if (!cJSON_IsBool(v))
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be true or false", key);
  *out = cJSON_IsTrue(v) ? 1 : 0;
  return 1;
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

/* ---- strings -------------------------------------------------------- */

/* Every string of the header, keys included, must be UTF-8 and free of \u0000. cJSON
 * checks neither: it copies raw bytes as they come, and decodes \u0000 to a NUL byte that
 * would silently cut the string (and could make "output\u0000x" match "output"); a reply
 * echoing such an id would not be UTF-8. So the header text is scanned once, after cJSON
 * has accepted it as JSON, and the error names the key the string belongs to. */

#define KX_SCAN_DEPTH 8 /* levels named in messages; deeper ones are shown as "..." */

typedef struct scan_level {
  int is_object;
  uint64_t index;      /* arrays: the element being read */
  const char *key;     /* objects: the current key's raw text (NULL before the first) */
  size_t key_len;
} scan_level;

/* The path of the value being read ("arrays.posed_joints.dtype", "formats[1]"), keys
 * printed as printable ASCII ('?' for anything else, raw escapes included), bounded. */
static void scan_path(char *buf, size_t cap, const scan_level *lv, int depth, int key) {
  size_t n = 0;
  int shown = depth < KX_SCAN_DEPTH ? depth : KX_SCAN_DEPTH;
  buf[0] = '\0';
  for (int d = 0; d < shown && n + 1 < cap; d++) {
    if (key && d == depth - 1)
      break; /* a key: the path of the object holding it */
    if (lv[d].is_object) {
      if (lv[d].key == NULL)
        break;
      if (n > 0 && n + 1 < cap)
        buf[n++] = '.';
      for (size_t i = 0; i < lv[d].key_len && n + 4 < cap; i++) {
        if (i == 40) {
          memcpy(buf + n, "...", 3);
          n += 3;
          break;
        }
        char c = lv[d].key[i];
        buf[n++] = (c >= 0x20 && c < 0x7f && c != '"' && c != '\\') ? c : '?';
      }
    } else {
      int w = snprintf(buf + n, cap - n, "[%" PRIu64 "]", lv[d].index);
      if (w < 0 || (size_t)w >= cap - n)
        break;
      n += (size_t)w;
    }
    buf[n] = '\0';
  }
  if (depth > KX_SCAN_DEPTH && n + 4 < cap) {
    memcpy(buf + n, "...", 4); /* "x[0][0]..." */
    n += 3;
  }
  if (n == 0)
    snprintf(buf, cap, "header");
}

static int string_error(const scan_level *lv, int depth, int key, size_t at, int nul,
                        kx_error *err) {
  char path[160];
  scan_path(path, sizeof path, lv, depth, key);
  if (nul)
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "%s: %s\\u0000 at byte %zu of the header (strings may not hold NUL)", path,
                   key ? "a key holds " : "", at);
  return kx_fail(err, KX_E_BAD_REQUEST, "%s: %snot valid UTF-8 at byte %zu of the header", path,
                 key ? "a key is " : "", at);
}

/* Scans text that cJSON has parsed (so strings close, escapes are complete, brackets
 * match). It also refuses what cJSON lets through but JSON forbids (bad_json): a control
 * character inside a string (JSON needs \uXXXX there), and one between tokens that is not
 * JSON whitespace (cJSON skips every byte up to 0x20). */
static int check_strings(const char *s, size_t len, kx_error *err) {
  scan_level lv[KX_SCAN_DEPTH];
  int depth = 0, want_key = 0;
  const uint8_t *u = (const uint8_t *)s;
  for (size_t i = 0; i < len; i++) {
    switch (s[i]) {
    case '{':
    case '[':
      if (depth < KX_SCAN_DEPTH)
        lv[depth] = (scan_level){.is_object = s[i] == '{'};
      depth++;
      want_key = s[i] == '{';
      break;
    case '}':
    case ']':
      depth--;
      want_key = 0;
      break;
    case ',':
      if (depth >= 1 && depth <= KX_SCAN_DEPTH) {
        want_key = lv[depth - 1].is_object;
        if (!want_key)
          lv[depth - 1].index++;
      }
      break;
    case '"': {
      int key = want_key;
      size_t start = ++i;
      while (i < len && s[i] != '"') {
        if (s[i] == '\\') {
          if (i + 5 < len && s[i + 1] == 'u' && memcmp(s + i + 2, "0000", 4) == 0)
            return string_error(lv, depth, key, i, 1, err);
          i += 2; /* the escaped character; \uXXXX's digits are ASCII and pass below */
        } else if (u[i] < 0x20) {
          char path[160];
          scan_path(path, sizeof path, lv, depth, key);
          return kx_fail(err, KX_E_BAD_JSON,
                         "%s: %sraw control character 0x%02x at byte %zu of the header (JSON "
                         "strings need \\u%04x)",
                         path, key ? "a key holds a " : "", (unsigned)u[i], i, (unsigned)u[i]);
        } else if (u[i] < 0x80) {
          i++;
        } else {
          size_t k = kx_utf8_seq_len(u + i, len - i);
          if (k == 0)
            return string_error(lv, depth, key, i, 0, err);
          i += k;
        }
      }
      if (key && depth >= 1 && depth <= KX_SCAN_DEPTH) {
        lv[depth - 1].key = s + start;
        lv[depth - 1].key_len = i - start;
      }
      want_key = 0;
      break;
    }
    default:
      if ((unsigned char)s[i] < 0x20 && s[i] != '\t' && s[i] != '\n' && s[i] != '\r')
        return kx_fail(err, KX_E_BAD_JSON,
                       "header: control character 0x%02x at byte %zu is not JSON whitespace",
                       (unsigned)(unsigned char)s[i], i);
      break;
    }
  }
  return 0;
}

/* ---- top-level fields ------------------------------------------------- */

static int parse_skeleton_name(const char *s, kx_skel_id *out) {
  for (int i = 0; i < KX_SKEL_COUNT; i++)
    if (strcmp(s, kx_skels[i].name) == 0) {
      *out = (kx_skel_id)i;
      return 0;
    }
  return -1;
}

static int contains_ci(const char *hay, const char *needle) {
  size_t n = strlen(needle);
  for (; *hay != '\0'; hay++)
    if (strncasecmp(hay, needle, n) == 0)
      return 1;
  return 0;
}

enum { FAM_NONE, FAM_SOMA, FAM_G1, FAM_SMPLX };

static const char *family_name(int fam) {
  return fam == FAM_SOMA ? "SOMA" : fam == FAM_G1 ? "G1" : fam == FAM_SMPLX ? "SMPLX" : "?";
}

static int skel_family(kx_skel_id id) {
  switch (id) {
  case KX_SKEL_SOMA30:
  case KX_SKEL_SOMA77:
    return FAM_SOMA;
  case KX_SKEL_G1SKEL34:
    return FAM_G1;
  case KX_SKEL_SMPLX22:
    return FAM_SMPLX;
  default:
    return FAM_NONE;
  }
}

static int parse_model(const char *model, int *fam, kx_error *err) {
  int soma = contains_ci(model, "SOMA"), g1 = contains_ci(model, "G1"),
      smplx = contains_ci(model, "SMPLX");
  if (soma + g1 + smplx == 0)
    return kx_fail(err, KX_E_UNKNOWN_SKELETON,
                   "model: \"%s\" names no known family (SOMA, G1, SMPLX)", q(model).s);
  if (soma + g1 + smplx > 1)
    return kx_fail(err, KX_E_UNKNOWN_SKELETON,
                   "model: \"%s\" names more than one family (SOMA, G1, SMPLX)", q(model).s);
  *fam = soma ? FAM_SOMA : g1 ? FAM_G1 : FAM_SMPLX;
  return 0;
}

static int parse_formats(const cJSON *root, kx_request *req, kx_error *err) {
  const cJSON *v = cJSON_GetObjectItemCaseSensitive(root, "formats");
  if (v == NULL)
    return 0;
  if (!cJSON_IsArray(v))
    return kx_fail(err, KX_E_BAD_REQUEST, "formats: must be an array of strings");
  if (v->child == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "formats: must not be empty");
  req->formats_given = 1;
  int i = 0;
  for (const cJSON *e = v->child; e != NULL; e = e->next, i++) {
    if (!cJSON_IsString(e) || e->valuestring == NULL)
      return kx_fail(err, KX_E_BAD_REQUEST, "formats[%d]: must be a string", i);
    const char *name = e->valuestring;
    /* A name this long is no format at all; the daemon's table judges the rest. */
    if (strlen(name) >= KX_FORMAT_NAME_MAX)
      return kx_fail(err, KX_E_UNSUPPORTED_FORMAT, "formats[%d]: unknown format \"%s\"", i,
                     q(name).s);
    int dup = 0;
    for (int k = 0; k < req->n_formats && !dup; k++)
      dup = strcmp(req->formats[k], name) == 0;
    if (dup)
      continue;
    if (req->n_formats == KX_MAX_FORMATS)
      return kx_fail(err, KX_E_BAD_REQUEST, "formats: more than %d distinct formats",
                     KX_MAX_FORMATS);
    strcpy(req->formats[req->n_formats++], name);
  }
  return 0;
}

static int parse_betas(const cJSON *root, kx_request *req, kx_error *err) {
  const cJSON *v = cJSON_GetObjectItemCaseSensitive(root, "betas");
  if (v == NULL)
    return 0;
  if (!cJSON_IsArray(v))
    return kx_fail(err, KX_E_BAD_REQUEST, "betas: must be an array of numbers");
  int n = cJSON_GetArraySize(v);
  if (n < 1 || n > KX_MAX_BETAS)
    return kx_fail(err, KX_E_BAD_REQUEST, "betas: must hold 1 to %d numbers, got %d",
                   KX_MAX_BETAS, n);
  int i = 0;
  for (const cJSON *e = v->child; e != NULL; e = e->next, i++) {
    if (!cJSON_IsNumber(e))
      return kx_fail(err, KX_E_BAD_REQUEST, "betas[%d]: must be a number", i);
    if (!isfinite(e->valuedouble) || fabs(e->valuedouble) > FLT_MAX)
      return kx_fail(err, KX_E_BAD_VALUES, "betas[%d]: %g is not a finite float32", i,
                     e->valuedouble);
    req->betas[i] = (float)e->valuedouble;
  }
  req->n_betas = n;
  return 0;
}

/* ---- arrays: descriptors ---------------------------------------------- */

static int valid_array_name(const char *s) {
  size_t n = strlen(s);
  if (n == 0 || n >= KX_NAME_MAX)
    return 0;
  for (size_t i = 0; i < n; i++)
    if (!isalnum((unsigned char)s[i]) && s[i] != '_' && s[i] != '.' && s[i] != '-')
      return 0;
  return 1;
}

static int parse_desc(const cJSON *e, kx_array_desc *a, kx_error *err) {
  static const char *const keys[] = {"dtype", "shape", "offset"};
  const char *nm = a->name;
  if (!cJSON_IsObject(e))
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be an object with dtype, shape, offset",
                   nm);
  char where[KX_NAME_MAX + 2];
  snprintf(where, sizeof where, "%s.", nm);
  if (check_unique(e, keys, 3, where, err) < 0)
    return -1;

  const cJSON *dt = cJSON_GetObjectItemCaseSensitive(e, "dtype");
  if (dt == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s.dtype: required", nm);
  if (!cJSON_IsString(dt) || dt->valuestring == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s.dtype: must be a string", nm);
  int found = 0;
  for (int k = 0; k < KX_DT_COUNT && !found; k++)
    if (strcmp(dt->valuestring, kx_dtype_names[k]) == 0) {
      a->dtype = (kx_dtype)k;
      found = 1;
    }
  if (!found)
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
  uint64_t nb = kx_dtype_size(a->dtype);
  int empty = 0;
  for (int k = 0; k < nd; k++)
    empty |= a->shape[k] == 0;
  if (empty) {
    nb = 0;
  } else {
    for (int k = 0; k < nd; k++)
      if (__builtin_mul_overflow(nb, a->shape[k], &nb))
        return kx_fail(err, KX_E_BAD_SHAPE, "%s: shape too large (byte size overflows)", nm);
  }
  a->nbytes = nb;
  return 0;
}

static int parse_arrays(const cJSON *root, kx_request *req, kx_error *err) {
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
    if (!valid_array_name(name))
      return kx_fail(err, KX_E_BAD_REQUEST,
                     "arrays: name \"%s\" must be 1 to %d characters of A-Z a-z 0-9 _ . -",
                     q(name).s, KX_NAME_MAX - 1);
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
static int check_layout(const kx_request *req, uint64_t payload_len, kx_error *err) {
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
                     "%s: bytes [%" PRIu64 ", %" PRIu64 ") outside payload of %" PRIu64
                     " bytes",
                     a->name, a->offset, end, payload_len);
  }
  /* Pairwise overlap of non-empty byte ranges (n <= 32); all ends fit, checked above. */
  for (int i = 0; i < req->n_arrays; i++)
    for (int j = i + 1; j < req->n_arrays; j++) {
      const kx_array_desc *a = &req->arrays[i], *b = &req->arrays[j];
      if (a->nbytes == 0 || b->nbytes == 0)
        continue;
      if (a->offset < b->offset + b->nbytes && b->offset < a->offset + a->nbytes)
        return kx_fail(err, KX_E_BAD_REQUEST,
                       "%s: bytes [%" PRIu64 ", %" PRIu64 ") overlap %s: bytes [%" PRIu64
                       ", %" PRIu64 ")",
                       b->name, b->offset, b->offset + b->nbytes, a->name, a->offset,
                       a->offset + a->nbytes);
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
    if (k->rest[i] != KX_J && a->shape[lead + i] != (uint64_t)k->rest[i])
      return 0;
  return 1;
}

static int shape_error(const kx_array_desc *a, const kx_known_array *k, int batched,
                       int decided, uint32_t J, kx_error *err) {
  char got[160], p1[64], p2[64];
  shape_str(got, sizeof got, a->shape, a->ndim);
  pattern_str(p1, sizeof p1, k, batched, J);
  if (decided)
    return kx_fail(err, KX_E_BAD_SHAPE, "%s: expected %s, got %s", a->name, p1, got);
  pattern_str(p2, sizeof p2, k, !batched, J);
  return kx_fail(err, KX_E_BAD_SHAPE, "%s: expected %s or %s, got %s", a->name, p1, p2, got);
}

static int check_shapes(kx_request *req, int have_skel, kx_error *err) {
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
                       a->name, aj, shape_str(got, sizeof got, a->shape, a->ndim), jref->name,
                       J);
      }
      return shape_error(a, k, batched, 1, J, err);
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

/* ---- export ------------------------------------------------------------ */

static int parse_export(const cJSON *root, uint64_t payload_len, kx_request *req,
                        kx_error *err) {
  char buf[KX_STEM_MAX];
  int have_skel = 0, fam = FAM_NONE, rc;

  if ((rc = get_string(root, "skeleton", buf, sizeof buf, KX_E_UNKNOWN_SKELETON, err)) < 0)
    return -1;
  if (rc > 0) {
    if (parse_skeleton_name(buf, &req->skeleton) < 0)
      return kx_fail(err, KX_E_UNKNOWN_SKELETON,
                     "skeleton: unknown skeleton \"%s\" (somaskel30, somaskel77, g1skel34, "
                     "smplx22)",
                     q(buf).s);
    have_skel = 1;
  }
  if ((rc = get_string(root, "model", buf, sizeof buf, KX_E_UNKNOWN_SKELETON, err)) < 0)
    return -1;
  if (rc > 0) {
    if (parse_model(buf, &fam, err) < 0)
      return -1;
    if (have_skel && skel_family(req->skeleton) != fam)
      return kx_fail(err, KX_E_BAD_REQUEST,
                     "model: \"%s\" (%s) disagrees with skeleton \"%s\"", q(buf).s,
                     family_name(fam), kx_skel_name(req->skeleton));
    if (!have_skel && fam != FAM_SOMA) {
      req->skeleton = fam == FAM_G1 ? KX_SKEL_G1SKEL34 : KX_SKEL_SMPLX22;
      have_skel = 1;
    }
  }
  if (!have_skel && fam == FAM_NONE)
    return kx_fail(err, KX_E_BAD_REQUEST, "skeleton: required (or model)");

  const cJSON *fps = cJSON_GetObjectItemCaseSensitive(root, "fps");
  if (fps != NULL) {
    if (!cJSON_IsNumber(fps))
      return kx_fail(err, KX_E_BAD_REQUEST, "fps: must be a number");
    double f = fps->valuedouble;
    if (!isfinite(f) || !(f >= KX_FPS_MIN) || f > KX_FPS_MAX)
      return kx_fail(err, KX_E_BAD_REQUEST, "fps: must be >= %g and <= %g, got %g", KX_FPS_MIN,
                     KX_FPS_MAX, f);
    req->fps = f;
  }

  /* Path rules proper are paths.c's; an empty or over-long stem is a bad path already. */
  if ((rc = get_string(root, "output", req->output, sizeof req->output, KX_E_BAD_PATH, err)) < 0)
    return -1;
  if (rc == 0)
    return kx_fail(err, KX_E_BAD_REQUEST, "output: required");
  if (req->output[0] == '\0')
    return kx_fail(err, KX_E_BAD_PATH, "output: must not be empty");

  if (parse_formats(root, req, err) < 0)
    return -1;
  if (get_bool(root, "overwrite", &req->overwrite, err) < 0 ||
      get_bool(root, "compress", &req->compress, err) < 0 ||
      get_bool(root, "csv_header", &req->csv_header, err) < 0 ||
      get_bool(root, "amass_z_up", &req->amass_z_up, err) < 0)
    return -1;

  if ((rc = get_string(root, "g1_projection", buf, sizeof buf, KX_E_BAD_REQUEST, err)) < 0)
    return -1;
  if (rc > 0) {
    if (strcmp(buf, "exact") == 0)
      req->g1_projection_exact = 1;
    else if (strcmp(buf, "kimodo") != 0)
      return kx_fail(err, KX_E_BAD_REQUEST,
                     "g1_projection: must be \"kimodo\" or \"exact\", got \"%s\"", q(buf).s);
  }
  if (parse_betas(root, req, err) < 0)
    return -1;

  if (parse_arrays(root, req, err) < 0)
    return -1;
  if (kx_request_array(req, "local_rot_mats") == NULL &&
      kx_request_array(req, "global_rot_mats") == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "arrays: local_rot_mats or global_rot_mats is required");
  if (check_shapes(req, have_skel, err) < 0)
    return -1;
  return check_layout(req, payload_len, err);
}

/* ---- entry point ------------------------------------------------------ */

int kx_request_parse(const char *json, size_t json_len, uint64_t payload_len, kx_request *req,
                     kx_error *err) {
  memset(req, 0, sizeof *req);
  req->fps = 30.0;
  req->amass_z_up = 1;
  req->skeleton = KX_SKEL_COUNT; /* resolved for export only */

  if (json == NULL)
    return kx_fail(err, KX_E_BAD_JSON, "header: missing");
  const char *nul = memchr(json, '\0', json_len);
  if (nul != NULL)
    return kx_fail(err, KX_E_BAD_JSON, "header: NUL byte at offset %td", nul - json);
  const char *end = NULL;
  cJSON *root = cJSON_ParseWithLengthOpts(json, json_len, &end, 0);
  if (root == NULL)
    return kx_fail(err, KX_E_BAD_JSON, "header: not valid JSON (error near byte %td)",
                   end ? end - json : (ptrdiff_t)0);
  /* Exactly json_len bytes: only whitespace may follow the value. */
  while (end < json + json_len && (*end == ' ' || *end == '\t' || *end == '\n' || *end == '\r'))
    end++;
  int rc = -1;
  if (end != json + json_len) {
    kx_fail(err, KX_E_BAD_JSON, "header: trailing data after the JSON value at byte %td",
            end - json);
    goto out;
  }
  if (check_strings(json, json_len, err) < 0)
    goto out;
  if (!cJSON_IsObject(root)) {
    kx_fail(err, KX_E_BAD_REQUEST, "header: must be a JSON object");
    goto out;
  }
  if (check_unique(root, kx_top_keys, (int)(sizeof kx_top_keys / sizeof kx_top_keys[0]), "",
                   err) < 0)
    goto out;

  /* id first, so even a rejected request's reply can echo it. */
  if (get_string(root, "id", req->id, sizeof req->id, KX_E_BAD_REQUEST, err) < 0)
    goto out;
  req->has_id = cJSON_GetObjectItemCaseSensitive(root, "id") != NULL;
  int t = get_string(root, "token", req->token, sizeof req->token, KX_E_BAD_REQUEST, err);
  if (t < 0)
    goto out;
  req->has_token = t;

  const cJSON *op = cJSON_GetObjectItemCaseSensitive(root, "op");
  if (op == NULL) {
    kx_fail(err, KX_E_BAD_REQUEST, "op: required");
    goto out;
  }
  if (!cJSON_IsString(op) || op->valuestring == NULL) {
    kx_fail(err, KX_E_BAD_REQUEST, "op: must be a string");
    goto out;
  }
  if (strcmp(op->valuestring, "export") == 0) {
    req->op = KX_OP_EXPORT;
    rc = parse_export(root, payload_len, req, err);
  } else if (strcmp(op->valuestring, "ping") == 0) {
    req->op = KX_OP_PING;
    rc = 0;
  } else if (strcmp(op->valuestring, "stats") == 0) {
    req->op = KX_OP_STATS;
    rc = 0;
  } else {
    kx_fail(err, KX_E_UNKNOWN_OP, "op: unknown op \"%s\" (export, ping, stats)",
            q(op->valuestring).s);
  }
out:
  cJSON_Delete(root);
  return rc;
}
