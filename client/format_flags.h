/* The two option tables as command-line flags, shared by push and convert: the format
 * table's options (export/options.h) and the request options (reqopts.h, each row naming
 * the commands that take it). Option `csv_header` is --csv-header; a bool flag takes no
 * value (--no-NAME sets it false), the others one (a choice, a rate, or comma-separated
 * numbers). */
#ifndef KX_FORMAT_FLAGS_H
#define KX_FORMAT_FLAGS_H

#include <getopt.h>
#include <stdio.h>

#include <cjson/cJSON.h>

#include "import_flags.h"
#include "common/kx_error.h"
#include "export/options.h"
#include "reqopts.h"

/* Sets option idx from a flag (value NULL for a bool flag). Errors name the flag. */
int kx_format_flag_set(kx_option_set *set, int idx, int negated, const char *value, kx_error *err);
/* getopt_long entries for every flag (twice for bools: NAME and no-NAME) whose name is not
 * in skip[]: val is base + 2*idx (+1 for no-NAME). Names live in static storage. Returns
 * the count written (at most cap). */
int kx_format_flags_longopts(struct option *out, int cap, int base, const struct option *skip);
/* The request's extra keys as JSON text: every format option the set gives and every
 * request option ro gives, in their request form (bool, string, numbers). NULL when out of
 * memory; free with cJSON_free. */
char *kx_format_flags_extra_json(const kx_option_set *set, const kx_reqopts *ro);
/* Splits a comma-separated list of format names in place into list (at most cap); the
 * count, 0 for "", or -1 (an empty entry, too many; err names flag). */
int kx_format_list_split(char *s, const char *flag, const char **list, int cap, kx_error *err);
/* getopt_long values of the table flags: a command's own options stay below
 * KX_FLAG_REQUEST; request option i is KX_FLAG_REQUEST + 2i (KX_REQOPT_MAX rows), import flag k KX_FLAG_IMPORT +
 * k, format option i KX_FLAG_FORMAT + 2i (+ 1 for --no-NAME). */
#define KX_FLAG_REQUEST 448
#define KX_FLAG_IMPORT 480
#define KX_FLAG_FORMAT 512
/* Room kx_flags_longopts needs beyond a command's own entries. */
#define KX_FLAG_LONGOPTS (2 * KX_MAX_OPTIONS + 2 * KX_REQOPT_MAX + 8)

/* out = fixed (ended by a zero entry) + the request flags of `front` (KX_REQOPT_PUSH or
 * KX_REQOPT_CONVERT) + every format and import flag whose name fixed does not take, ended
 * by a zero entry; out holds at least |fixed| + KX_FLAG_LONGOPTS. */
void kx_flags_longopts(const struct option *fixed, unsigned front, struct option *out);
/* For getopt_long's return ch: sets the request, format or import flag it names. 1 set, 0
 * not a table flag, -1 a bad value (err names the flag). */
int kx_flags_take(int ch, const char *optarg, kx_reqopts *ro, kx_option_set *opts,
                  kx_import_options *io, kx_error *err);
/* getopt_long's complaint for ch ':' (a missing value) or anything else (unknown). */
void kx_flags_getopt_error(int ch, char **argv, char *msg, size_t cap);
/* One line per flag: name, value, doc (for --help). */
void kx_format_flags_usage(FILE *f);
/* The request options of `front` the same way, with their ranges and the command's
 * defaults (the table's, but where the command sets its own: convert completes). */
void kx_request_flags_usage(FILE *f, unsigned front, const kx_reqopts *defaults);

#endif
