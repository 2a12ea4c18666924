/* Format-table options as flags (format_flags.h). */
#include "format_flags.h"

#include <string.h>

#include "common/kx_rates.h"

static char flag_names[KX_MAX_OPTIONS][2][64]; /* "csv-header", "no-csv-header" */
static char request_flag_names[KX_REQOPT_MAX][2][64];

/* "no-csv-header" from "csv_header" */
static void dashed(const char *name, int negated, char *buf, size_t cap) {
  snprintf(buf, cap, "%s%s", negated ? "no-" : "", name);
  for (char *p = buf; *p; p++)
    if (*p == '_')
      *p = '-';
}

static void flag_name(int idx, int negated, char *buf, size_t cap) {
  dashed(kx_option_at(idx)->name, negated, buf, cap);
}

static int has_value(int idx) { return kx_option_at(idx)->type != KX_OPT_BOOL; }

int kx_format_flag_set(kx_option_set *set, int idx, int negated, const char *value, kx_error *err) {
  const kx_option_desc *d = kx_option_at(idx);
  char flag[64];
  flag_name(idx, negated, flag, sizeof flag);
  if (d->type == KX_OPT_BOOL)
    return kx_options_set_bool(set, d->name, !negated, err);
  if (value == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "--%s: expected a value", flag);
  if (kx_options_set_text(set, d->name, value, err) == 0)
    return 0;
  char msg[sizeof err->message];
  snprintf(msg, sizeof msg, "%s", err->message);
  return kx_fail(err, err->code, "--%s: %s", flag, msg);
}

static int skipped(const char *name, const struct option *skip) {
  for (; skip && skip->name; skip++)
    if (strcmp(skip->name, name) == 0)
      return 1;
  return 0;
}

int kx_format_flags_longopts(struct option *out, int cap, int base, const struct option *skip) {
  int n = 0;
  for (int i = 0; i < kx_option_count(); i++)
    for (int neg = 0; neg <= (kx_option_at(i)->type == KX_OPT_BOOL); neg++) {
      char *name = flag_names[i][neg];
      flag_name(i, neg, name, sizeof flag_names[i][neg]);
      if (skipped(name, skip) || n == cap)
        continue;
      out[n++] = (struct option){name, has_value(i) ? required_argument : no_argument, NULL,
                                 base + 2 * i + neg};
    }
  return n;
}

static int options_to_json(const kx_option_set *set, cJSON *obj) {
  for (int i = 0; i < kx_option_count(); i++) {
    const kx_option_desc *d = kx_option_at(i);
    if (!set->v[i].set)
      continue;
    cJSON *v = NULL;
    if (d->type == KX_OPT_BOOL) {
      v = cJSON_CreateBool(kx_options_bool(set, d->name));
    } else if (d->type == KX_OPT_CHOICE) {
      v = cJSON_CreateString(d->choices[kx_options_choice(set, d->name)]);
    } else if (d->type == KX_OPT_RATE) {
      v = cJSON_CreateNumber(kx_options_rate(set, d->name));
    } else {
      int n;
      const float *f = kx_options_floats(set, d->name, &n);
      v = cJSON_CreateFloatArray(f, n);
    }
    if (v == NULL || !cJSON_AddItemToObject(obj, d->name, v)) {
      cJSON_Delete(v);
      return -1;
    }
  }
  return 0;
}

static int reqopts_to_json(const kx_reqopts *ro, cJSON *obj) {
  for (int i = 0; i < kx_reqopt_count(); i++) {
    const kx_reqopt_desc *d = kx_reqopt_at(i);
    if (!kx_reqopt_given(ro, i))
      continue;
    cJSON *v = d->type == KX_REQOPT_BOOL ? cJSON_CreateBool(kx_reqopt_bool(ro, i))
                                         : cJSON_CreateNumber(kx_reqopt_number(ro, i));
    if (v == NULL || !cJSON_AddItemToObject(obj, d->name, v)) {
      cJSON_Delete(v);
      return -1;
    }
  }
  return 0;
}

char *kx_format_flags_extra_json(const kx_option_set *set, const kx_reqopts *ro) {
  cJSON *extra = cJSON_CreateObject();
  char *text = NULL;
  if (extra && options_to_json(set, extra) == 0 && reqopts_to_json(ro, extra) == 0)
    text = cJSON_PrintUnformatted(extra);
  cJSON_Delete(extra);
  return text;
}

void kx_format_flags_usage(FILE *f) {
  fputs("format options (from the format table; see PROTOCOL.md section 5):\n", f);
  for (int i = 0; i < kx_option_count(); i++) {
    const kx_option_desc *d = kx_option_at(i);
    char name[64], arg[96] = "";
    flag_name(i, 0, name, sizeof name);
    if (d->type == KX_OPT_BOOL)
      snprintf(arg, sizeof arg, "  (--no-%s: false)", name);
    else if (d->type == KX_OPT_CHOICE)
      kx_option_choices_text(d, arg, sizeof arg);
    else if (d->type == KX_OPT_RATE)
      snprintf(arg, sizeof arg, "HZ (%g to %g; default %d)", KX_FPS_MIN, KX_FPS_MAX, d->def);
    else
      snprintf(arg, sizeof arg, "N,N,...");
    fprintf(f, "  --%s %s\n        %s\n", name, arg, d->doc);
  }
}

