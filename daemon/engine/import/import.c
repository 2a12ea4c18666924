/* Format names, detection and the file entry point of the importers (import.h). */
#include "import/import.h"
#include "import/input_budget.h"

#include <errno.h>
#include <stdio.h>
#include <fcntl.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>


/* Largest NPZ file read: far above any clip, small enough to hold in memory */
#define MAX_NPZ_FILE (1ull << 30)

static const char *const NAMES[KX_IMPORT_COUNT] = {NULL, "npz", "bvh", "csv", "amass"};


kx_import_format kx_import_format_from_name(const char *name) {
  for (int f = KX_IMPORT_KIMODO; f < KX_IMPORT_COUNT; f++)
    if (name && strcmp(name, NAMES[f]) == 0)
      return (kx_import_format)f;
  return KX_IMPORT_COUNT;
}

static int ends_with(const char *s, const char *ext) {
  size_t n = strlen(s), e = strlen(ext);
  return n >= e && strcasecmp(s + n - e, ext) == 0;
}

kx_import_format kx_import_detect(const char *path, const uint8_t *head, size_t n) {
  if (n >= 4 && memcmp(head, "PK", 2) == 0)
    return KX_IMPORT_KIMODO; /* AMASS told by keys */
  if (n >= 9 && memcmp(head, "HIERARCHY", 9) == 0)
    return KX_IMPORT_BVH;
  if (path && ends_with(path, ".bvh"))
    return KX_IMPORT_BVH;
  if (path && ends_with(path, ".csv"))
    return KX_IMPORT_CSV;
  if (path && ends_with(path, ".npz"))
    return KX_IMPORT_KIMODO;
  /* a CSV starts with a number or a header word, then a comma within the first line */
  for (size_t i = 0; i < n && head[i] != '\n'; i++)
    if (head[i] == ',')
      return KX_IMPORT_CSV;
  return KX_IMPORT_COUNT;
}

static size_t count_lines(const uint8_t *p, size_t n) {
  size_t lines = 0;
  for (size_t i = 0; i < n; i++) lines += p[i] == '\n';
  return lines;
}

/* The whole file, at most max bytes, NUL-terminated. */
static int read_all(const char *path, uint64_t max, uint8_t **buf, size_t *len, kx_error *err) {
  int fd = open(path, O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0)
    return kx_fail(err, KX_E_IO_ERROR, "%s: %s", path, strerror(errno));
  struct stat st;
  if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    close(fd);
    return kx_fail(err, KX_E_IO_ERROR, "%s: not a regular file", path);
  }
  if ((uint64_t)st.st_size > max) {
    close(fd);
    return kx_fail(err, KX_E_TOO_LARGE, "%s: %lld bytes, at most %llu are read", path,
                   (long long)st.st_size, (unsigned long long)max);
  }
  size_t n = (size_t)st.st_size, got = 0;
  uint8_t *b = malloc(n + 1);
  if (!b) {
    close(fd);
    return kx_fail(err, KX_E_INTERNAL, "%s: out of memory", path);
  }
  while (got < n) {
    ssize_t r = read(fd, b + got, n - got);
    if (r < 0 && errno == EINTR)
      continue;
    if (r <= 0) { /* a CSV has no frame count: a short read must not pass for the whole */
      int e = errno;
      close(fd);
      free(b);
      return r < 0 ? kx_fail(err, KX_E_IO_ERROR, "%s: read: %s", path, strerror(e))
                   : kx_fail(err, KX_E_IO_ERROR, "%s: file shrank while reading", path);
    }
    got += (size_t)r;
  }
  close(fd);
  b[got] = 0;
  *buf = b;
  *len = got;
  return 0;
}

static int is_amass(const kx_npz *z) {
  return kx_npz_get(z, "trans") && kx_npz_get(z, "root_orient") && kx_npz_get(z, "pose_body");
}

uint64_t kx_import_size_limit(const char *name, kx_import_format format,
                              const kx_import_options *opts) {
  uint64_t limit = MAX_NPZ_FILE;
  if (opts && opts->input_left && kx_input_budget_left(opts->input_left) < limit)
    limit = kx_input_budget_left(opts->input_left);
  /* a text file's cap is checked from its size, before it is read in */
  const kx_import_format named = format != KX_IMPORT_AUTO ? format
                                                          : kx_import_detect(name, NULL, 0);
  if ((named == KX_IMPORT_BVH || named == KX_IMPORT_CSV) && limit > KX_IMPORT_MAX_TEXT)
    limit = KX_IMPORT_MAX_TEXT;
  return limit;
}

