/* See metrics_http.h. */
#include "metrics_http.h"

#include <microhttpd.h>
#include <netdb.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>

#include "log.h"
#include "token.h"

#define CONTENT_TYPE "text/plain; version=0.0.4; charset=utf-8"

int kx_metrics_http_resolve(const kx_config *cfg, struct addrinfo **res, kx_error *err) {
  return kx_net_resolve_listen("--metrics", cfg->metrics, cfg->has_token, cfg->insecure_metrics,
                               "read the metrics", "--insecure-metrics", res, err);
}

/* libmicrohttpd's own messages go through our log, so a JSON log stays JSON lines and the
 * text log's escaping applies. Once it serves they are about clients (one per connection a
 * client dropped: a burst would be thousands of lines), so debug; at start, warnings. The
 * logger's closure is not passed back reliably (0.9.75 gives NULL), hence a flag of the
 * process, which has one metrics address. */
static int mhd_serving;

__attribute__((format(printf, 2, 0))) static void mhd_log(void *cls, const char *fmt, va_list ap) {
  (void)cls;
  char msg[512];
  vsnprintf(msg, sizeof msg, fmt, ap);
  size_t n = strlen(msg);
  while (n > 0 && (msg[n - 1] == '\n' || msg[n - 1] == '\r')) msg[--n] = '\0';
  kx_logp(mhd_serving ? KX_LOG_DEBUG : KX_LOG_WARNING, "metrics: %s", msg);
}

static enum MHD_Result reply(struct MHD_Connection *conn, unsigned status, char *body, int owned,
                             const char *auth) {
  struct MHD_Response *r = MHD_create_response_from_buffer(
      strlen(body), body, owned ? MHD_RESPMEM_MUST_FREE : MHD_RESPMEM_PERSISTENT);
  if (r == NULL) {
    if (owned)
      free(body);
    return MHD_NO;
  }
  MHD_add_response_header(r, MHD_HTTP_HEADER_CONTENT_TYPE, CONTENT_TYPE);
  if (auth != NULL)
    MHD_add_response_header(r, MHD_HTTP_HEADER_WWW_AUTHENTICATE, auth);
  enum MHD_Result rc = MHD_queue_response(conn, status, r);
  MHD_destroy_response(r);
  return rc;
}

static int bearer_ok(const kx_config *cfg, struct MHD_Connection *conn) {
  if (!cfg->has_token)
    return 1;
  const char *v = MHD_lookup_connection_value(conn, MHD_HEADER_KIND, MHD_HTTP_HEADER_AUTHORIZATION);
  static const char prefix[] = "Bearer ";
  return v != NULL && strncmp(v, prefix, sizeof prefix - 1) == 0 &&
         kx_token_equal(v + sizeof prefix - 1, cfg->token);
}

/* The connection's slot in h->conns, NULL when it could not be tracked. */
static kx_mconn *conn_slot(struct MHD_Connection *conn) {
  const union MHD_ConnectionInfo *i =
      MHD_get_connection_info(conn, MHD_CONNECTION_INFO_SOCKET_CONTEXT);
  return i != NULL ? i->socket_context : NULL;
}

/* Called once a request's headers are in, before any body: every request is answered right
 * then (a body is never read: libmicrohttpd closes the connection after such a reply), so
 * the token is checked before anything more is read. */
static enum MHD_Result on_request(void *cls, struct MHD_Connection *conn, const char *url,
                                  const char *method, const char *version, const char *upload_data,
                                  size_t *upload_size, void **state) {
  kx_metrics_http *h = cls;
  (void)version;
  (void)upload_data;
  if (*state != NULL) { /* not reached: the first call queues the reply */
    *upload_size = 0;
    return MHD_YES;
  }
  *state = h;
  kx_mconn *c = conn_slot(conn);
  if (c != NULL)
    kx_mconns_request(c);
  if (strcmp(method, "GET") != 0 && strcmp(method, "HEAD") != 0)
    return reply(conn, MHD_HTTP_METHOD_NOT_ALLOWED, "only GET /metrics\n", 0, NULL);
  if (strcmp(url, "/metrics") != 0)
    return reply(conn, MHD_HTTP_NOT_FOUND, "not found; the metrics are at /metrics\n", 0, NULL);
  if (!bearer_ok(h->cfg, conn))
    return reply(conn, MHD_HTTP_UNAUTHORIZED,
                 "this daemon has a token: send Authorization: Bearer TOKEN\n", 0,
                 "Bearer realm=\"kimodo-exportd\"");
  char *text = h->render(h->ctx);
  if (text == NULL)
    return reply(conn, MHD_HTTP_INTERNAL_SERVER_ERROR, "out of memory\n", 0, NULL);
  return reply(conn, MHD_HTTP_OK, text, 1, NULL);
}

/* A request is over (its reply sent, or the connection broke): the next one on this
 * connection has its own deadline. */
static void on_completed(void *cls, struct MHD_Connection *conn, void **state,
                         enum MHD_RequestTerminationCode toe) {
  kx_metrics_http *h = cls;
  (void)state;
  (void)toe;
  kx_mconn *c = conn_slot(conn);
  if (c != NULL)
    kx_mconns_replied(&h->conns, c, uv_now(h->loop));
}

