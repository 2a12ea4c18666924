/* The monotonic clock in nanoseconds, for spins, ages and deadlines inside one process. */
#ifndef KX_CLOCK_H
#define KX_CLOCK_H

#include <stdint.h>
#include <time.h>

static inline uint64_t kx_now_ns(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

#endif
