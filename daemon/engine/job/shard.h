/* --shard K/N: a stable 1/N of a dataset's inputs, chosen by a hash of each input's path
 * relative to its root, so that N machines given K = 1..N convert every input exactly once
 * with no coordination. The hash is zlib's crc32 of the path's bytes (Python:
 * zlib.crc32(path.encode())); an input is shard K's when that hash mod N is K - 1. */
#ifndef KX_JOB_SHARD_H
#define KX_JOB_SHARD_H

#include <stdint.h>

#include "common/kx_error.h"

#define KX_SHARD_MAX 1000000 /* most shards a run is split in */

typedef struct kx_shard {
  uint32_t k, n; /* 1 <= k <= n; n = 0: no sharding (every input kept) */
} kx_shard;

/* zlib's crc32 of the NUL-terminated string s. */
uint32_t kx_shard_hash(const char *s);

/* Parses "K/N": decimal digits only (no sign, space or leading zero), 1 <= K <= N <=
 * KX_SHARD_MAX; bad_request naming `flag` otherwise. */
int kx_shard_parse(const char *s, const char *flag, kx_shard *out, kx_error *err);

/* 1 when the input at rel (its path relative to its root) is the shard's; always 1 without
 * sharding (n = 0). */
int kx_shard_keeps(const kx_shard *s, const char *rel);

#endif
