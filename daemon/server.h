/* Listeners (Unix socket, TCP), the connection set, the worker pool and the counters of
 * one daemon, and its orderly shutdown. Runs on the loop thread. */
#ifndef KX_SERVER_H
#define KX_SERVER_H

#include <uv.h>

#include "budget.h"
#include "config.h"
#include "conn.h"
#include "kxp.h"
#include "metrics.h"
#include "metrics_http.h"
#include "pool.h"
#include "stats.h"

#define KX_MAX_TCP_LISTENERS 4

typedef struct kx_server {
  uv_loop_t *loop;
  const kx_config *cfg;
  kx_pool pool;
  int pool_started;
  kx_stats stats;
  kx_metrics metrics;
  kx_metrics_http http; /* --metrics */

  uv_pipe_t unix_listener;
  int unix_init;  /* unix_listener is a live handle */
  int unix_bound; /* the socket file is ours to unlink */
  uv_tcp_t tcp[KX_MAX_TCP_LISTENERS];
  int n_tcp;          /* tcp[0..n_tcp) initialised (failed binds already closing) */
  int listeners_open; /* listener handles not yet closed */

  kx_budget budget;  /* --max-inflight, shared by every connection */
  kx_conn_set conns; /* the connections, open or still held by jobs */

  /* A connection that could not be given a kx_conn (out of memory) is accepted into this
   * handle and closed; listeners left waiting while it is closing are retried after. */
  union {
    uv_handle_t handle;
    uv_stream_t stream;
    uv_pipe_t pipe;
    uv_tcp_t tcp;
  } spare;
  int spare_open; /* spare is initialised and not yet closed */
  uv_stream_t *stalled[1 + KX_MAX_TCP_LISTENERS];
  int n_stalled;

  int shutting_down;
  int stopped; /* the pool closing, nothing left to do */
  uv_timer_t grace;
  int grace_init;
  uv_timer_t recycle; /* --reuse-replaced: removes kept versions while no request comes */
  int recycle_init;
  kx_pool_job recycle_job; /* the removal, on a worker: unlinks free pages */
  int recycle_queued;
  void (*on_stopped)(struct kx_server *); /* everything closed but the caller's handles */
} kx_server;

/* Starts the pool and binds the listeners of cfg (and --metrics). On failure returns -1
 * with *err set; the caller still runs the loop so the handles opened so far close, then
 * exits. store may be NULL here and set with kx_server_set_store before the loop runs, so
 * that a daemon that cannot bind has not created its output root. */
int kx_server_start(kx_server *s, uv_loop_t *loop, const kx_config *cfg, kx_store *store,
                    kx_error *err);
void kx_server_set_store(kx_server *s, kx_store *store);
/* Stop accepting (listeners closed, the Unix socket file removed), close each connection
 * once it has nothing pending, force the rest closed after cfg->grace_s, then close the
 * pool and call on_stopped. Idempotent. */
void kx_server_shutdown(kx_server *s);
/* Ends the grace period now (for a second SIGINT/SIGTERM), shutting down first if need be:
 * every connection is closed and its exports not yet started are skipped; exports already
 * running finish, then on_stopped follows as usual. */
void kx_server_force_stop(kx_server *s);

/* The live settings in cfg changed (a SIGHUP reload): waiters that now fit a larger
 * --max-inflight are admitted, and every connection re-evaluates its pausing
 * (--max-outstanding) and its idle and frame timeouts. */
void kx_server_config_changed(kx_server *s);

/* SIGHUP: the TLS certificate and key (and client CA) are read again; new connections get
 * them, open ones keep theirs. Files that do not load are logged and the running pair kept. */
void kx_server_tls_reload(kx_server *s);

/* Resolves spec ("HOST:PORT" or "[V6]:PORT", PORT 0-65535; err names --tcp) for listening
 * and applies kx_tls_check_listen to every address, so the daemon and --check-config
 * refuse the same things. *res is for freeaddrinfo. */
struct addrinfo;
int kx_server_resolve_tcp(const kx_config *cfg, const char *spec, struct addrinfo **res,
                          kx_error *err);

#endif
