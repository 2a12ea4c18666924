/* Listeners, the connection set and shutdown; see server.h. */
#include "server.h"

#include <errno.h>
#include <netdb.h>
#include <netinet/in.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include "activation.h"
#include "conn.h"
#include "log.h"
#include "net.h"
#include "tls.h"


static void maybe_stopped(kx_server *s);
static void on_conn_freed(kx_conn_set *set);
static void on_listener_closed(uv_handle_t *h);
static char *metrics_render(void *ctx);
static void on_http_closed(kx_metrics_http *h);

/* ---- accepting --------------------------------------------------------- */

static void on_connection(uv_stream_t *listener, int status);

static void on_spare_closed(uv_handle_t *h) {
  kx_server *s = h->data;
  s->spare_open = 0;
  /* Each stalled listener's connection still waits: it gets a kx_conn now, or the spare
   * again, or waits for the next turn (the list is refilled as that happens). */
  uv_stream_t *stalled[sizeof s->stalled / sizeof s->stalled[0]];
  int n = s->n_stalled;
  memcpy(stalled, s->stalled, sizeof stalled);
  s->n_stalled = 0;
  for (int i = 0; i < n; i++)
    if (!uv_is_closing((uv_handle_t *)stalled[i]))
      on_connection(stalled[i], 0);
  maybe_stopped(s);
}

/* libuv stops watching a listener while a connection it took in waits for uv_accept, so
 * one that kx_conn_accept could not take must still be accepted (into the spare handle)
 * and closed, dropping that client; otherwise the listener would serve no one again. */
static void reject_pending(kx_server *s, uv_stream_t *listener) {
  if (s->spare_open) {
    /* still closing from the last time: retried from on_spare_closed. A stalled listener
     * reports no connection until then, so there is room for each. */
    if (s->n_stalled < (int)(sizeof s->stalled / sizeof s->stalled[0]))
      s->stalled[s->n_stalled++] = listener;
    return;
  }
  int rc = listener->type == UV_TCP ? uv_tcp_init(s->loop, &s->spare.tcp)
                                    : uv_pipe_init(s->loop, &s->spare.pipe, 0);
  if (rc != 0) {
    kx_log("accept: cannot drop a connection (%s); this listener stops accepting", uv_strerror(rc));
    return;
  }
  s->spare_open = 1;
  s->spare.handle.data = s;
  uv_accept(listener, &s->spare.stream); /* on failure libuv has closed the socket */
  uv_close(&s->spare.handle, on_spare_closed);
}

static void on_connection(uv_stream_t *listener, int status) {
  kx_server *s = listener->data;
  if (status < 0) {
    kx_log("accept: %s", uv_strerror(status));
    return;
  }
  int busy = s->conns.n_served >= s->cfg->max_connections;
  int pending = 0;
  int rc = kx_conn_accept(&s->conns, listener, busy, &pending);
  if (rc < 0) {
    kx_log("accept: %s%s", uv_strerror(rc), pending ? ": connection dropped" : "");
    if (pending)
      reject_pending(s, listener);
  } else if (busy) {
    kx_log("connection refused: %d connections open (--max-connections)", s->conns.n_served);
  }
}

/* ---- Unix socket ------------------------------------------------------- */

/* A socket file left by a daemon that died is removed; one that answers belongs to a live
 * daemon, and anything that is not a socket is not ours to delete. */
static int unix_clear_stale(const char *path, kx_error *err) {
  struct stat st;
  if (lstat(path, &st) < 0)
    return errno == ENOENT ? 0
                           : kx_fail(err, KX_E_IO_ERROR, "--unix %s: %s", path, strerror(errno));
  if (!S_ISSOCK(st.st_mode))
    return kx_fail(err, KX_E_IO_ERROR, "--unix %s: exists and is not a socket", path);
  struct sockaddr_un sa = {.sun_family = AF_UNIX};
  if (strlen(path) >= sizeof sa.sun_path)
    return kx_fail(err, KX_E_BAD_PATH, "--unix %s: path too long", path);
  strcpy(sa.sun_path, path);
  int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0)
    return kx_fail(err, KX_E_IO_ERROR, "socket: %s", strerror(errno));
  int rc = connect(fd, (struct sockaddr *)&sa, sizeof sa);
  int e = errno;
  close(fd);
  if (rc == 0)
    return kx_fail(err, KX_E_IO_ERROR,
                   "--unix %s: another daemon is listening on this socket; not starting", path);
  if (e != ECONNREFUSED)
    return kx_fail(err, KX_E_IO_ERROR, "--unix %s: cannot tell whether it is in use: %s", path,
                   strerror(e));
  if (unlink(path) < 0 && errno != ENOENT)
    return kx_fail(err, KX_E_IO_ERROR, "--unix %s: cannot remove the stale socket: %s", path,
                   strerror(errno));
  kx_log("removed stale socket %s", path);
  return 0;
}

