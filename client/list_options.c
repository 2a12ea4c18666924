/* The two option tables as JSON (list_options.h). */
#include "list_options.h"

#include <stdlib.h>

#include <cjson/cJSON.h>

#include "common/kx_rates.h"
#include "export/formats.h"
#include "motion/skeleton.h"
#include "reqopts.h"

static cJSON *skeleton_names(unsigned bits) {
  cJSON *a = cJSON_CreateArray();
  for (int s = 0; a != NULL && s < KX_SKEL_COUNT; s++)
    if (bits & KX_SKEL_BIT(s))
      cJSON_AddItemToArray(a, cJSON_CreateString(kx_skel_name((kx_skel_id)s)));
  return a;
}

static cJSON *format_row(const kx_format_desc *d) {
  cJSON *o = cJSON_CreateObject(), *opts = cJSON_CreateArray();
  cJSON_AddStringToObject(o, "name", d->name);
  cJSON_AddBoolToObject(o, "implemented", d->export_fn != NULL);
  cJSON_AddItemToObject(o, "skeletons", skeleton_names(d->skeletons));
  cJSON_AddItemToObject(o, "defaults", skeleton_names(d->export_fn ? d->defaults : 0));
  for (int k = 0; d->options != NULL && d->options[k] != NULL; k++)
    cJSON_AddItemToArray(opts, cJSON_CreateString(d->options[k]->name));
  cJSON_AddItemToObject(o, "options", opts);
  return o;
}

static const char *const type_names[] = {[KX_OPT_BOOL] = "bool",
                                         [KX_OPT_CHOICE] = "choice",
                                         [KX_OPT_FLOATS] = "numbers",
                                         [KX_OPT_RATE] = "number"};

static cJSON *format_option_row(const kx_option_desc *d) {
  cJSON *o = cJSON_CreateObject();
  cJSON_AddStringToObject(o, "name", d->name);
  cJSON_AddStringToObject(o, "type", type_names[d->type]);
  if (d->type == KX_OPT_BOOL)
    cJSON_AddBoolToObject(o, "default", d->def);
  else if (d->type == KX_OPT_CHOICE)
    cJSON_AddStringToObject(o, "default", d->choices[d->def]);
  else if (d->type == KX_OPT_RATE)
    cJSON_AddNumberToObject(o, "default", d->def);
  else
    cJSON_AddNullToObject(o, "default");
  cJSON *choices = cJSON_AddArrayToObject(o, "choices");
  for (int k = 0; d->type == KX_OPT_CHOICE && d->choices[k] != NULL; k++)
    cJSON_AddItemToArray(choices, cJSON_CreateString(d->choices[k]));
  if (d->type == KX_OPT_FLOATS)
    cJSON_AddNumberToObject(o, "max_count", d->max_count);
  if (d->type == KX_OPT_RATE) { /* the rate bounds every layer shares */
    cJSON_AddNumberToObject(o, "min", KX_FPS_MIN);
    cJSON_AddNumberToObject(o, "max", KX_FPS_MAX);
  }
  cJSON_AddStringToObject(o, "help", d->doc);
  return o;
}

static cJSON *request_option_row(const kx_reqopt_desc *d) {
  cJSON *o = cJSON_CreateObject(), *cmds = cJSON_CreateArray();
  cJSON_AddStringToObject(o, "name", d->name);
  cJSON_AddStringToObject(o, "type", d->type == KX_REQOPT_BOOL ? "bool" : "number");
  if (d->type == KX_REQOPT_BOOL)
    cJSON_AddBoolToObject(o, "default", d->def != 0);
  else if (d->def > 0)
    cJSON_AddNumberToObject(o, "default", d->def);
  else
    cJSON_AddNullToObject(o, "default");
  if (d->type == KX_REQOPT_RATE) {
    cJSON_AddNumberToObject(o, "min", d->min);
    cJSON_AddNumberToObject(o, "max", d->max);
  }
  if (d->fronts & KX_REQOPT_PUSH)
    cJSON_AddItemToArray(cmds, cJSON_CreateString("push"));
  if (d->fronts & KX_REQOPT_CONVERT)
    cJSON_AddItemToArray(cmds, cJSON_CreateString("convert"));
  cJSON_AddItemToObject(o, "commands", cmds);
  cJSON_AddStringToObject(o, "help", d->help);
  return o;
}

int kx_list_options(FILE *f) {
  cJSON *doc = cJSON_CreateObject();
  cJSON *fmts = cJSON_AddArrayToObject(doc, "formats");
  cJSON *fopts = cJSON_AddArrayToObject(doc, "format_options");
  cJSON *ropts = cJSON_AddArrayToObject(doc, "request_options");
  for (int i = 0; i < kx_format_count(); i++)
    cJSON_AddItemToArray(fmts, format_row(kx_format_at(i)));
  for (int i = 0; i < kx_option_count(); i++)
    cJSON_AddItemToArray(fopts, format_option_row(kx_option_at(i)));
  for (int i = 0; i < kx_reqopt_count(); i++)
    cJSON_AddItemToArray(ropts, request_option_row(kx_reqopt_at(i)));
  char *text = cJSON_Print(doc); /* NULL when any allocation above failed */
  cJSON_Delete(doc);
  if (text == NULL)
    return -1;
  fprintf(f, "%s\n", text);
  cJSON_free(text);
  return 0;
}
