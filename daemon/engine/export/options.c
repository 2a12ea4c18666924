/* Generic format options over the option table; see options.h. */
#include "export/options.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "export/option_table.h"
#include "common/kx_dtype.h"
#include "common/kx_rates.h"

/* The distinct options, from the option table. */
static int collect(const kx_option_desc **out) {
  int n = 0;
  while (kx_option_table[n] != NULL) {
    if (n == KX_MAX_OPTIONS)
      abort(); /* raise KX_MAX_OPTIONS with the table */
    out[n] = kx_option_table[n];
    n++;
  }
  return n;
}

int kx_option_count(void) {
  const kx_option_desc *all[KX_MAX_OPTIONS];
  return collect(all);
}

const kx_option_desc *kx_option_at(int i) {
  const kx_option_desc *all[KX_MAX_OPTIONS];
  int n = collect(all);
  return i >= 0 && i < n ? all[i] : NULL;
}

int kx_option_index(const char *name) {
  const kx_option_desc *all[KX_MAX_OPTIONS];
  int n = collect(all);
  for (int i = 0; name != NULL && i < n; i++)
    if (strcmp(all[i]->name, name) == 0)
      return i;
  return -1;
}

void kx_options_init(kx_option_set *s) { memset(s, 0, sizeof *s); }

/* The option's value slot, checked against its type; NULL with internal in *err. */
static kx_option_value *slot(kx_option_set *s, const char *name, kx_opt_type type,
                             const kx_option_desc **d, kx_error *err) {
  int i = kx_option_index(name);
  *d = kx_option_at(i);
  if (*d == NULL || (*d)->type != type) {
    kx_fail(err, KX_E_INTERNAL, "%s: not a format option of this type", name);
    return NULL;
  }
  return &s->v[i];
}

int kx_options_set_bool(kx_option_set *s, const char *name, int v, kx_error *err) {
  const kx_option_desc *d;
  kx_option_value *o = slot(s, name, KX_OPT_BOOL, &d, err);
  if (!o)
    return -1;
  o->set = 1;
  o->i = v ? 1 : 0;
  return 0;
}

void kx_option_choices_text(const kx_option_desc *d, char *buf, size_t cap) {
  size_t len = 0;
  buf[0] = '\0';
  for (int k = 0; d->choices && d->choices[k] && len < cap; k++) {
    const char *sep = k == 0 ? "" : d->choices[k + 1] ? ", " : " or ";
    int n = snprintf(buf + len, cap - len, "%s\"%s\"", sep, d->choices[k]);
    if (n < 0)
      break;
    len += (size_t)n;
  }
}

int kx_options_set_choice(kx_option_set *s, const char *name, const char *v, kx_error *err) {
  const kx_option_desc *d;
  kx_option_value *o = slot(s, name, KX_OPT_CHOICE, &d, err);
  if (!o)
    return -1;
  for (int k = 0; d->choices[k]; k++)
    if (strcmp(d->choices[k], v) == 0) {
      o->set = 1;
      o->i = k;
      return 0;
    }
  char list[160];
  kx_option_choices_text(d, list, sizeof list);
  return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be %s, got \"%s\"", name, list, kx_quote(v).s);
}

int kx_options_set_floats(kx_option_set *s, const char *name, const double *v, int n,
                          kx_error *err) {
  const kx_option_desc *d;
  kx_option_value *o = slot(s, name, KX_OPT_FLOATS, &d, err);
  if (!o)
    return -1;
  if (n < 1 || n > d->max_count)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: must hold 1 to %d numbers, got %d", name,
                   d->max_count, n);
  for (int i = 0; i < n; i++)
    if (!isfinite(v[i]) || fabs(v[i]) >= KX_F32_ROUNDS_TO_INF)
      return kx_fail(err, KX_E_BAD_VALUES, "%s[%d]: %g is not a finite float32", name, i, v[i]);
  int old = o->set ? o->n : 0; /* given again: its old values make room */
  if (s->n_floats - old + n > KX_OPT_FLOATS_MAX)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: more than %d numbers in all options", name,
                   KX_OPT_FLOATS_MAX);
  if (old > 0) { /* close the gap, moving the values of the options stored after it */
    memmove(s->floats + o->off, s->floats + o->off + old,
            (size_t)(s->n_floats - o->off - old) * sizeof(float));
    for (int i = 0; i < KX_MAX_OPTIONS; i++)
      if (s->v[i].set && s->v[i].n > 0 && s->v[i].off > o->off)
        s->v[i].off -= old;
    s->n_floats -= old;
  }
  int off = s->n_floats;
  for (int i = 0; i < n; i++) s->floats[off + i] = (float)v[i];
  s->n_floats += n;
  o->set = 1;
  o->n = n;
  o->off = off;
  return 0;
}

