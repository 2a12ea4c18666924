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

#include "request_parts.h"
#include "motion/resample.h"

#define KX_RESAMPLE_MAX_UP 8 /* resample_fps / fps at most */

#define q(x) kx_quote(x)

/* Keys read at the top level besides the two tables' options; each may appear once
 * (cJSON keeps duplicates and would silently use the first, while another parser might
 * use the last). */
static const char *const kx_top_keys[] = {"op",    "id",     "token",   "skeleton",
                                          "model", "output", "formats", "arrays"};

/* Optional string field copied into out[cap]. Returns 1 when present, 0 absent, -1 error.
 * code_long is the code for a value that does not fit. */
static int get_string(const cJSON *obj, const char *key, char *out, size_t cap, kx_code code_long,
                      kx_error *err) {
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

/* Every request option of the table (reqopts.h), by its type's JSON form; the table's
 * rules judge the values. */
static int parse_reqopts(const cJSON *root, kx_reqopts *o, kx_error *err) {
  for (int i = 0; i < kx_reqopt_count(); i++) {
    const kx_reqopt_desc *d = kx_reqopt_at(i);
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(root, d->name);
    if (v == NULL)
      continue;
    int rc;
    if (d->type == KX_REQOPT_BOOL) {
      if (!cJSON_IsBool(v))
        return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be true or false", d->name);
      rc = kx_reqopt_set_bool(o, i, cJSON_IsTrue(v), err);
    } else {
      if (!cJSON_IsNumber(v))
        return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be a number", d->name);
      rc = kx_reqopt_set_number(o, i, v->valuedouble, err);
    }
    if (rc < 0)
      return -1;
  }
  return 0;
}

/* ---- top-level fields ------------------------------------------------- */

static int parse_skeleton_name(const char *s, kx_skel_id *out) {
  *out = kx_skel_from_name(s);
  return *out == KX_SKEL_COUNT ? -1 : 0;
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

/* The names of "formats" as sent, deduplicated (their order kept), into names[]; *n is
 * -1 when the key is absent (the skeleton's defaults). */
typedef struct format_names {
  int n;
  char v[KX_MAX_FORMATS][KX_FORMAT_NAME_MAX];
} format_names;

static int parse_formats(const cJSON *root, format_names *names, kx_error *err) {
  names->n = -1;
  const cJSON *v = cJSON_GetObjectItemCaseSensitive(root, "formats");
  if (v == NULL)
    return 0;
  if (!cJSON_IsArray(v))
    return kx_fail(err, KX_E_BAD_REQUEST, "formats: must be an array of strings");
  if (v->child == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "formats: must not be empty");
  names->n = 0;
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
    for (int k = 0; k < names->n && !dup; k++) dup = strcmp(names->v[k], name) == 0;
    if (dup)
      continue;
    if (names->n == KX_MAX_FORMATS)
      return kx_fail(err, KX_E_BAD_REQUEST, "formats: more than %d distinct formats",
                     KX_MAX_FORMATS);
    strcpy(names->v[names->n++], name);
  }
  return 0;
}

/* The names to their rows in the format table, for the skeleton the arrays settled. */
static int resolve_formats(const format_names *names, kx_request *req, kx_error *err) {
  const char *list[KX_MAX_FORMATS];
  for (int i = 0; i < names->n; i++) list[i] = names->v[i];
  req->formats_given = names->n >= 0;
  return kx_formats_resolve(req->skeleton, req->formats_given, list, names->n > 0 ? names->n : 0,
                            req->formats, &req->n_formats, err);
}

/* Every format option of the table, by its type's JSON form; the table's rules judge the
 * values (kx_options_set_*). */
static int parse_option(const cJSON *root, const kx_option_desc *d, kx_option_set *set,
                        kx_error *err) {
  const cJSON *v = cJSON_GetObjectItemCaseSensitive(root, d->name);
  if (v == NULL)
    return 0;
  switch (d->type) {
  case KX_OPT_BOOL:
    if (!cJSON_IsBool(v))
      return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be true or false", d->name);
    return kx_options_set_bool(set, d->name, cJSON_IsTrue(v), err);
  case KX_OPT_CHOICE:
    if (!cJSON_IsString(v) || v->valuestring == NULL)
      return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be a string", d->name);
    return kx_options_set_choice(set, d->name, v->valuestring, err);
  case KX_OPT_FLOATS: {
    if (!cJSON_IsArray(v))
      return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be an array of numbers", d->name);
    int n = cJSON_GetArraySize(v);
    if (n < 1 || n > d->max_count)
      return kx_fail(err, KX_E_BAD_REQUEST, "%s: must hold 1 to %d numbers, got %d", d->name,
                     d->max_count, n);
    double vals[KX_OPT_FLOATS_MAX];
    int i = 0;
    for (const cJSON *e = v->child; e != NULL && i < KX_OPT_FLOATS_MAX; e = e->next, i++) {
      if (!cJSON_IsNumber(e)) {
        /* the values before it are judged first, as they come */
        if (i > 0 && kx_options_set_floats(set, d->name, vals, i, err) < 0)
          return -1;
        return kx_fail(err, KX_E_BAD_REQUEST, "%s[%d]: must be a number", d->name, i);
      }
      vals[i] = e->valuedouble;
    }
    return kx_options_set_floats(set, d->name, vals, i, err);
  }
  case KX_OPT_RATE:
    if (!cJSON_IsNumber(v))
      return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be a number", d->name);
    return kx_options_set_rate(set, d->name, v->valuedouble, err);
  }
  return kx_fail(err, KX_E_INTERNAL, "%s: unknown option type", d->name);
}

static int parse_options(const cJSON *root, kx_request *req, kx_error *err) {
  for (int i = 0; i < kx_option_count(); i++)
    if (parse_option(root, kx_option_at(i), &req->options, err) < 0)
      return -1;
  return 0;
}

/* The tracker's output frames are bounded by the motion's (its exporter refuses the same):
 * judged here so that such a request is refused before its payload is read. */
static int check_tracker_fps(const kx_request *req, kx_error *err) {
  const double rate = req->reqopts.resample_fps > 0 ? req->reqopts.resample_fps : req->reqopts.fps;
  const double fps = kx_options_rate(&req->options, "tracker_fps");
  for (int i = 0; i < req->n_formats; i++)
    if (strcmp(req->formats[i]->name, "tracker") == 0 && fps > KX_RESAMPLE_MAX_RATIO * rate)
      return kx_fail(err, KX_E_BAD_REQUEST,
                     "tracker_fps: %g Hz is more than %d times the motion's %g Hz", fps,
                     KX_RESAMPLE_MAX_RATIO, rate);
  return 0;
}

/* ---- export ------------------------------------------------------------ */

/* An export's keys: the protocol's own and both tables' options. A key this daemon does
 * not know (a newer client's, a typo) is refused rather than left at its default. */
static int check_export_keys(const cJSON *root, kx_error *err) {
  const char *known[KX_REQUEST_MAX_KEYS];
  int n = 0;
  for (size_t i = 0; i < sizeof kx_top_keys / sizeof kx_top_keys[0]; i++)
    known[n++] = kx_top_keys[i];
  for (int i = 0; i < kx_reqopt_count() && n < KX_REQUEST_MAX_KEYS; i++)
    known[n++] = kx_reqopt_at(i)->name;
  for (int i = 0; i < kx_option_count() && n < KX_REQUEST_MAX_KEYS; i++)
    known[n++] = kx_option_at(i)->name;
  return kx_request_check_known(root, known, n, err);
}

static int parse_export(const cJSON *root, uint64_t payload_len, kx_request *req, kx_error *err) {
  char buf[KX_STEM_MAX];
  int have_skel = 0, fam = FAM_NONE, rc;
  format_names names;

  if (check_export_keys(root, err) < 0)
    return -1;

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
      return kx_fail(err, KX_E_BAD_REQUEST, "model: \"%s\" (%s) disagrees with skeleton \"%s\"",
                     q(buf).s, family_name(fam), kx_skel_name(req->skeleton));
    if (!have_skel && fam != FAM_SOMA) {
      req->skeleton = fam == FAM_G1 ? KX_SKEL_G1SKEL34 : KX_SKEL_SMPLX22;
      have_skel = 1;
    }
  }
  if (!have_skel && fam == FAM_NONE)
    return kx_fail(err, KX_E_BAD_REQUEST, "skeleton: required (or model)");

  const kx_reqopts *ro = &req->reqopts;
  if (parse_reqopts(root, &req->reqopts, err) < 0)
    return -1;
  /* the resampled frames are bounded by the payload's: a 1-frame request cannot ask for
   * a million */
  if (ro->resample_fps > KX_RESAMPLE_MAX_UP * ro->fps)
    return kx_fail(err, KX_E_BAD_REQUEST, "resample_fps: %g is more than %d times fps (%g)",
                   ro->resample_fps, KX_RESAMPLE_MAX_UP, ro->fps);

  /* Path rules proper are job/naming.c's; an empty or over-long stem is a bad path already. */
  if ((rc = get_string(root, "output", req->output, sizeof req->output, KX_E_BAD_PATH, err)) < 0)
    return -1;
  if (rc == 0)
    return kx_fail(err, KX_E_BAD_REQUEST, "output: required");
  if (req->output[0] == '\0')
    return kx_fail(err, KX_E_BAD_PATH, "output: must not be empty");

  if (parse_formats(root, &names, err) < 0)
    return -1;

  if (parse_options(root, req, err) < 0)
    return -1;

  if (kx_request_parse_arrays(root, req, err) < 0)
    return -1;
  if (ro->resample_fps > 0) {
    const int T2 = kx_resample_frames((int)req->T, ro->fps, ro->resample_fps);
    if (T2 > KX_RESAMPLE_MAX_FRAMES)
      return kx_fail(err, KX_E_BAD_REQUEST,
                     "resample_fps: %g from %g Hz gives %d frames, at most %d", ro->resample_fps,
                     ro->fps, T2, KX_RESAMPLE_MAX_FRAMES);
  }
  if (kx_request_array(req, "local_rot_mats") == NULL &&
      kx_request_array(req, "global_rot_mats") == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "arrays: local_rot_mats or global_rot_mats is required");
  if (kx_request_check_shapes(req, have_skel, err) < 0 ||
      kx_request_check_layout(req, payload_len, err) < 0)
    return -1;
  /* last, once the arrays have settled a SOMA model's skeleton */
  if (resolve_formats(&names, req, err) < 0)
    return -1;
  return check_tracker_fps(req, err);
}

