/* Waiting briefly for another thread's short step by spinning, before a condition
 * variable: a sleep and wake-up costs tens of microseconds, a spin only the CPU it holds.
 * One helper for every such wait (the worker pool's fanout, the job's fanout tasks). */
#ifndef KX_SPIN_H
#define KX_SPIN_H

#include <stdint.h>

#include "common/kx_clock.h"

static inline void kx_cpu_relax(void) {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_ia32_pause();
#endif
}

typedef struct kx_spin {
  uint64_t until; /* 0: no spinning (any more) */
  unsigned i;
  int (*ok)(void *arg); /* optional: 0 when the CPU is wanted elsewhere: stop spinning */
  void *ok_arg;
} kx_spin;

/* A spin of up to ns nanoseconds, none when ns is 0 or ok (may be NULL) says no; ok is
 * asked again with the clock. */
static inline kx_spin kx_spin_start(uint64_t ns, int (*ok)(void *arg), void *ok_arg) {
  kx_spin s = {.until = 0, .i = 0, .ok = ok, .ok_arg = ok_arg};
  if (ns > 0 && (ok == NULL || ok(ok_arg)))
    s.until = kx_now_ns() + ns;
  return s;
}

/* One pause; 0 once the spin is over (the clock and ok are read every 64 pauses). Loop as
 * `while (!done && kx_spin_more(&s))`, then wait on the condition variable. */
static inline int kx_spin_more(kx_spin *s) {
  if (s->until == 0)
    return 0;
  kx_cpu_relax();
  if (++s->i % 64 != 0)
    return 1;
  if (kx_now_ns() <= s->until && (s->ok == NULL || s->ok(s->ok_arg)))
    return 1;
  s->until = 0;
  return 0;
}

#endif
