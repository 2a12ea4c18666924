/* Output naming, Kimodo's stem rule: a stem, cleaned, becomes one relative path per sample
 * and format. No file system, so every store names its files the same way. */
#ifndef KX_JOB_NAMING_H
#define KX_JOB_NAMING_H

#include <stddef.h>

#include "common/kx_error.h"
#include "export/formats.h"
#include "store/path.h"


/* Checks a stem (relative, no "."/".." or empty components, no control characters or
 * backslashes, no component over KX_NAME_BYTES or starting with KX_TMP_PREFIX) and drops one
 * trailing format extension (".npz", ".bvh", ...: any format's file extension). Returns the
 * cleaned stem and its basename. bad_path errors name the field "output". */
int kx_name_clean_stem(const char *stem, char *clean, size_t clean_cap, char *base, size_t base_cap,
                       kx_error *err);

/* Relative output path of one file: `n_samples` decides single vs folder naming. */
int kx_name_output(const char *clean_stem, const char *base, int n_samples, int sample,
                   const kx_format_desc *fmt, char *out, size_t cap, kx_error *err);

/* Fails with bad_path when two of the n paths of one request are equal (e.g. stem "amass",
 * several SMPL-X samples, formats npz and amass). */
int kx_name_check_unique(const char *const *paths, int n, kx_error *err);

#endif