void kx_request_flags_usage(FILE *f, unsigned front, const kx_reqopts *defaults) {
  fputs("request options (from the request-option table; see PROTOCOL.md section 4.2):\n", f);
  for (int i = 0; i < kx_reqopt_count(); i++) {
    const kx_reqopt_desc *d = kx_reqopt_at(i);
    if (!(d->fronts & front))
      continue;
    char name[64], arg[96];
    dashed(d->name, 0, name, sizeof name);
    if (d->type == KX_REQOPT_BOOL)
      snprintf(arg, sizeof arg, " (--no-%s: false; default %s)", name,
               kx_reqopt_bool(defaults, i) ? "true" : "false");
    else if (kx_reqopt_number(defaults, i) > 0)
      snprintf(arg, sizeof arg, " %s (%g to %g; default %g)", d->arg, d->min, d->max,
               kx_reqopt_number(defaults, i));
    else
      snprintf(arg, sizeof arg, " %s (%g to %g)", d->arg, d->min, d->max);
    fprintf(f, "  --%s%s\n        %s\n", name, arg, d->help);
  }
}

int kx_format_list_split(char *s, const char *flag, const char **list, int cap, kx_error *err) {
  int n = 0;
  if (s[0] == '\0')
    return 0;
  for (char *tok = s;; n++) {
    char *comma = strchr(tok, ',');
    if (comma != NULL)
      *comma = '\0';
    if (tok[0] == '\0')
      return kx_fail(err, KX_E_BAD_REQUEST, "%s: empty entry in the list", flag);
    if (n == cap)
      return kx_fail(err, KX_E_BAD_REQUEST, "%s: more than %d entries", flag, cap);
    list[n] = tok;
    if (comma == NULL)
      return n + 1;
    tok = comma + 1;
  }
}

/* The request options of `front` (their rows say which commands take them). */
static int request_longopts(struct option *out, unsigned front, const struct option *skip) {
  int n = 0;
  for (int i = 0; i < kx_reqopt_count(); i++) {
    const kx_reqopt_desc *d = kx_reqopt_at(i);
    for (int neg = 0; (d->fronts & front) && neg <= (d->type == KX_REQOPT_BOOL); neg++) {
      char *name = request_flag_names[i][neg];
      dashed(d->name, neg, name, sizeof request_flag_names[i][neg]);
      if (!skipped(name, skip))
        out[n++] = (struct option){name,
                                   d->type == KX_REQOPT_BOOL ? no_argument : required_argument,
                                   NULL, KX_FLAG_REQUEST + 2 * i + neg};
    }
  }
  return n;
}

void kx_flags_longopts(const struct option *fixed, unsigned front, struct option *out) {
  int n = 0;
  while (fixed[n].name != NULL) out[n] = fixed[n], n++;
  n += request_longopts(out + n, front, fixed);
  n += kx_format_flags_longopts(out + n, 2 * KX_MAX_OPTIONS, KX_FLAG_FORMAT, fixed);
  n += kx_import_flags_longopts(out + n, 8, KX_FLAG_IMPORT);
  out[n] = (struct option){NULL, 0, NULL, 0};
}

/* Sets request option i from its flag; errors name the flag ("--fps: fps: must be ..."). */
static int request_flag_set(kx_reqopts *ro, int i, int negated, const char *value, kx_error *err) {
  const kx_reqopt_desc *d = kx_reqopt_at(i);
  if (d == NULL)
    return kx_fail(err, KX_E_INTERNAL, "no request option %d", i);
  if (d->type == KX_REQOPT_BOOL)
    return kx_reqopt_set_bool(ro, i, !negated, err);
  if (kx_reqopt_set_text(ro, i, value ? value : "", err) == 0)
    return 0;
  char flag[64], msg[sizeof err->message];
  dashed(d->name, 0, flag, sizeof flag);
  snprintf(msg, sizeof msg, "%s", err->message);
  return kx_fail(err, err->code, "--%s: %s", flag, msg);
}

int kx_flags_take(int ch, const char *optarg, kx_reqopts *ro, kx_option_set *opts,
                  kx_import_options *io, kx_error *err) {
  if (ch >= KX_FLAG_REQUEST && ch < KX_FLAG_IMPORT) {
    int i = (ch - KX_FLAG_REQUEST) / 2;
    return request_flag_set(ro, i, (ch - KX_FLAG_REQUEST) % 2, optarg, err) < 0 ? -1 : 1;
  }
  if (ch >= KX_FLAG_IMPORT && ch < KX_FLAG_FORMAT)
    return kx_import_flag_set(io, ch - KX_FLAG_IMPORT, optarg, err) < 0 ? -1 : 1;
  if (ch >= KX_FLAG_FORMAT) {
    int k = (ch - KX_FLAG_FORMAT) / 2;
    return kx_format_flag_set(opts, k, (ch - KX_FLAG_FORMAT) % 2, optarg, err) < 0 ? -1 : 1;
  }
  return 0;
}

void kx_flags_getopt_error(int ch, char **argv, char *msg, size_t cap) {
  /* optopt names a short option; a long one is the last word looked at */
  char name[256];
  if (optopt != 0 && optopt < 256)
    snprintf(name, sizeof name, "-%c", optopt);
  else
    snprintf(name, sizeof name, "%s", argv[optind - 1]);
  if (ch == ':')
    snprintf(msg, cap, "option '%s' needs a value", name);
  else
    snprintf(msg, cap, "unknown option '%s'", name);
}
