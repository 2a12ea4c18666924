/* Client connections (Unix pipe or TCP): the KXP1 decoder fed from the socket, requests
 * judged from their header before any payload memory is taken (dispatch.c), exports
 * handed to the pool, replies sent strictly in request order, backpressure (reading stops
 * while too much is outstanding or the daemon's in-flight budget is full), and the idle,
 * frame and write timeouts (timeouts.c). The server owns the set of them. */
#ifndef KX_CONN_H
#define KX_CONN_H

#include <uv.h>

#include "budget.h"
#include "config.h"
#include "pool.h"
#include "stats.h"
#include "store/store.h"

typedef struct kx_conn kx_conn;

/* What the connections of one daemon share. The server fills the first six fields and
 * on_freed before the first accept. */
typedef struct kx_conn_set {
  uv_loop_t *loop;
  const kx_config *cfg;
  kx_stats *stats;
  kx_pool *pool;
  kx_budget *budget;          /* --max-inflight */
  kx_store *store;            /* where exports are written; shared by the workers */
  struct kx_metrics *metrics; /* requests by result, durations (loop thread only) */
  void *tls_ctx;              /* TLS on TCP connections (tls.h), or NULL; the server's */
  /* a connection struct was freed (its handle closed and its jobs came back) */
  void (*on_freed)(struct kx_conn_set *set);

  int shutting_down; /* kx_conn_set_shutdown was called */
  kx_conn *head;     /* connections whose handle is open */
  int n_served;      /* of those, the ones counted against max_connections */
  int n_alive;       /* connection structs not yet freed (jobs may hold them) */
} kx_conn_set;

/* Accepts a pending connection of listener (pipe or tcp, per its type). With busy set
 * it is answered `busy` and closed. Returns 0 or a libuv error; *pending is set when the
 * error came before uv_accept (out of memory), so the connection still waits on the
 * listener and the caller must take it off (libuv stops watching a listener until then). */
int kx_conn_accept(kx_conn_set *set, uv_stream_t *listener, int busy, int *pending);
/* The daemon is shutting down: requests already sent (read, or waiting in the socket) are
 * answered, later ones get shutting_down; each connection closes once it is idle. */
void kx_conn_set_shutdown(kx_conn_set *set);
/* Shutdown's grace is over: every connection closes now and its exports not yet started
 * are skipped (one already running finishes). Returns how many were closed. */
int kx_conn_set_close_all(kx_conn_set *set);
/* The settings changed (SIGHUP): every connection re-evaluates its pausing and re-arms its
 * timeouts. */
void kx_conn_set_refresh(kx_conn_set *set);
/* The Prometheus text of the set's metrics with the gauges read now (malloc'd; dispatch.c),
 * NULL when out of memory or when the set has no metrics. */
char *kx_conn_set_metrics_text(const kx_conn_set *set);

#endif
