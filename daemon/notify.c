/* See notify.h. */
#include "notify.h"

#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <systemd/sd-daemon.h>
#include <time.h>

#include "log.h"

/* "STATUS=serving: 3 connections, 120 requests, 10 files written, 4 errors, 0 queued" */
static void status_line(kx_notify *n, char *buf, size_t cap) {
  kx_server *s = n->srv;
  snprintf(buf, cap,
           "STATUS=%s: %d connections, %" PRIu64 " requests, %" PRIu64 " files written, %" PRIu64
           " errors, %zu queued",
           s->shutting_down ? "stopping" : "serving", atomic_load(&s->stats.connections),
           (uint64_t)atomic_load(&s->stats.requests),
           (uint64_t)atomic_load(&s->stats.files_written), (uint64_t)atomic_load(&s->stats.errors),
           s->pool_started ? kx_pool_queue_depth(&s->pool) : (size_t)0);
}

static void notify_send(kx_notify *n, const char *state) {
  if (!n->enabled)
    return;
  int rc = sd_notify(0, state);
  if (rc < 0)
    kx_log_warn("sd_notify: %s", strerror(-rc));
}

static void send_status(kx_notify *n, const char *before) {
  char buf[512];
  int len = snprintf(buf, sizeof buf, "%s", before);
  status_line(n, buf + len, sizeof buf - (size_t)len);
  notify_send(n, buf);
}

static void on_timer(uv_timer_t *t) { send_status(t->data, ""); }

void kx_notify_init(kx_notify *n, uv_loop_t *loop, kx_server *srv) {
  n->srv = srv;
  n->timer_init = 0;
  n->enabled = getenv("NOTIFY_SOCKET") != NULL;
  if (n->enabled && uv_timer_init(loop, &n->timer) == 0) {
    n->timer.data = n;
    n->timer_init = 1;
  }
}

void kx_notify_ready(kx_notify *n, double interval_s) {
  send_status(n, "READY=1\n");
  if (!n->timer_init)
    return;
  uv_timer_stop(&n->timer);
  uint64_t ms = (uint64_t)(interval_s * 1000.0);
  if (interval_s > 0)
    uv_timer_start(&n->timer, on_timer, ms > 0 ? ms : 1, ms > 0 ? ms : 1);
}

void kx_notify_reloading(kx_notify *n) {
  /* MONOTONIC_USEC lets a Type=notify-reload manager (systemd 253+) match it to its SIGHUP */
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  char buf[128];
  snprintf(buf, sizeof buf, "RELOADING=1\nMONOTONIC_USEC=%" PRIu64 "\nSTATUS=reloading",
           (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u);
  notify_send(n, buf);
}

void kx_notify_stopping(kx_notify *n) { send_status(n, "STOPPING=1\n"); }

void kx_notify_failed(kx_notify *n, const char *why) {
  char buf[512];
  snprintf(buf, sizeof buf, "STATUS=failed: %s", why);
  notify_send(n, buf);
}

void kx_notify_close(kx_notify *n) {
  if (!n->timer_init)
    return;
  n->timer_init = 0;
  uv_close((uv_handle_t *)&n->timer, NULL);
}
