/* Kimodo's stem rule: a stem, cleaned, becomes one relative path per sample and format. */
#include "job/naming.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The extension a stem may end in: any format's file extension, dropped once. */
static const char *strip_ext(const char *buf, size_t len) {
  for (int i = 0; i < kx_format_count(); i++) {
    const char *ext = kx_format_at(i)->multi_ext;
    size_t k = strlen(ext);
    if (len >= k && strcmp(buf + len - k, ext) == 0)
      return ext;
  }
  return NULL;
}

int kx_name_clean_stem(const char *stem, char *clean, size_t clean_cap, char *base, size_t base_cap,
                       kx_error *err) {
  if (!stem || !*stem)
    return kx_fail(err, KX_E_BAD_PATH, "output: must not be empty");
  size_t len = strlen(stem);
  if (len >= KX_STEM_MAX)
    return kx_fail(err, KX_E_BAD_PATH, "output: %zu bytes long, at most %d", len, KX_STEM_MAX - 1);
  for (size_t i = 0; i < len; i++) {
    unsigned char c = (unsigned char)stem[i];
    if (c < 0x20 || c == 0x7f)
      return kx_fail(err, KX_E_BAD_PATH, "output: control character 0x%02x at byte %zu", c, i);
    /* C1 controls and the line/paragraph separators: names a terminal or a log acts on */
    const unsigned char c1 = i + 1 < len ? (unsigned char)stem[i + 1] : 0;
    const unsigned char c2 = i + 2 < len ? (unsigned char)stem[i + 2] : 0;
    if ((c == 0xc2 && c1 >= 0x80 && c1 <= 0x9f) ||
        (c == 0xe2 && c1 == 0x80 && (c2 == 0xa8 || c2 == 0xa9)))
      return kx_fail(err, KX_E_BAD_PATH, "output: control character U+%04X at byte %zu",
                     c == 0xc2 ? c1 : 0x2000u + (c2 - 0x80u), i);
    /* A backslash is a separator for Windows clients; refusing it avoids a name that means
     * one folder here and two there. */
    if (c == '\\')
      return kx_fail(err, KX_E_BAD_PATH,
                     "output: backslash at byte %zu; folders are separated by '/'", i);
  }
  if (stem[0] == '/')
    return kx_fail(err, KX_E_BAD_PATH,
                   "output: '" KX_PATH_FMT "' is absolute; it must be relative to the output root",
                   KX_PATH_ARG(stem));

  char buf[KX_STEM_MAX];
  memcpy(buf, stem, len + 1);
  const char *stripped = strip_ext(buf, len);
  if (stripped) {
    len -= strlen(stripped);
    buf[len] = '\0';
  }
  if (len == 0)
    return kx_fail(err, KX_E_BAD_PATH, "output: '%s' is empty once '%s' is removed", stem,
                   stripped);

  const char *p = buf, *last = buf;
  size_t last_len = 0;
  for (;;) {
    const char *slash = strchr(p, '/');
    size_t n = slash ? (size_t)(slash - p) : strlen(p);
    if (n == 0) {
      if (slash)
        return kx_fail(err, KX_E_BAD_PATH,
                       "output: '" KX_PATH_FMT "' has an empty component ('//')",
                       KX_PATH_ARG(stem));
      if (stripped)
        return kx_fail(err, KX_E_BAD_PATH,
                       "output: '" KX_PATH_FMT "' has an empty last component once '%s' is removed",
                       KX_PATH_ARG(stem), stripped);
      return kx_fail(err, KX_E_BAD_PATH, "output: '" KX_PATH_FMT "' ends with '/'",
                     KX_PATH_ARG(stem));
    }
    if (kx_name_is_dot(p, n))
      return kx_fail(err, KX_E_BAD_PATH, "output: '" KX_PATH_FMT "' has a '%.*s' component",
                     KX_PATH_ARG(stem), (int)n, p);
    if (n > KX_NAME_BYTES)
      return kx_fail(err, KX_E_BAD_PATH, "output: a component is %zu bytes long, at most %d", n,
                     KX_NAME_BYTES);
    /* The start-up sweep deletes such names, so a client must not be able to pick them. */
    if (kx_name_is_tmp(p, n))
      return kx_fail(err, KX_E_BAD_PATH,
                     "output: '" KX_PATH_FMT "' uses the reserved prefix '" KX_TMP_PREFIX "'",
                     KX_PATH_ARG(stem));
    if (!slash) {
      last = p;
      last_len = n;
      break;
    }
    p = slash + 1;
  }
  if (!clean || len + 1 > clean_cap || !base || last_len + 1 > base_cap)
    return kx_fail(err, KX_E_BAD_PATH, "output: too long");
  memcpy(clean, buf, len + 1);
  memcpy(base, last, last_len);
  base[last_len] = '\0';
  return 0;
}

int kx_name_output(const char *clean_stem, const char *base, int n_samples, int sample,
                   const kx_format_desc *fmt, char *out, size_t cap, kx_error *err) {
  if (!out || cap == 0 || !fmt || n_samples < 1 || sample < 0 || sample >= n_samples)
    return kx_fail(err, KX_E_INTERNAL, "output: sample %d of %d", sample, n_samples);
  int n;
  if (n_samples == 1)
    n = snprintf(out, cap, "%s%s", clean_stem, fmt->single_suffix);
  else if (fmt->multi_prefix)
    n = snprintf(out, cap, "%s/%s%02d%s", clean_stem, fmt->multi_prefix, sample, fmt->multi_ext);
  else
    n = snprintf(out, cap, "%s/%s_%02d%s", clean_stem, base, sample, fmt->multi_ext);
  if (n < 0 || (size_t)n >= cap || n >= KX_PATH_MAX)
    return kx_fail(err, KX_E_BAD_PATH, "output: the path for '" KX_PATH_FMT "' would be too long",
                   KX_PATH_ARG(clean_stem));
  const char *slash = strrchr(out, '/');
  const char *name = slash ? slash + 1 : out;
  if (strlen(name) > KX_NAME_BYTES)
    return kx_fail(err, KX_E_BAD_PATH, "output: file name '%.*s...' would be longer than %d bytes",
                   kx_name_show_len(name, 60), name, KX_NAME_BYTES);
  return 0;
}

static int cmp_str_ptr(const void *a, const void *b) {
  return strcmp(*(const char *const *)a, *(const char *const *)b);
}

int kx_name_check_unique(const char *const *paths, int n, kx_error *err) {
  if (n < 2)
    return 0;
  const char **sorted = malloc((size_t)n * sizeof *sorted);
  if (!sorted)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  memcpy(sorted, paths, (size_t)n * sizeof *sorted);
  qsort(sorted, (size_t)n, sizeof *sorted, cmp_str_ptr);
  int rc = 0;
  for (int i = 1; i < n; i++) {
    if (strcmp(sorted[i - 1], sorted[i]) == 0) {
      rc = kx_fail(err, KX_E_BAD_PATH,
                   "output: two files of this request would both be written to '" KX_PATH_FMT "'",
                   KX_PATH_ARG(sorted[i]));
      break;
    }
  }
  free(sorted);
  return rc;
}
