/* Token files and constant-time token comparison. */
#include <errno.h>
#include <stdio.h>
#include <string.h>

#include "token.h"
#include "utf8.h"

static int is_trailing_space(int c) { return c == ' ' || c == '\t' || c == '\r'; }

int kx_token_read_file(const char *path, char out[KX_TOKEN_MAX], kx_error *err) {
  FILE *f = fopen(path, "rb");
  if (f == NULL)
    return kx_fail(err, KX_E_IO_ERROR, "token file %s: %s", path, strerror(errno));
  /* Stream the first line so trailing blanks past the limit do not count against it. */
  size_t kept = 0; /* bytes up to and including the last non-blank one */
  size_t n = 0;
  int c, too_long = 0, nul = 0;
  while ((c = getc(f)) != EOF && c != '\n') {
    if (c == '\0')
      nul = 1;
    if (n < KX_TOKEN_MAX - 1)
      out[n] = (char)c;
    n++;
    if (!is_trailing_space(c)) {
      kept = n;
      if (kept > KX_TOKEN_MAX - 1)
        too_long = 1;
    }
  }
  int rerr = ferror(f);
  fclose(f);
  if (rerr)
    return kx_fail(err, KX_E_IO_ERROR, "token file %s: read error", path);
  if (too_long)
    return kx_fail(err, KX_E_BAD_REQUEST, "token file %s: token longer than %d bytes", path,
                   KX_TOKEN_MAX - 1);
  if (nul)
    return kx_fail(err, KX_E_BAD_REQUEST, "token file %s: the token holds a NUL byte", path);
  if (kept == 0)
    return kx_fail(err, KX_E_BAD_REQUEST, "token file %s: the first line holds no token", path);
  /* A request's token is a JSON string, which must be UTF-8: another token could never be
   * sent, so the daemon would refuse every export. */
  size_t bad = kx_utf8_check((const uint8_t *)out, kept);
  if (bad != kept)
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "token file %s: the token is not valid UTF-8 (byte %zu); a request could "
                   "never carry it", path, bad);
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
