/* The in-flight budget; see budget.h. */
#include "budget.h"

#include <stddef.h>

void kx_budget_init(kx_budget *b, uint64_t limit) { *b = (kx_budget){.limit = limit}; }

static int fits(const kx_budget *b, uint64_t n) {
  return b->used == 0 || (n <= b->limit && b->used <= b->limit - n);
}

static void unlink_waiter(kx_budget *b, kx_budget_waiter *w) {
  if (w->prev != NULL)
    w->prev->next = w->next;
  else
    b->head = w->next;
  if (w->next != NULL)
    w->next->prev = w->prev;
  else
    b->tail = w->prev;
  w->prev = w->next = NULL;
  w->queued = 0;
  b->n_waiting--;
}

int kx_budget_take(kx_budget *b, kx_budget_waiter *w, uint64_t n) {
  w->need = n;
  /* nobody overtakes a waiter, or small requests could starve a large one */
  if (b->head == NULL && fits(b, n)) {
    b->used += n;
    return 1;
  }
  w->queued = 1;
  w->prev = b->tail;
  w->next = NULL;
  if (b->tail != NULL)
    b->tail->next = w;
  else
    b->head = w;
  b->tail = w;
  b->n_waiting++;
  return 0;
}

void kx_budget_release(kx_budget *b, uint64_t n) {
  b->used -= n;
  if (b->waking)
    return; /* the loop below sees the room */
  b->waking = 1;
  while (b->head != NULL && fits(b, b->head->need)) {
    kx_budget_waiter *w = b->head;
    unlink_waiter(b, w);
    b->used += w->need;
    w->granted(w);
  }
  b->waking = 0;
}

void kx_budget_cancel(kx_budget *b, kx_budget_waiter *w) {
  if (!w->queued)
    return;
  unlink_waiter(b, w);
  if (!b->waking)
    kx_budget_release(b, 0);
}

void kx_budget_set_limit(kx_budget *b, uint64_t limit) {
  b->limit = limit;
  kx_budget_release(b, 0);
}
