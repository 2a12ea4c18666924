/* The daemon's --max-inflight budget: the bytes (payload and working set) held in memory by
 * requests being received, queued or running. A request that does not fit waits in a first come, first
 * served queue and its waiter's callback runs once its bytes have been reserved for it.
 * Loop thread only. */
#ifndef KX_BUDGET_H
#define KX_BUDGET_H

#include <stdint.h>

typedef struct kx_budget_waiter kx_budget_waiter;

struct kx_budget_waiter {
  kx_budget_waiter *prev, *next;
  uint64_t need; /* bytes asked for by the last kx_budget_take */
  int queued;    /* in the queue, waiting for room */
  /* need bytes are reserved for w now (it has left the queue) */
  void (*granted)(kx_budget_waiter *w);
};

typedef struct kx_budget {
  uint64_t used;  /* bytes reserved */
  uint64_t limit; /* --max-inflight */
  kx_budget_waiter *head, *tail;
  int n_waiting;
  int waking; /* inside the wake-up loop */
} kx_budget;

void kx_budget_init(kx_budget *b, uint64_t limit);
/* Reserves n bytes for w. Returns 1 when reserved, or 0 when w must wait: it is queued
 * behind earlier waiters and w->granted runs once its n bytes have been reserved. When
 * nothing at all is reserved a request is admitted whatever its size, so one within
 * --max-payload always runs. */
int kx_budget_take(kx_budget *b, kx_budget_waiter *w, uint64_t n);
/* Gives back n reserved bytes and grants the waiters that now fit, in order. */
void kx_budget_release(kx_budget *b, uint64_t n);
/* A queued waiter gives up (its connection closes); those behind it may fit now. Does
 * nothing when w is not queued. */
void kx_budget_cancel(kx_budget *b, kx_budget_waiter *w);
/* A new --max-inflight (SIGHUP): waiters that fit it are granted. */
void kx_budget_set_limit(kx_budget *b, uint64_t limit);

#endif
