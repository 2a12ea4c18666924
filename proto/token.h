/* Shared-secret tokens: one reading rule for the daemon's and the CLI's --token-file, and a
 * comparison whose time does not depend on the secret. */
#ifndef KX_TOKEN_H
#define KX_TOKEN_H

#include "common/kx_error.h"

#define KX_TOKEN_MAX 512 /* a token, NUL included */

/* Reads the token from the file's first line: the line ends at '\n', trailing spaces, tabs
 * and CRs are removed, leading ones are kept. Fails (err names the path) when the file cannot
 * be read or is not a regular file (io_error; a FIFO or device would block or never end),
 * or when the first line is too long, the token is empty, holds a NUL byte, is not UTF-8 (a request
 * could not carry it) or is longer than KX_TOKEN_MAX - 1 bytes (bad_request). Returns 0 or
 * -1. */
int kx_token_read_file(const char *path, char out[KX_TOKEN_MAX], kx_error *err);

/* 1 when the strings are equal. Always walks KX_TOKEN_MAX bytes, so the time does not tell
 * how much of a guess matched; strings longer than KX_TOKEN_MAX bytes never compare equal. */
int kx_token_equal(const char *a, const char *b);

#endif