static int listen_unix(kx_server *s, const char *path, kx_error *err) {
  if (unix_clear_stale(path, err) < 0)
    return -1;
  int rc = uv_pipe_init(s->loop, &s->unix_listener, 0);
  if (rc != 0)
    return kx_fail(err, KX_E_INTERNAL, "uv_pipe_init: %s", uv_strerror(rc));
  s->unix_listener.data = s;
  s->unix_init = 1;
  s->listeners_open++;
  if ((rc = uv_pipe_bind(&s->unix_listener, path)) != 0)
    return kx_fail(err, KX_E_IO_ERROR, "--unix %s: bind: %s", path, uv_strerror(rc));
  s->unix_bound = 1;
  if (chmod(path, (mode_t)s->cfg->unix_mode) < 0)
    return kx_fail(err, KX_E_IO_ERROR, "--unix %s: chmod %o: %s", path, s->cfg->unix_mode,
                   strerror(errno));
  if ((rc = uv_listen((uv_stream_t *)&s->unix_listener, 128, on_connection)) != 0)
    return kx_fail(err, KX_E_IO_ERROR, "--unix %s: listen: %s", path, uv_strerror(rc));
  kx_log("listening on unix:%s", path);
  return 0;
}

/* ---- TCP --------------------------------------------------------------- */

static void log_tcp(uv_tcp_t *t) {
  uv_os_fd_t fd = -1;
  char addr[KX_NET_ADDR_TEXT] = "?";
  if (uv_fileno((uv_handle_t *)t, &fd) == 0)
    kx_net_socket_text(fd, 0, addr, sizeof addr);
  kx_log("listening on tcp:%s", addr);
}

/* Binds every address the host resolves to ("localhost": 127.0.0.1 and ::1); an address
 * family the machine lacks is skipped as long as one address binds. Port 0 binds only the
 * first address, so there is one port to report. */
int kx_server_resolve_tcp(const kx_config *cfg, const char *spec, struct addrinfo **res,
                          kx_error *err) {
  /* resolved without kx_net's token rule: kx_tls_check_listen has TCP's (TLS, then a token
   * or client certificates) */
  if (kx_net_resolve_listen("--tcp", spec, 1, 1, "write files", "--insecure-tcp", res, err) < 0)
    return -1;
  char what[300];
  snprintf(what, sizeof what, "--tcp %s", spec);
  for (struct addrinfo *ai = *res; ai != NULL; ai = ai->ai_next)
    if (kx_tls_check_listen(cfg, ai->ai_addr, what, err) < 0) {
      freeaddrinfo(*res);
      *res = NULL;
      return -1;
    }
  return 0;
}

/* ---- TLS --------------------------------------------------------------- */

static int tls_start(kx_server *s, kx_error *err) {
  if (kx_tls_ctx_new(s->cfg, &s->conns.tls_ctx, err) < 0)
    return -1;
  if (s->conns.tls_ctx != NULL) {
    char what[512];
    kx_tls_ctx_describe(s->conns.tls_ctx, what, sizeof what);
    kx_log_info("TLS on every TCP listener: %s %s%s%s", s->cfg->tls_cert, what,
                s->cfg->tls_client_ca != NULL ? "; client certificates from " : "",
                s->cfg->tls_client_ca != NULL ? s->cfg->tls_client_ca : "");
  }
  return 0;
}

void kx_server_tls_reload(kx_server *s) {
  if (s->conns.tls_ctx == NULL)
    return; /* turning TLS on needs a restart (kx_config_apply says so) */
  void *ctx;
  kx_error err;
  if (kx_tls_ctx_new(s->cfg, &ctx, &err) < 0) {
    kx_log_err("reload: %s; the running certificate and key are kept", err.message);
    return;
  }
  if (ctx == NULL)
    return;
  /* connections open keep the old context (OpenSSL counts its users); new ones get this */
  kx_tls_ctx_free(s->conns.tls_ctx);
  s->conns.tls_ctx = ctx;
  char what[512];
  kx_tls_ctx_describe(ctx, what, sizeof what);
  kx_log_info("reload: TLS certificate read from %s: %s", s->cfg->tls_cert, what);
}

