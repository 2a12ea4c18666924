/* The format table's options as command-line flags, shared by push and convert: option
 * `csv_header` is --csv-header; a bool flag takes no value (--no-NAME sets it false), the
 * others one (a choice, or comma-separated numbers). */
#ifndef KX_FORMAT_FLAGS_H
#define KX_FORMAT_FLAGS_H

#include <getopt.h>
#include <stdio.h>

#include <cjson/cJSON.h>

#include "kx_error.h"
#include "options.h"

/* Sets option idx from a flag (value NULL for a bool flag). Errors name the flag. */
int kx_format_flag_set(kx_option_set *set, int idx, int negated, const char *value, kx_error *err);
/* getopt_long entries for every flag (twice for bools: NAME and no-NAME) whose name is not
 * in skip[]: val is base + 2*idx (+1 for no-NAME). Names live in static storage. Returns
 * the count written (at most cap). */
int kx_format_flags_longopts(struct option *out, int cap, int base, const struct option *skip);
/* The request's extra keys as JSON text: every option the set gives, in its request form
 * (bool, string, numbers), then complete and resample_fps when asked. NULL when out of
 * memory; free with cJSON_free. */
char *kx_format_flags_extra_json(const kx_option_set *set, int complete, double resample_fps);
/* Splits a comma-separated list of format names in place into list (at most cap); the
 * count, 0 for "", or -1 (an empty entry, too many; err names flag). */
int kx_format_list_split(char *s, const char *flag, const char **list, int cap, kx_error *err);
/* One line per flag: name, value, doc (for --help). */
void kx_format_flags_usage(FILE *f);

#endif
