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

/* "--csv-header" -> the option's index, *negated set when it is "--no-csv-header" on a bool;
 * -1 when the table has no such flag. */
int kx_format_flag(const char *arg, int *negated);
/* Whether the flag of option idx takes a value. */
int kx_format_flag_has_value(int idx);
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
/* One line per flag: name, value, doc (for --help). */
void kx_format_flags_usage(FILE *f);

#endif
