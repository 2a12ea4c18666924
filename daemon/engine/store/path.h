/* Paths inside a store: the limits every store keeps, the prefix reserved for temporaries,
 * and how a path appears in a message. Pure string code, no file system. */
#ifndef KX_STORE_PATH_H
#define KX_STORE_PATH_H

#include <stddef.h>
#include <string.h>

#define KX_PATH_MAX 4096
#define KX_STEM_MAX 1024        /* an output stem, NUL included (job/naming.h) */
#define KX_NAME_BYTES 255       /* NAME_MAX on Linux file systems */
#define KX_TMP_PREFIX ".kxtmp-" /* reserved for the stores' temporaries */

/* rel as error messages show it: whole when shorter than cap, else its head and its tail
 * (the file name) around "...", cut at UTF-8 character boundaries. */
#define KX_SHOWN_MAX 200
void kx_name_shown(const char *rel, char *out, size_t cap);

/* Paths in messages are cut so the message keeps its end; the cut backs off to a character
 * boundary so a UTF-8 name does not end the message in half a character. Use as
 * printf("'" KX_PATH_FMT "'", KX_PATH_ARG(path)). */
#define KX_SHOW_MAX 160
#define KX_PATH_FMT "%.*s%s"
#define KX_PATH_ARG(p) kx_name_show_len(p, KX_SHOW_MAX), (p), (strlen(p) > KX_SHOW_MAX ? "..." : "")
/* Bytes of s to print when at most max fit: never ends inside a UTF-8 sequence. */
int kx_name_show_len(const char *s, size_t max);

/* The length of rel's folder part (0 at the root) and its last name. */
static inline size_t kx_path_dir_len(const char *rel) {
  const char *slash = strrchr(rel, '/');
  return slash ? (size_t)(slash - rel) : 0;
}
static inline const char *kx_path_base(const char *rel) {
  const char *slash = strrchr(rel, '/');
  return slash ? slash + 1 : rel;
}

/* "." or "..". */
int kx_name_is_dot(const char *p, size_t n);
/* Starts with KX_TMP_PREFIX. */
int kx_name_is_tmp(const char *p, size_t n);

#endif
