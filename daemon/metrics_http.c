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
 * text log's escaping applies. */
__attribute__((format(printf, 2, 0))) static void mhd_log(void *cls, const char *fmt, va_list ap) {
  (void)cls;
  char msg[512];
  vsnprintf(msg, sizeof msg, fmt, ap);
  size_t n = strlen(msg);
  while (n > 0 && (msg[n - 1] == '\n' || msg[n - 1] == '\r')) msg[--n] = '\0';
  kx_log_warn("metrics: %s", msg);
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

static enum MHD_Result on_request(void *cls, struct MHD_Connection *conn, const char *url,
                                  const char *method, const char *version, const char *upload_data,
                                  size_t *upload_size, void **state) {
  kx_metrics_http *h = cls;
  (void)version;
  (void)upload_data;
  (void)state;
  if (*upload_size != 0) {
    *upload_size = 0; /* a body means nothing here; dropped */
    return MHD_YES;
  }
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

static void on_timer(uv_timer_t *t);

/* MHD's work is done whenever its epoll fd is readable, and its timeouts re-armed after. */
static void run_mhd(kx_metrics_http *h) {
  MHD_run(h->mhd);
  MHD_UNSIGNED_LONG_LONG ms;
  if (MHD_get_timeout(h->mhd, &ms) == MHD_YES)
    uv_timer_start(&h->timer, on_timer, (uint64_t)ms, 0);
  else
    uv_timer_stop(&h->timer);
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
  struct addrinfo *res;
  if (kx_metrics_http_resolve(cfg, &res, err) < 0)
    return -1;
  unsigned flags = MHD_USE_EPOLL | MHD_USE_ERROR_LOG;
  if (res->ai_family == AF_INET6)
    flags |= MHD_USE_IPv6;
  /* MHD takes the port from the address given; the first one the name resolves to */
  h->mhd = MHD_start_daemon(flags, 0, NULL, NULL, on_request, h, MHD_OPTION_SOCK_ADDR, res->ai_addr,
                            MHD_OPTION_CONNECTION_TIMEOUT, (unsigned)10,
                            MHD_OPTION_CONNECTION_LIMIT, (unsigned)64, MHD_OPTION_EXTERNAL_LOGGER,
                            mhd_log, NULL, MHD_OPTION_END);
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
  return 1;
}
