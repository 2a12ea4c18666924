#include "ping.h"

#include "common/kx_rates.h"
#include "export/formats.h"
#include "export/options.h"
#include "motion/skeleton.h"
#include "reqopts.h"

static cJSON *skeleton_list(unsigned bits) {
  cJSON *a = cJSON_CreateArray();
  for (int s = 0; a != NULL && s < KX_SKEL_COUNT; s++)
    if (bits & KX_SKEL_BIT(s))
      cJSON_AddItemToArray(a, cJSON_CreateString(kx_skel_name((kx_skel_id)s)));
  return a;
}

static cJSON *format_entry(const kx_format_desc *f) {
  cJSON *e = cJSON_CreateObject(), *opts = cJSON_CreateArray();
  if (e == NULL || opts == NULL) {
    cJSON_Delete(e);
    cJSON_Delete(opts);
    return NULL;
  }
  cJSON_AddStringToObject(e, "name", f->name);
  cJSON_AddItemToObject(e, "skeletons", skeleton_list(f->skeletons));
  cJSON_AddItemToObject(e, "default_for", skeleton_list(f->defaults));
  for (int k = 0; f->options != NULL && f->options[k] != NULL; k++)
    cJSON_AddItemToArray(opts, cJSON_CreateString(f->options[k]->name));
  cJSON_AddItemToObject(e, "options", opts);
  return e;
}

static cJSON *option_entry(const kx_option_desc *d) {
  cJSON *e = cJSON_CreateObject();
  if (e == NULL)
    return NULL;
  cJSON_AddStringToObject(e, "name", d->name);
  switch (d->type) {
  case KX_OPT_BOOL:
    cJSON_AddStringToObject(e, "type", "bool");
    cJSON_AddBoolToObject(e, "default", d->def != 0);
    break;
  case KX_OPT_CHOICE: {
    cJSON_AddStringToObject(e, "type", "choice");
    cJSON *c = cJSON_AddArrayToObject(e, "choices");
    for (int k = 0; c != NULL && d->choices[k] != NULL; k++)
      cJSON_AddItemToArray(c, cJSON_CreateString(d->choices[k]));
    cJSON_AddStringToObject(e, "default", d->choices[d->def]);
    break;
  }
  case KX_OPT_FLOATS:
    cJSON_AddStringToObject(e, "type", "floats");
    cJSON_AddNumberToObject(e, "max_count", d->max_count);
    cJSON_AddNullToObject(e, "default");
    break;
  case KX_OPT_RATE: /* as a request option's rate */
    cJSON_AddStringToObject(e, "type", "rate");
    cJSON_AddNumberToObject(e, "default", d->def);
    cJSON_AddNumberToObject(e, "min", KX_FPS_MIN);
    cJSON_AddNumberToObject(e, "max", KX_FPS_MAX);
    break;
  }
  cJSON_AddStringToObject(e, "help", d->doc);
  return e;
}

static cJSON *reqopt_entry(const kx_reqopt_desc *d) {
  cJSON *e = cJSON_CreateObject();
  if (e == NULL)
    return NULL;
  cJSON_AddStringToObject(e, "name", d->name);
  if (d->type == KX_REQOPT_BOOL) {
    cJSON_AddStringToObject(e, "type", "bool");
    cJSON_AddBoolToObject(e, "default", d->def != 0);
  } else {
    cJSON_AddStringToObject(e, "type", "rate");
    if (d->def > 0)
      cJSON_AddNumberToObject(e, "default", d->def);
    else
      cJSON_AddNullToObject(e, "default");
    cJSON_AddNumberToObject(e, "min", d->min);
    cJSON_AddNumberToObject(e, "max", d->max);
  }
  cJSON_AddStringToObject(e, "help", d->help);
  return e;
}

int kx_ping_describe(cJSON *o) {
  cJSON *fmts = cJSON_AddArrayToObject(o, "formats");
  cJSON *opts = cJSON_AddArrayToObject(o, "options");
  cJSON *req = cJSON_AddArrayToObject(o, "request_options");
  if (fmts == NULL || opts == NULL || req == NULL)
    return -1;
  for (int i = 0; i < kx_format_count(); i++) {
    const kx_format_desc *f = kx_format_at(i);
    cJSON *e = f->export_fn != NULL ? format_entry(f) : NULL;
    if (f->export_fn != NULL && (e == NULL || !cJSON_AddItemToArray(fmts, e)))
      return -1;
  }
  for (int i = 0; i < kx_option_count(); i++) {
    cJSON *e = option_entry(kx_option_at(i));
    if (e == NULL || !cJSON_AddItemToArray(opts, e))
      return -1;
  }
  for (int i = 0; i < kx_reqopt_count(); i++) {
    cJSON *e = reqopt_entry(kx_reqopt_at(i));
    if (e == NULL || !cJSON_AddItemToArray(req, e))
      return -1;
  }
  return 0;
}
