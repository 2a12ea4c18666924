/* The importers' options as command-line flags, shared by convert and push --each:
 * --bvh-input-rest auto|bones_seed|standard_tpose, --csv-xyzw, --csv-rebuild hinge|kimodo, --amass-y-up.
 * (How a CSV's hinge angles are read also follows --g1-projection, a format flag.) */
#ifndef KX_IMPORT_FLAGS_H
#define KX_IMPORT_FLAGS_H

#include <getopt.h>
#include <stdio.h>

#include "import/import.h"
#include "common/kx_error.h"

/* Sets flag k (value NULL for one without). Errors name the flag and its choices. */
int kx_import_flag_set(kx_import_options *io, int k, const char *value, kx_error *err);
/* getopt_long entries for every flag, val = base + k. Returns the count written. */
int kx_import_flags_longopts(struct option *out, int cap, int base);
/* One line per flag (for --help). */
void kx_import_flags_usage(FILE *f);

#endif