int kx_options_set_rate(kx_option_set *s, const char *name, double v, kx_error *err) {
  const kx_option_desc *d;
  kx_option_value *o = slot(s, name, KX_OPT_RATE, &d, err);
  if (!o)
    return -1;
  if (!(v >= KX_FPS_MIN && v <= KX_FPS_MAX)) /* the request options' words (reqopts.c) */
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be >= %g and <= %g, got %g", name, KX_FPS_MIN,
                   KX_FPS_MAX, v);
  o->set = 1;
  o->x = v;
  return 0;
}

int kx_options_set_text(kx_option_set *s, const char *name, const char *text, kx_error *err) {
  const kx_option_desc *d = kx_option_at(kx_option_index(name));
  if (d == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: not a format option", name);
  if (d->type == KX_OPT_CHOICE)
    return kx_options_set_choice(s, name, text, err);
  if (d->type == KX_OPT_RATE) {
    char *end;
    errno = 0;
    const double v = strtod(text, &end);
    if (end == text || *end != '\0' || errno == ERANGE)
      return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be a number, got \"%s\"", name,
                     kx_quote(text).s);
    return kx_options_set_rate(s, name, v, err);
  }
  if (d->type == KX_OPT_BOOL) {
    if (strcmp(text, "true") == 0 || strcmp(text, "1") == 0)
      return kx_options_set_bool(s, name, 1, err);
    if (strcmp(text, "false") == 0 || strcmp(text, "0") == 0)
      return kx_options_set_bool(s, name, 0, err);
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be true or false, got \"%s\"", name,
                   kx_quote(text).s);
  }
  double v[KX_OPT_FLOATS_MAX];
  int n = 0;
  const char *p = text;
  while (*p && n < KX_OPT_FLOATS_MAX) {
    char *end;
    errno = 0;
    v[n] = strtod(p, &end);
    if (end == p || errno == ERANGE || (*end != ',' && *end != '\0'))
      return kx_fail(err, KX_E_BAD_REQUEST, "%s[%d]: must be a number", name, n);
    n++;
    p = *end == ',' ? end + 1 : end;
  }
  if (*p)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: more than %d numbers", name, d->max_count);
  return kx_options_set_floats(s, name, v, n, err);
}

static const kx_option_value *get(const kx_option_set *s, const char *name, kx_opt_type type,
                                  const kx_option_desc **d) {
  int i = kx_option_index(name);
  *d = kx_option_at(i);
  if (*d == NULL || (*d)->type != type)
    abort(); /* an exporter names an option it lacks */
  return s ? &s->v[i] : NULL;
}

int kx_options_bool(const kx_option_set *s, const char *name) {
  const kx_option_desc *d;
  const kx_option_value *o = get(s, name, KX_OPT_BOOL, &d);
  return o && o->set ? o->i : d->def;
}

int kx_options_choice(const kx_option_set *s, const char *name) {
  const kx_option_desc *d;
  const kx_option_value *o = get(s, name, KX_OPT_CHOICE, &d);
  return o && o->set ? o->i : d->def;
}

double kx_options_rate(const kx_option_set *s, const char *name) {
  const kx_option_desc *d;
  const kx_option_value *o = get(s, name, KX_OPT_RATE, &d);
  return o && o->set ? o->x : (double)d->def;
}

const float *kx_options_floats(const kx_option_set *s, const char *name, int *n) {
  const kx_option_desc *d;
  const kx_option_value *o = get(s, name, KX_OPT_FLOATS, &d);
  *n = o && o->set ? o->n : 0;
  return o && o->set ? s->floats + o->off : NULL;
}
