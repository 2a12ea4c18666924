/* --shard K/N; see shard.h. */
#include "job/shard.h"

#include <string.h>
#include <zlib.h>

uint32_t kx_shard_hash(const char *s) {
  uLong h = crc32(0L, Z_NULL, 0);
  size_t n = strlen(s);
  while (n > 0) { /* crc32 takes a uInt length */
    uInt k = n > (1u << 30) ? (1u << 30) : (uInt)n;
    h = crc32(h, (const Bytef *)s, k);
    s += k, n -= k;
  }
  return (uint32_t)h;
}

/* A decimal number of 1 to 9 digits without a leading zero; its end in *end. */
static int number(const char *s, const char **end, uint32_t *out) {
  uint32_t v = 0;
  const char *p = s;
  while (*p >= '0' && *p <= '9' && p - s < 10) v = v * 10 + (uint32_t)(*p++ - '0');
  if (p == s || p - s > 9 || s[0] == '0')
    return -1;
  *end = p;
  *out = v;
  return 0;
}

int kx_shard_parse(const char *s, const char *flag, kx_shard *out, kx_error *err) {
  const char *p = s ? s : "", *q;
  uint32_t k = 0, n = 0;
  if (number(p, &q, &k) < 0 || *q != '/' || number(q + 1, &q, &n) < 0 || *q != '\0')
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: expected K/N, two whole numbers from 1 (e.g. 2/8)",
                   flag);
  if (n > KX_SHARD_MAX)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: at most %d shards", flag, KX_SHARD_MAX);
  if (k > n)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: shard %u of %u: K must be from 1 to N", flag, k, n);
  out->k = k;
  out->n = n;
  return 0;
}

int kx_shard_keeps(const kx_shard *s, const char *rel) {
  return s->n == 0 || kx_shard_hash(rel) % s->n == s->k - 1;
}
