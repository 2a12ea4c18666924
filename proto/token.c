/* Token files and constant-time token comparison. */
#include <errno.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>

#include "token.h"
#include "common/file.h"
#include "common/utf8.h"

/* The first line may carry this many bytes past the longest token (trailing blanks); a
 * longer one is refused without reading on, so no file makes the reader loop or allocate. */
#define KX_TOKEN_LINE_SLACK 4096
#define KX_TOKEN_LINE_MAX (KX_TOKEN_MAX + KX_TOKEN_LINE_SLACK)

static int is_trailing_space(int c) { return c == ' ' || c == '\t' || c == '\r'; }

int kx_token_read_file(const char *path, char out[KX_TOKEN_MAX], kx_error *err) {
  int fd = kx_file_open_regular(path, "token file", err);
  if (fd < 0)
    return -1;
  char line[KX_TOKEN_LINE_MAX + 1];
  ssize_t got = kx_file_read_upto(fd, line, sizeof line, 1);
  int e = errno;
  close(fd);
  if (got < 0)
    return kx_fail(err, KX_E_IO_ERROR, "token file %s: %s", path, strerror(e));
  const char *nl = memchr(line, '\n', (size_t)got);
  size_t n = nl != NULL ? (size_t)(nl - line) : (size_t)got;
  if (n > KX_TOKEN_LINE_MAX)
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "token file %s: the first line is too long (over %d bytes; a token has at "
                   "most %d)",
                   path, KX_TOKEN_LINE_MAX, KX_TOKEN_MAX - 1);
  size_t kept = n; /* trailing blanks past the limit do not count against it */
  while (kept > 0 && is_trailing_space((unsigned char)line[kept - 1])) kept--;
  if (kept > KX_TOKEN_MAX - 1)
    return kx_fail(err, KX_E_BAD_REQUEST, "token file %s: token longer than %d bytes", path,
                   KX_TOKEN_MAX - 1);
  if (memchr(line, '\0', kept) != NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "token file %s: the token holds a NUL byte", path);
  if (kept == 0)
    return kx_fail(err, KX_E_BAD_REQUEST, "token file %s: the first line holds no token", path);
  /* A request's token is a JSON string, which must be UTF-8: another token could never be
   * sent, so the daemon would refuse every export. */
  size_t bad = kx_utf8_check((const uint8_t *)line, kept);
  if (bad != kept)
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "token file %s: the token is not valid UTF-8 (byte %zu); a request could "
                   "never carry it",
                   path, bad);
  memcpy(out, line, kept);
  out[kept] = '\0';
  return 0;
}

int kx_token_equal(const char *a, const char *b) {
  /* Each index stops at its string's NUL, so neither string is read past its end. */
  size_t ia = 0, ib = 0;
  unsigned char d = 0;
  for (size_t i = 0; i < KX_TOKEN_MAX; i++) {
    unsigned char ca = (unsigned char)a[ia], cb = (unsigned char)b[ib];
    d |= (unsigned char)(ca ^ cb);
    ia += ca != 0;
    ib += cb != 0;
  }
  d |= (unsigned char)(a[ia] | b[ib]); /* longer than KX_TOKEN_MAX: not equal */
  return d == 0;
}
