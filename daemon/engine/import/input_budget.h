/* The bytes a command may still read, shared by the files it reads at once (convert
 * --jobs): taken with one atomic step, so two files cannot both count on the same bytes.
 * A plain uint64_t, read and changed through these alone. */
#ifndef KX_IMPORT_INPUT_BUDGET_H
#define KX_IMPORT_INPUT_BUDGET_H

#include <stdint.h>

static inline uint64_t kx_input_budget_left(const uint64_t *b) {
  return __atomic_load_n(b, __ATOMIC_RELAXED);
}

/* Takes n bytes when that many are left: 1, else 0 (nothing taken). */
static inline int kx_input_budget_take(uint64_t *b, uint64_t n) {
  uint64_t left = __atomic_load_n(b, __ATOMIC_RELAXED);
  do {
    if (n > left)
      return 0;
  } while (!__atomic_compare_exchange_n(b, &left, left - n, 1, __ATOMIC_RELAXED, __ATOMIC_RELAXED));
  return 1;
}

/* Gives back what a failed read took. */
static inline void kx_input_budget_give(uint64_t *b, uint64_t n) {
  __atomic_fetch_add(b, n, __ATOMIC_RELAXED);
}

#endif
