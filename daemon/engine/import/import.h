/* Importers: a file in one of the formats the exporters write, read back to motions on
 * their skeleton (kx_motion_build validates what was read). The entry point: a format's
 * name, detection, and reading a file with the right reader (readers.h); text.c bounds
 * text input. */
#ifndef KX_IMPORT_H
#define KX_IMPORT_H

#include <stddef.h>
#include <stdint.h>

#include "import/imported.h"
#include "import/readers.h"

kx_import_format kx_import_format_from_name(const char *name); /* COUNT when unknown */

/* The format of a file from its name and first bytes; COUNT when none fits. */
kx_import_format kx_import_detect(const char *path, const uint8_t *head, size_t n);

/* Reads path (format AUTO: detected). Errors start with "PATH: " and name the line, key or
 * joint at fault. Free with kx_imported_free. */
int kx_import_file(const char *path, kx_import_format format, const kx_import_options *opts,
                   kx_imported *out, kx_error *err);

/* A file already in memory (an S3 object), read as kx_import_file reads a path: name (its
 * path or s3:// URI) tells the format by its suffix and starts the messages; buf[len] is 0. */
int kx_import_mem(const char *name, const uint8_t *buf, size_t len, kx_import_format format,
                  const kx_import_options *opts, kx_imported *out, kx_error *err);
/* The most bytes a file named `name` may have to be read at all: the NPZ cap (1 GiB), a
 * text format's KX_IMPORT_MAX_TEXT, and what is left of opts->input_left. */
uint64_t kx_import_size_limit(const char *name, kx_import_format format,
                              const kx_import_options *opts);
/* The too_large refusal of a file of `size` bytes over that limit, naming the file and the
 * bound it went over. Returns -1. */
int kx_import_size_error(const char *name, uint64_t size, kx_import_format format,
                         const kx_import_options *opts, kx_error *err);

#endif
