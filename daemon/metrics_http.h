/* GET /metrics over HTTP (--metrics HOST:PORT), served by libmicrohttpd on the daemon's
 * own loop: MHD runs without threads of its own (its epoll fd is watched by a uv_poll and
 * its timeouts by a uv_timer), so the handler reads the loop's counters and gauges
 * without locks. Each connection has a deadline per request and their number a cap
 * (metrics_conns.h). A non-loopback address needs the daemon's token (scrapers send
 * "Authorization: Bearer TOKEN") or --insecure-metrics; with a token every scrape must
 * carry it. */
#ifndef KX_METRICS_HTTP_H
#define KX_METRICS_HTTP_H

#include <uv.h>

#include "config.h"
#include "kxp.h"
#include "metrics_conns.h"
#include "net.h"

struct MHD_Daemon;
struct addrinfo;

typedef struct kx_metrics_http {
  struct MHD_Daemon *mhd;
  const kx_config *cfg;
  uv_loop_t *loop;
  uv_poll_t poll;
  uv_timer_t timer;
  int handles; /* of poll and timer, not yet closed */
  int rerun;   /* a connection closed during the last run: run again now */
  kx_mconns conns;
  char addr[KX_NET_ADDR_TEXT];
  /* the text to serve, malloc'd (NULL: out of memory) */
  char *(*render)(void *ctx);
  void *ctx;
  void (*on_closed)(struct kx_metrics_http *h);
} kx_metrics_http;

/* Resolves cfg->metrics and applies the loopback rule; what --check-config and start-up
 * refuse. *res is for freeaddrinfo. */
int kx_metrics_http_resolve(const kx_config *cfg, struct addrinfo **res, kx_error *err);

/* Binds cfg->metrics and starts serving. Returns 0, or -1 with err (nothing left open). */
int kx_metrics_http_start(kx_metrics_http *h, uv_loop_t *loop, const kx_config *cfg, kx_error *err);
/* Stops serving and closes the handles; on_closed runs once they are closed (not at all
 * when nothing was started). Returns 1 when on_closed will run, else 0. */
int kx_metrics_http_close(kx_metrics_http *h);

#endif
