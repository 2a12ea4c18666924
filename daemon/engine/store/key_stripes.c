/* Key stripes; see key_stripes.h. */
#include "store/key_stripes.h"

#include <time.h>

void kx_key_stripes_init(kx_key_stripes *s) {
  pthread_mutex_init(&s->mu, NULL);
  pthread_cond_init(&s->freed, NULL);
  s->held = 0;
}

void kx_key_stripes_destroy(kx_key_stripes *s) {
  pthread_cond_destroy(&s->freed);
  pthread_mutex_destroy(&s->mu);
}

uint64_t kx_key_stripe(const char *key) {
  uint32_t h = 2166136261u; /* FNV-1a */
  for (const char *p = key; *p; p++) h = (h ^ (uint8_t)*p) * 16777619u;
  return UINT64_C(1) << (h % 64);
}

int kx_key_stripes_hold(kx_key_stripes *s, uint64_t mask, long long wait_ms) {
  struct timespec until;
  clock_gettime(CLOCK_REALTIME, &until);
  if (wait_ms < 0)
    wait_ms = 86400000LL;
  until.tv_sec += (time_t)(wait_ms / 1000);
  until.tv_nsec += (long)(wait_ms % 1000) * 1000000L;
  if (until.tv_nsec >= 1000000000L) {
    until.tv_sec++;
    until.tv_nsec -= 1000000000L;
  }
  int rc = 0;
  pthread_mutex_lock(&s->mu);
  while ((s->held & mask) != 0 && rc == 0) rc = pthread_cond_timedwait(&s->freed, &s->mu, &until);
  int got = (s->held & mask) == 0;
  if (got)
    s->held |= mask;
  pthread_mutex_unlock(&s->mu);
  return got ? 0 : -1;
}

void kx_key_stripes_release(kx_key_stripes *s, uint64_t mask) {
  pthread_mutex_lock(&s->mu);
  s->held &= ~mask;
  pthread_cond_broadcast(&s->freed);
  pthread_mutex_unlock(&s->mu);
}