/* ---- entry point ------------------------------------------------------ */

int kx_request_parse(const char *json, size_t json_len, uint64_t payload_len, kx_request *req,
                     kx_error *err) {
  memset(req, 0, sizeof *req);
  kx_reqopts_init(&req->reqopts);
  kx_options_init(&req->options);
  req->skeleton = KX_SKEL_COUNT; /* resolved for export only */

  if (json == NULL)
    return kx_fail(err, KX_E_BAD_JSON, "header: missing");
  const char *nul = memchr(json, '\0', json_len);
  if (nul != NULL)
    return kx_fail(err, KX_E_BAD_JSON, "header: NUL byte at offset %td", nul - json);
  /* cJSON skips a byte order mark, but the header is exactly one JSON value */
  if (json_len >= 3 && memcmp(json, "\xef\xbb\xbf", 3) == 0)
    return kx_fail(err, KX_E_BAD_JSON, "header: starts with a UTF-8 byte order mark (EF BB BF)");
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
  if (kx_request_check_strings(json, json_len, err) < 0)
    goto out;
  if (!cJSON_IsObject(root)) {
    kx_fail(err, KX_E_BAD_REQUEST, "header: must be a JSON object");
    goto out;
  }
  if (kx_request_check_unique(root, kx_top_keys, (int)(sizeof kx_top_keys / sizeof kx_top_keys[0]),
                              "", err) < 0)
    goto out;
  for (int i = 0; i < kx_reqopt_count(); i++) { /* the two tables' options are keys too */
    const char *name = kx_reqopt_at(i)->name;
    if (kx_request_check_unique(root, &name, 1, "", err) < 0)
      goto out;
  }
  for (int i = 0; i < kx_option_count(); i++) {
    const char *name = kx_option_at(i)->name;
    if (kx_request_check_unique(root, &name, 1, "", err) < 0)
      goto out;
  }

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
  req->op_known = 1;
  if (strcmp(op->valuestring, "export") == 0) {
    req->op = KX_OP_EXPORT;
    rc = parse_export(root, payload_len, req, err);
  } else if (strcmp(op->valuestring, "ping") == 0) {
    req->op = KX_OP_PING;
    req->describe = cJSON_IsTrue(cJSON_GetObjectItemCaseSensitive(root, "describe"));
    rc = 0;
  } else if (strcmp(op->valuestring, "stats") == 0) {
    req->op = KX_OP_STATS;
    req->prometheus = cJSON_IsTrue(cJSON_GetObjectItemCaseSensitive(root, "prometheus"));
    rc = 0;
  } else {
    req->op_known = 0;
    kx_fail(err, KX_E_UNKNOWN_OP, "op: unknown op \"%s\" (export, ping, stats)",
            q(op->valuestring).s);
  }
out:
  cJSON_Delete(root);
  return rc;
}
