/* Output naming: Kimodo's stem rule and how paths appear in messages. No file system. */
#ifndef KX_NAMING_H
#define KX_NAMING_H

#include <stddef.h>

#include "export/formats.h"
#include "common/kx_error.h"

#define KX_PATH_MAX 4096
#define KX_STEM_MAX 1024        /* a request's output stem, NUL included */
#define KX_NAME_BYTES 255       /* NAME_MAX on Linux file systems */
#define KX_TMP_PREFIX ".kxtmp-" /* reserved for the stores' temporaries */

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

/* rel as error messages show it: whole when shorter than cap, else its head and its tail
 * (the file name) around "...", cut at UTF-8 character boundaries. */
#define KX_SHOWN_MAX 200
void kx_name_shown(const char *rel, char *out, size_t cap);

/* Paths in messages are cut so the message keeps its end; the cut backs off to a character
 * boundary so a UTF-8 name does not end the message in half a character. Use as
 * printf("'" SHOWN "'", SHOW(path)). */
#define KX_SHOW_MAX 160
#define SHOWN "%.*s%s"
#define SHOW(p) kx_name_show_len(p, KX_SHOW_MAX), (p), (strlen(p) > KX_SHOW_MAX ? "..." : "")
/* Bytes of s to print when at most max fit: never ends inside a UTF-8 sequence. */
int kx_name_show_len(const char *s, size_t max);

/* "." or "..". */
int kx_name_is_dot(const char *p, size_t n);
/* Starts with KX_TMP_PREFIX. */
int kx_name_is_tmp(const char *p, size_t n);

#endif
