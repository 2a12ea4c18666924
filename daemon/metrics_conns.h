/* The /metrics front's connections (metrics_http.c): each must finish its request (headers
 * in, reply out) within a deadline from its accept or from its last reply, and at the cap
 * the oldest one without a request in progress is closed, so a slot is always free for the
 * next scraper. Closing is shutdown(2) of the socket: libmicrohttpd then sees the end of
 * the stream on its next run and frees the connection itself (the descriptor stays its
 * own). Times are milliseconds of the loop's clock. */
#ifndef KX_METRICS_CONNS_H
#define KX_METRICS_CONNS_H

#include <stdint.h>

typedef struct kx_mconn {
  struct kx_mconn *prev, *next; /* accept order: the oldest first */
  int fd;
  int busy;    /* its request is being answered */
  int closing; /* shut down; waiting for libmicrohttpd to notice */
  uint64_t deadline;
} kx_mconn;

typedef struct kx_mconns {
  kx_mconn *head, *tail;
  int n;
  int cap;            /* at least 2 */
  uint64_t timeout;   /* per request */
  uint64_t timed_out; /* connections closed by the deadline */
  uint64_t evicted;   /* connections closed to make room at the cap */
} kx_mconns;

void kx_mconns_init(kx_mconns *s, int cap, uint64_t timeout_ms);
/* A connection was accepted at now: tracked (NULL when out of memory, then it is shut
 * down); at the cap the oldest idle one is shut down. */
kx_mconn *kx_mconns_open(kx_mconns *s, int fd, uint64_t now);
/* Its request's headers are in (busy), or its reply is out (idle; a new deadline). */
void kx_mconns_request(kx_mconn *c);
void kx_mconns_replied(kx_mconns *s, kx_mconn *c, uint64_t now);
/* libmicrohttpd closed it: forgotten and freed. */
void kx_mconns_closed(kx_mconns *s, kx_mconn *c);
/* Shuts down every connection past its deadline at now; returns how many. */
int kx_mconns_expire(kx_mconns *s, uint64_t now);
/* The earliest deadline of a connection not yet shut down; 0 when there is none. */
uint64_t kx_mconns_next(const kx_mconns *s);

#endif
