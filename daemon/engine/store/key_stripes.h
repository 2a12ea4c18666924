/* Serialising work on sets of keys: each key falls in one of 64 stripes, and a holder of
 * a set of stripes excludes every other holder of any of them (two S3 commits that share
 * a key, so their completions never interleave). Unrelated keys rarely share a stripe;
 * when they do, they only wait for each other. */
#ifndef KX_STORE_KEY_STRIPES_H
#define KX_STORE_KEY_STRIPES_H

#include <pthread.h>
#include <stdint.h>

typedef struct kx_key_stripes {
  pthread_mutex_t mu;
  pthread_cond_t freed;
  uint64_t held; /* the stripes held now */
} kx_key_stripes;

void kx_key_stripes_init(kx_key_stripes *s);
void kx_key_stripes_destroy(kx_key_stripes *s);
/* The stripe of key, as a mask bit; OR them for a set of keys. */
uint64_t kx_key_stripe(const char *key);
/* Waits until none of mask's stripes is held, then holds them. wait_ms < 0: no limit.
 * Returns 0, or -1 when they were still held after wait_ms. */
int kx_key_stripes_hold(kx_key_stripes *s, uint64_t mask, long long wait_ms);
void kx_key_stripes_release(kx_key_stripes *s, uint64_t mask);

#endif