static int listen_tcp(kx_server *s, const char *spec, kx_error *err) {
  struct addrinfo *res;
  if (kx_server_resolve_tcp(s->cfg, spec, &res, err) < 0)
    return -1; /* refused before anything is bound */
  int ok = 0, last = 0;
  for (struct addrinfo *ai = res; ai != NULL && s->n_tcp < KX_MAX_TCP_LISTENERS; ai = ai->ai_next) {
    uv_tcp_t *t = &s->tcp[s->n_tcp];
    int rc = uv_tcp_init(s->loop, t);
    if (rc != 0) {
      last = rc;
      break;
    }
    t->data = s;
    s->n_tcp++;
    s->listeners_open++;
    /* IPV6ONLY so that [::] and 0.0.0.0 can both be bound */
    unsigned flags = ai->ai_family == AF_INET6 ? UV_TCP_IPV6ONLY : 0;
    if ((rc = uv_tcp_bind(t, ai->ai_addr, flags)) == 0 &&
        (rc = uv_listen((uv_stream_t *)t, 128, on_connection)) == 0) {
      ok++;
      log_tcp(t);
      in_port_t want = ai->ai_family == AF_INET6 ? ((struct sockaddr_in6 *)ai->ai_addr)->sin6_port
                                                 : ((struct sockaddr_in *)ai->ai_addr)->sin_port;
      if (want == 0) /* port 0: one address, one port to report */
        break;
      continue;
    }
    last = rc;
    uv_close((uv_handle_t *)t, on_listener_closed);
    if (rc == UV_EADDRINUSE || rc == UV_EACCES) {
      ok = 0; /* someone else has the port: do not half-start */
      break;
    }
  }
  freeaddrinfo(res);
  if (ok == 0)
    return kx_fail(err, KX_E_IO_ERROR, "--tcp %s: bind: %s", spec,
                   last != 0 ? uv_strerror(last) : "no usable address");
  return 0;
}

/* ---- life cycle -------------------------------------------------------- */

/* Requests remove the kept versions unused for a second; this timer does it while none
 * come, so an idle daemon holds none for long. On a worker, as an unlink of a large file
 * frees its pages (milliseconds the loop would stall for). Unreferenced: it keeps no loop
 * alive. */
static void recycle_work(kx_pool_job *job) {
  kx_server *s = (kx_server *)((char *)job - offsetof(kx_server, recycle_job));
  kx_store_release_replaced(s->conns.store); /* set before the loop runs, never changed */
}

static void recycle_done(kx_pool_job *job) {
  kx_server *s = (kx_server *)((char *)job - offsetof(kx_server, recycle_job));
  s->recycle_queued = 0;
  maybe_stopped(s);
}

static void on_recycle(uv_timer_t *t) {
  kx_server *s = t->data;
  if (s->recycle_queued || s->shutting_down || s->conns.store == NULL)
    return;
  s->recycle_queued = 1;
  s->recycle_job = (kx_pool_job){.work = recycle_work, .done = recycle_done};
  kx_pool_submit(&s->pool, &s->recycle_job);
}

static void recycle_start(kx_server *s) {
  if (!s->cfg->reuse_replaced || uv_timer_init(s->loop, &s->recycle) != 0)
    return;
  s->recycle.data = s;
  s->recycle_init = 1;
  uv_timer_start(&s->recycle, on_recycle, 1000, 1000);
  uv_unref((uv_handle_t *)&s->recycle);
}

static void on_recycle_closed(uv_handle_t *h) {
  kx_server *s = h->data;
  s->recycle_init = 0;
  maybe_stopped(s);
}

int kx_server_start(kx_server *s, uv_loop_t *loop, const kx_config *cfg, kx_store *store,
                    kx_error *err) {
  memset(s, 0, sizeof *s);
  s->loop = loop;
  s->cfg = cfg;
  kx_stats_init(&s->stats, uv_hrtime());
  kx_metrics_init(&s->metrics);
  kx_budget_init(&s->budget, cfg->max_inflight);
  s->conns = (kx_conn_set){.loop = loop,
                           .cfg = cfg,
                           .stats = &s->stats,
                           .pool = &s->pool,
                           .budget = &s->budget,
                           .store = store,
                           .metrics = &s->metrics,
                           .on_freed = on_conn_freed};
  int rc = kx_pool_init(&s->pool, loop, cfg->workers);
  if (rc != 0) {
    s->stopped = 1;
    return kx_fail(err, KX_E_INTERNAL, "worker pool: %s", uv_strerror(rc));
  }
  s->pool_started = 1;
  recycle_start(s);
  if (cfg->n_listen_fds > 0 /* sockets passed by systemd replace unix and tcp */
          ? kx_activation_listen(s, on_connection, err) < 0
          : (cfg->unix_path != NULL && listen_unix(s, cfg->unix_path, err) < 0) ||
                (cfg->tcp != NULL && listen_tcp(s, cfg->tcp, err) < 0)) {
    kx_server_shutdown(s);
    return -1;
  }
  if ((cfg->tcp != NULL || cfg->n_listen_fds > 0) && tls_start(s, err) < 0) {
    kx_server_shutdown(s);
    return -1;
  }
  if (cfg->metrics != NULL) {
    s->http.render = metrics_render;
    s->http.ctx = s;
    s->http.on_closed = on_http_closed;
    if (kx_metrics_http_start(&s->http, loop, cfg, err) < 0) {
      kx_server_shutdown(s);
      return -1;
    }
    s->listeners_open++;
  }
  return 0;
}

