/* The request-option table (reqopts.h). */
#include "reqopts.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "common/kx_rates.h"

#define RATE_MIN KX_FPS_MIN
#define RATE_MAX KX_FPS_MAX

static const kx_reqopt_desc rows[] = {
    {"fps", KX_REQOPT_RATE, offsetof(kx_reqopts, fps), 30.0, RATE_MIN, RATE_MAX, KX_REQOPT_PUSH,
     "HZ", "the arrays' frame rate"},
    {"resample_fps", KX_REQOPT_RATE, offsetof(kx_reqopts, resample_fps), 0.0, RATE_MIN, RATE_MAX,
     KX_REQOPT_PUSH, "HZ",
     "each sample resampled to this rate by Kimodo's rule (at most 8 x fps; default: as sent)"},
    {"complete", KX_REQOPT_BOOL, offsetof(kx_reqopts, complete), 0, 0, 0,
     KX_REQOPT_PUSH | KX_REQOPT_CONVERT, NULL,
     "the derived fields the arrays lack (foot_contacts, global_root_heading, smooth_root_pos) "
     "are added"},
    {"overwrite", KX_REQOPT_BOOL, offsetof(kx_reqopts, overwrite), 0, 0, 0,
     KX_REQOPT_PUSH | KX_REQOPT_CONVERT, NULL, "existing target files are replaced"},
};

_Static_assert(sizeof rows / sizeof rows[0] <= KX_REQOPT_MAX, "raise KX_REQOPT_MAX");

int kx_reqopt_count(void) { return (int)(sizeof rows / sizeof rows[0]); }

const kx_reqopt_desc *kx_reqopt_at(int i) {
  return i >= 0 && i < kx_reqopt_count() ? &rows[i] : NULL;
}

int kx_reqopt_index(const char *name) {
  for (int i = 0; name != NULL && i < kx_reqopt_count(); i++)
    if (strcmp(rows[i].name, name) == 0)
      return i;
  return -1;
}

static int *int_at(kx_reqopts *o, const kx_reqopt_desc *d) {
  return (int *)(void *)((char *)o + d->offset);
}
static double *double_at(kx_reqopts *o, const kx_reqopt_desc *d) {
  return (double *)(void *)((char *)o + d->offset);
}
static const int *cint_at(const kx_reqopts *o, const kx_reqopt_desc *d) {
  return (const int *)(const void *)((const char *)o + d->offset);
}
static const double *cdouble_at(const kx_reqopts *o, const kx_reqopt_desc *d) {
  return (const double *)(const void *)((const char *)o + d->offset);
}

void kx_reqopts_init(kx_reqopts *o) {
  memset(o, 0, sizeof *o);
  for (int i = 0; i < kx_reqopt_count(); i++) {
    if (rows[i].type == KX_REQOPT_BOOL)
      *int_at(o, &rows[i]) = rows[i].def != 0;
    else
      *double_at(o, &rows[i]) = rows[i].def;
  }
}

/* Row i of that type, else internal (a caller naming an option the table lacks). */
static const kx_reqopt_desc *row(int i, kx_reqopt_type type, kx_error *err) {
  const kx_reqopt_desc *d = kx_reqopt_at(i);
  if (d == NULL || d->type != type)
    kx_fail(err, KX_E_INTERNAL, "request option %d: not one of this type", i);
  return d != NULL && d->type == type ? d : NULL;
}

int kx_reqopt_set_bool(kx_reqopts *o, int i, int v, kx_error *err) {
  const kx_reqopt_desc *d = row(i, KX_REQOPT_BOOL, err);
  if (d == NULL)
    return -1;
  *int_at(o, d) = v ? 1 : 0;
  o->given |= 1u << i;
  return 0;
}

int kx_reqopt_set_number(kx_reqopts *o, int i, double v, kx_error *err) {
  const kx_reqopt_desc *d = row(i, KX_REQOPT_RATE, err);
  if (d == NULL)
    return -1;
  if (!isfinite(v) || !(v >= d->min) || v > d->max)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be >= %g and <= %g, got %g", d->name, d->min,
                   d->max, v);
  *double_at(o, d) = v;
  o->given |= 1u << i;
  return 0;
}

int kx_reqopt_set_text(kx_reqopts *o, int i, const char *text, kx_error *err) {
  const kx_reqopt_desc *d = kx_reqopt_at(i);
  if (d == NULL)
    return kx_fail(err, KX_E_INTERNAL, "request option %d: none", i);
  if (d->type == KX_REQOPT_BOOL) {
    if (strcmp(text, "true") == 0 || strcmp(text, "1") == 0)
      return kx_reqopt_set_bool(o, i, 1, err);
    if (strcmp(text, "false") == 0 || strcmp(text, "0") == 0)
      return kx_reqopt_set_bool(o, i, 0, err);
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be true or false, got \"%s\"", d->name,
                   kx_quote(text).s);
  }
  char *end;
  errno = 0;
  double v = strtod(text, &end);
  if (end == text || *end != '\0' || errno == ERANGE)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: must be a number, got \"%s\"", d->name,
                   kx_quote(text).s);
  return kx_reqopt_set_number(o, i, v, err);
}

int kx_reqopt_given(const kx_reqopts *o, int i) {
  return i >= 0 && i < kx_reqopt_count() && (o->given >> i & 1u);
}

int kx_reqopt_bool(const kx_reqopts *o, int i) {
  const kx_reqopt_desc *d = kx_reqopt_at(i);
  if (d == NULL || d->type != KX_REQOPT_BOOL)
    abort(); /* a caller names an option the table lacks */
  return *cint_at(o, d);
}

double kx_reqopt_number(const kx_reqopts *o, int i) {
  const kx_reqopt_desc *d = kx_reqopt_at(i);
  if (d == NULL || d->type != KX_REQOPT_RATE)
    abort();
  return *cdouble_at(o, d);
}
