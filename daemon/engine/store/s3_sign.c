/* Payload hashes and canonical URLs for SigV4; see s3_sign.h. The hash is OpenSSL's:
 * libcurl is built on it here, so it costs no new library. */
#include "store/s3_sign.h"

#include <openssl/evp.h>
#include <stdlib.h>
#include <string.h>

void kx_s3_sha256_hex(const void *p, size_t len, char out[65]) {
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int n = 0;
  static const char hex[] = "0123456789abcdef";
  if (EVP_Digest(p, len, md, &n, EVP_sha256(), NULL) != 1 || n != 32) {
    out[0] = 0; /* only when OpenSSL itself is broken; the request then fails to sign */
    return;
  }
  for (unsigned i = 0; i < 32; i++) {
    out[2 * i] = hex[md[i] >> 4];
    out[2 * i + 1] = hex[md[i] & 15];
  }
  out[64] = 0;
}

static int unreserved(unsigned char c) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '-' ||
         c == '_' || c == '.' || c == '~';
}

int kx_s3_uri_encode(const char *in, int keep_slash, char *out, size_t cap) {
  static const char hex[] = "0123456789ABCDEF";
  size_t o = 0;
  for (const unsigned char *s = (const unsigned char *)in; *s; s++) {
    if (unreserved(*s) || (keep_slash && *s == '/')) {
      if (o + 1 >= cap)
        return -1;
      out[o++] = (char)*s;
    } else {
      if (o + 3 >= cap)
        return -1;
      out[o++] = '%';
      out[o++] = hex[*s >> 4];
      out[o++] = hex[*s & 15];
    }
  }
  if (o >= cap)
    return -1;
  out[o] = 0;
  return (int)o;
}

static int by_name(const void *a, const void *b) {
  return strcmp(((const kx_s3_param *)a)->name, ((const kx_s3_param *)b)->name);
}

int kx_s3_query(const kx_s3_param *params, int n, char *out, size_t cap) {
  kx_s3_param sorted[16];
  if (n < 0 || n > 16 || cap == 0)
    return -1;
  memcpy(sorted, params, (size_t)n * sizeof *params);
  qsort(sorted, (size_t)n, sizeof *sorted, by_name); /* our names need no encoding to sort */
  size_t o = 0;
  out[0] = 0;
  for (int i = 0; i < n; i++) {
    if (i > 0) {
      if (o + 1 >= cap)
        return -1;
      out[o++] = '&';
    }
    int k = kx_s3_uri_encode(sorted[i].name, 0, out + o, cap - o);
    if (k < 0 || o + (size_t)k + 1 >= cap)
      return -1;
    o += (size_t)k;
    out[o++] = '=';
    k = kx_s3_uri_encode(sorted[i].value ? sorted[i].value : "", 0, out + o, cap - o);
    if (k < 0)
      return -1;
    o += (size_t)k;
  }
  out[o] = 0;
  return (int)o;
}