void kx_server_set_store(kx_server *s, kx_store *store) { s->conns.store = store; }

static char *metrics_render(void *ctx) {
  kx_server *s = ctx;
  return kx_conn_set_metrics_text(&s->conns);
}

static void on_http_closed(kx_metrics_http *h) {
  kx_server *s = (kx_server *)((char *)h - offsetof(kx_server, http));
  s->listeners_open--;
  maybe_stopped(s);
}

static void on_conn_freed(kx_conn_set *set) {
  maybe_stopped((kx_server *)((char *)set - offsetof(kx_server, conns)));
}

static void on_listener_closed(uv_handle_t *h) {
  kx_server *s = h->data;
  s->listeners_open--;
  maybe_stopped(s);
}

static void on_grace_closed(uv_handle_t *h) {
  kx_server *s = h->data;
  s->grace_init = 0;
  maybe_stopped(s);
}

static void on_pool_closed(kx_pool *p) {
  kx_server *s = (kx_server *)((char *)p - offsetof(kx_server, pool));
  s->pool_started = 0;
  maybe_stopped(s);
}

/* Everything is closed once the listeners and connections are gone and no job is left:
 * then the pool and the grace timer close, and on_stopped runs after both. */
static void maybe_stopped(kx_server *s) {
  if (!s->shutting_down || s->listeners_open > 0 || s->conns.n_alive > 0 || s->spare_open ||
      kx_pool_pending(&s->pool) > 0)
    return;
  if (!s->stopped) {
    s->stopped = 1;
    if (s->grace_init && !uv_is_closing((uv_handle_t *)&s->grace))
      uv_close((uv_handle_t *)&s->grace, on_grace_closed);
    if (s->recycle_init && !uv_is_closing((uv_handle_t *)&s->recycle))
      uv_close((uv_handle_t *)&s->recycle, on_recycle_closed);
    if (s->pool_started)
      kx_pool_close(&s->pool, on_pool_closed);
  }
  if (s->pool_started || s->grace_init || s->recycle_init)
    return;
  kx_tls_ctx_free(s->conns.tls_ctx); /* no connection is left */
  s->conns.tls_ctx = NULL;
  if (s->on_stopped != NULL) {
    void (*cb)(kx_server *) = s->on_stopped;
    s->on_stopped = NULL;
    cb(s);
  }
}

/* The grace period is over: every connection closes, and the exports it still had queued
 * are skipped, so the pool drains quickly. */
static void grace_over(kx_server *s) {
  int n = kx_conn_set_close_all(&s->conns);
  if (n > 0)
    kx_log("grace period over: closed %d connection(s)", n);
}

static void on_grace(uv_timer_t *t) { grace_over(t->data); }

void kx_server_shutdown(kx_server *s) {
  if (s->shutting_down)
    return;
  s->shutting_down = 1;
  if (s->unix_bound) {
    unlink(s->cfg->unix_path);
    s->unix_bound = 0;
  }
  if (s->unix_init)
    uv_close((uv_handle_t *)&s->unix_listener, on_listener_closed);
  s->unix_init = 0;
  for (int i = 0; i < s->n_tcp; i++)
    if (!uv_is_closing((uv_handle_t *)&s->tcp[i]))
      uv_close((uv_handle_t *)&s->tcp[i], on_listener_closed);
  kx_metrics_http_close(&s->http);
  if (s->conns.head != NULL && uv_timer_init(s->loop, &s->grace) == 0) {
    s->grace.data = s;
    s->grace_init = 1;
    uv_timer_start(&s->grace, on_grace, (uint64_t)(s->cfg->grace_s * 1000.0), 0);
  }
  kx_conn_set_shutdown(&s->conns);
  maybe_stopped(s);
}

void kx_server_force_stop(kx_server *s) {
  kx_server_shutdown(s);
  if (s->grace_init)
    uv_timer_stop(&s->grace); /* closed with the rest in maybe_stopped */
  grace_over(s);
}

void kx_server_config_changed(kx_server *s) {
  kx_budget_set_limit(&s->budget, s->cfg->max_inflight);
  kx_conn_set_refresh(&s->conns);
}
