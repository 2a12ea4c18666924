/* See metrics_conns.h. */
#include "metrics_conns.h"

#include <stdlib.h>
#include <sys/socket.h>

void kx_mconns_init(kx_mconns *s, int cap, uint64_t timeout_ms) {
  *s = (kx_mconns){.cap = cap < 2 ? 2 : cap, .timeout = timeout_ms};
}

static void shut(kx_mconn *c) {
  if (!c->closing)
    shutdown(c->fd, SHUT_RDWR); /* libmicrohttpd reads the end and closes the descriptor */
  c->closing = 1;
}

kx_mconn *kx_mconns_open(kx_mconns *s, int fd, uint64_t now) {
  kx_mconn *c = calloc(1, sizeof *c);
  if (c == NULL) {
    shutdown(fd, SHUT_RDWR);
    return NULL;
  }
  c->fd = fd;
  c->deadline = now + s->timeout;
  c->prev = s->tail;
  if (s->tail != NULL)
    s->tail->next = c;
  else
    s->head = c;
  s->tail = c;
  if (++s->n < s->cap)
    return c;
  /* At the cap libmicrohttpd stops accepting: the oldest connection that is not being
   * answered goes, so the next one (a scraper behind a burst or slow clients) gets in. */
  int open = 0;
  for (kx_mconn *o = s->head; o != NULL; o = o->next) open += !o->closing;
  for (kx_mconn *o = s->head; o != c && open >= s->cap; o = o->next)
    if (!o->closing && !o->busy) {
      shut(o);
      s->evicted++;
      break;
    }
  return c;
}

void kx_mconns_request(kx_mconn *c) { c->busy = 1; }

void kx_mconns_replied(kx_mconns *s, kx_mconn *c, uint64_t now) {
  c->busy = 0;
  c->deadline = now + s->timeout;
}

void kx_mconns_closed(kx_mconns *s, kx_mconn *c) {
  if (c->prev != NULL)
    c->prev->next = c->next;
  else
    s->head = c->next;
  if (c->next != NULL)
    c->next->prev = c->prev;
  else
    s->tail = c->prev;
  s->n--;
  free(c);
}

int kx_mconns_expire(kx_mconns *s, uint64_t now) {
  int n = 0;
  for (kx_mconn *c = s->head; c != NULL; c = c->next)
    if (!c->closing && c->deadline <= now) {
      shut(c);
      s->timed_out++;
      n++;
    }
  return n;
}

uint64_t kx_mconns_next(const kx_mconns *s) {
  uint64_t next = 0;
  for (const kx_mconn *c = s->head; c != NULL; c = c->next)
    if (!c->closing && (next == 0 || c->deadline < next))
      next = c->deadline;
  return next;
}