int kx_import_size_error(const char *name, uint64_t size, kx_import_format format,
                         const kx_import_options *opts, kx_error *err) {
  const kx_import_format named = format != KX_IMPORT_AUTO ? format
                                                          : kx_import_detect(name, NULL, 0);
  const int text = named == KX_IMPORT_BVH || named == KX_IMPORT_CSV;
  const uint64_t limit = kx_import_size_limit(name, format, opts);
  if (text && limit == KX_IMPORT_MAX_TEXT)
    return kx_fail(err, KX_E_TOO_LARGE, "%s: over %u bytes, the most a text file may have", name,
                   KX_IMPORT_MAX_TEXT);
  if (opts && opts->input_left)
    return kx_fail(err, KX_E_TOO_LARGE, "%s: over the %llu bytes left of the input limit", name,
                   (unsigned long long)kx_input_budget_left(opts->input_left));
  return kx_fail(err, KX_E_TOO_LARGE, "%s: %llu bytes, at most %llu are read", name,
                 (unsigned long long)size, (unsigned long long)limit);
}

int kx_import_file(const char *path, kx_import_format format, const kx_import_options *opts,
                   kx_imported *out, kx_error *err) {
  memset(out, 0, sizeof *out);
  uint8_t *buf = NULL;
  size_t len = 0;
  const uint64_t limit = kx_import_size_limit(path, format, opts);
  if (read_all(path, limit, &buf, &len, err) != 0) {
    /* read_all's own message names the size, for the NPZ cap */
    if (err->code == KX_E_TOO_LARGE && ((opts && opts->input_left) || limit == KX_IMPORT_MAX_TEXT))
      kx_import_size_error(path, limit + 1, format, opts, err);
    return -1;
  }
  int rc = kx_import_mem(path, buf, len, format, opts, out, err);
  free(buf);
  return rc;
}

int kx_import_mem(const char *path, const uint8_t *buf, size_t len, kx_import_format format,
                  const kx_import_options *opts, kx_imported *out, kx_error *err) {
  memset(out, 0, sizeof *out);
  kx_import_options defaults = {0};
  if (!opts)
    opts = &defaults;
  size_t skip = len >= 3 && memcmp(buf, "\xef\xbb\xbf", 3) == 0 ? 3 : 0; /* a UTF-8 BOM */
  if (format == KX_IMPORT_AUTO)
    format = kx_import_detect(path, buf + skip, len - skip < 64 ? len - skip : 64);
  int rc;
  if (format == KX_IMPORT_KIMODO || format == KX_IMPORT_AMASS) {
    kx_npz z;
    rc = opts->input_left ? kx_npz_read_mem_within(buf, len, opts->input_left, &z, err)
                          : kx_npz_read_mem(buf, len, &z, err);
    if (rc == 0) {
      if (format == KX_IMPORT_KIMODO && is_amass(&z))
        format = KX_IMPORT_AMASS;
      rc = format == KX_IMPORT_AMASS ? kx_import_amass(&z, opts, out, err)
                                     : kx_import_kimodo_npz(&z, opts, out, err);
      kx_npz_free(&z);
    }
  } else if (format == KX_IMPORT_BVH || format == KX_IMPORT_CSV) {
    const uint8_t *nul = memchr(buf + skip, 0, len - skip);
    if (len > KX_IMPORT_MAX_TEXT)
      rc = kx_fail(err, KX_E_TOO_LARGE, "%zu bytes, at most %u for a text file", len,
                   KX_IMPORT_MAX_TEXT);
    else if (nul != NULL) /* a NUL would cut a name or a number short */
      rc = kx_fail(err, KX_E_BAD_REQUEST, "line %zu: a NUL byte: not a text file",
                   1 + count_lines(buf, (size_t)(nul - buf)));
    else if (opts->input_left && !kx_input_budget_take(opts->input_left, len))
      rc = kx_fail(err, KX_E_TOO_LARGE, "%zu bytes, over the %llu left of the input limit", len,
                   (unsigned long long)kx_input_budget_left(opts->input_left));
    else {
      const char *t = (const char *)buf + skip;
      rc = format == KX_IMPORT_BVH ? kx_import_bvh(t, len - skip, opts, out, err)
                                   : kx_import_csv(t, len - skip, opts, out, err);
    }
  } else {
    rc = kx_fail(err, KX_E_UNSUPPORTED_FORMAT,
                 "not a Kimodo NPZ, AMASS NPZ, SOMA BVH or G1 CSV (give the format)");
  }
  if (rc == 0) {
    out->format = format;
    return 0;
  }
  kx_imported_free(out);
  /* every message names the file */
  char msg[sizeof err->message];
  snprintf(msg, sizeof msg, "%s", err->message);
  if (strncmp(msg, path, strlen(path)) != 0)
    kx_fail(err, err->code, "%s: %s", path, msg);
  return -1;
}
