/* sd_notify(3) for Type=notify units: READY=1 once listening, STATUS= with the counters
 * (at READY and then every cfg->status_interval_s), RELOADING=1 around a reload and
 * STOPPING=1 at shutdown. Without NOTIFY_SOCKET every call does nothing and no timer
 * runs. Loop thread only. */
#ifndef KX_NOTIFY_H
#define KX_NOTIFY_H

#include <uv.h>

#include "server.h"

typedef struct kx_notify {
  kx_server *srv;
  uv_timer_t timer;
  int timer_init; /* timer is a live handle */
  int enabled;    /* NOTIFY_SOCKET was set at init */
} kx_notify;

/* srv is read for the counters from kx_notify_ready on. */
void kx_notify_init(kx_notify *n, uv_loop_t *loop, kx_server *srv);
/* READY=1 with a STATUS=; (re)starts the periodic STATUS= every interval_s (0: none). Also
 * ends a reload. */
void kx_notify_ready(kx_notify *n, double interval_s);
void kx_notify_reloading(kx_notify *n);
/* STOPPING=1; the periodic STATUS= goes on, saying "stopping", until kx_notify_close. */
void kx_notify_stopping(kx_notify *n);
/* STATUS=failed: why (a start that did not get to READY). */
void kx_notify_failed(kx_notify *n, const char *why);
/* Closes the timer so the loop can end. Idempotent. */
void kx_notify_close(kx_notify *n);

#endif
