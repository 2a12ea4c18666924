/* What SigV4 needs from us beside curl's signer (CURLOPT_AWS_SIGV4): the payload's SHA-256
 * (curl 7.88 sends no x-amz-content-sha256, and S3 refuses the signature without it) and
 * URLs already in canonical form (curl signs the path and query as given). */
#ifndef KX_S3_SIGN_H
#define KX_S3_SIGN_H

#include <stddef.h>

/* Lowercase hex SHA-256 of len bytes at p, NUL-terminated in out. */
void kx_s3_sha256_hex(const void *p, size_t len, char out[65]);

/* SigV4's URI encoding: everything but A-Z a-z 0-9 - _ . ~ as %XX (uppercase), '/' kept when
 * keep_slash. Returns the length written, or -1 when it does not fit in cap. */
int kx_s3_uri_encode(const char *in, int keep_slash, char *out, size_t cap);

typedef struct kx_s3_param {
  const char *name;
  const char *value; /* NULL or "": "name=" */
} kx_s3_param;

/* The canonical query string of n parameters: names sorted, names and values encoded,
 * joined with '&' (every parameter as name=value, "uploads=" included). Returns its length,
 * or -1 when it does not fit. */
int kx_s3_query(const kx_s3_param *params, int n, char *out, size_t cap);

#endif