static void on_connection(void *cls, struct MHD_Connection *conn, void **slot,
                          enum MHD_ConnectionNotificationCode toe) {
  kx_metrics_http *h = cls;
  if (toe == MHD_CONNECTION_NOTIFY_STARTED) {
    const union MHD_ConnectionInfo *i =
        MHD_get_connection_info(conn, MHD_CONNECTION_INFO_CONNECTION_FD);
    *slot = i != NULL ? kx_mconns_open(&h->conns, i->connect_fd, uv_now(h->loop)) : NULL;
    return;
  }
  if (*slot != NULL)
    kx_mconns_closed(&h->conns, *slot);
  *slot = NULL;
  /* libmicrohttpd stops watching its listen socket at the connection limit and watches it
   * again only at the start of a run after one closed; MHD_get_timeout does not say so,
   * so without another run a burst that reached the limit would leave it deaf for good. */
  h->rerun = 1;
}

static void on_timer(uv_timer_t *t);

/* The next run: right away after a connection closed, else at libmicrohttpd's timeout or
 * the earliest deadline, whichever comes first; none when there is nothing to wait for
 * (then only the epoll fd wakes it). */
static void arm(kx_metrics_http *h) {
  uint64_t now = uv_now(h->loop), wait = UINT64_MAX;
  MHD_UNSIGNED_LONG_LONG ms;
  if (h->rerun)
    wait = 0;
  else if (MHD_get_timeout(h->mhd, &ms) == MHD_YES)
    wait = (uint64_t)ms;
  uint64_t next = kx_mconns_next(&h->conns);
  if (next != 0 && (next <= now ? 0 : next - now) < wait)
    wait = next <= now ? 0 : next - now;
  if (wait == UINT64_MAX)
    uv_timer_stop(&h->timer);
  else
    uv_timer_start(&h->timer, on_timer, wait, 0);
}

/* Connections past their deadline are shut down first, so this same run frees them. */
static void run_mhd(kx_metrics_http *h) {
  kx_mconns_expire(&h->conns, uv_now(h->loop));
  h->rerun = 0;
  MHD_run(h->mhd);
  arm(h);
}

static void on_timer(uv_timer_t *t) { run_mhd(t->data); }
static void on_poll(uv_poll_t *p, int status, int events) {
  (void)status;
  (void)events;
  run_mhd(p->data);
}

int kx_metrics_http_start(kx_metrics_http *h, uv_loop_t *loop, const kx_config *cfg,
                          kx_error *err) {
  h->cfg = cfg;
  h->loop = loop;
  struct addrinfo *res;
  if (kx_metrics_http_resolve(cfg, &res, err) < 0)
    return -1;
  unsigned flags = MHD_USE_EPOLL | MHD_USE_ERROR_LOG;
  if (res->ai_family == AF_INET6)
    flags |= MHD_USE_IPv6;
  kx_mconns_init(&h->conns, cfg->metrics_max_connections,
                 (uint64_t)(cfg->metrics_header_timeout_s * 1000.0 + 0.5));
  /* MHD takes the port from the address given; the first one the name resolves to. Its
   * own limit is ours: at it, new connections wait in the listen queue (a slot frees as
   * kx_mconns closes the oldest idle one). Its inactivity timeout is not used: every
   * request has a deadline. */
  h->mhd = MHD_start_daemon(flags, 0, NULL, NULL, on_request, h, MHD_OPTION_EXTERNAL_LOGGER,
                            mhd_log, NULL, MHD_OPTION_SOCK_ADDR, res->ai_addr,
                            MHD_OPTION_CONNECTION_LIMIT, (unsigned)cfg->metrics_max_connections,
                            MHD_OPTION_NOTIFY_CONNECTION, on_connection, h,
                            MHD_OPTION_NOTIFY_COMPLETED, on_completed, h, MHD_OPTION_END);
  freeaddrinfo(res);
  if (h->mhd == NULL)
    return kx_fail(err, KX_E_IO_ERROR, "--metrics %s: cannot listen there (in use?)", cfg->metrics);
  const union MHD_DaemonInfo *ep = MHD_get_daemon_info(h->mhd, MHD_DAEMON_INFO_EPOLL_FD);
  const union MHD_DaemonInfo *lf = MHD_get_daemon_info(h->mhd, MHD_DAEMON_INFO_LISTEN_FD);
  if (ep == NULL || uv_poll_init(loop, &h->poll, ep->epoll_fd) != 0) {
    MHD_stop_daemon(h->mhd);
    h->mhd = NULL;
    return kx_fail(err, KX_E_INTERNAL, "--metrics %s: cannot watch the HTTP server", cfg->metrics);
  }
  uv_timer_init(loop, &h->timer);
  h->poll.data = h->timer.data = h;
  h->handles = 2;
  uv_poll_start(&h->poll, UV_READABLE, on_poll);
  snprintf(h->addr, sizeof h->addr, "?");
  if (lf != NULL)
    kx_net_socket_text(lf->listen_fd, 0, h->addr, sizeof h->addr);
  kx_log("metrics on http://%s/metrics", h->addr);
  mhd_serving = 1;
  return 0;
}

static void on_handle_closed(uv_handle_t *hd) {
  kx_metrics_http *h = hd->data;
  if (--h->handles == 0 && h->on_closed != NULL)
    h->on_closed(h);
}

int kx_metrics_http_close(kx_metrics_http *h) {
  if (h->mhd == NULL)
    return 0;
  uv_close((uv_handle_t *)&h->poll, on_handle_closed); /* before its fd goes with MHD */
  uv_close((uv_handle_t *)&h->timer, on_handle_closed);
  MHD_stop_daemon(h->mhd);
  h->mhd = NULL;
  mhd_serving = 0;
  return 1;
}
