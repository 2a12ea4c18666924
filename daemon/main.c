/* kimodo-exportd: start-up, signals, reload and shutdown. The settings (flags, config
 * file, --help) are settings.c's. */
#include <errno.h>
#include <limits.h>
#include <malloc.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <uv.h>

#include "activation.h"
#include "config.h"
#include "fdlimit.h"
#include "kxp.h"
#include "log.h"
#include "notify.h"
#include "settings.h"
#include "server.h"
#include "root.h"
#include "store/store.h"

typedef struct daemon_state {
  kx_server srv;
  kx_config cfg; /* srv.cfg points here; changed on the loop thread only (SIGHUP) */
  kx_strs *strs; /* cfg's strings from the config file */
  kx_cmdline cl;
  kx_notify notify;
  kx_store *store; /* the output root's */
  uv_signal_t sigint, sigterm, sighup;
  int signals;
} daemon_state;

static void on_signal(uv_signal_t *h, int signum) {
  daemon_state *d = h->data;
  if (d->srv.shutting_down) {
    /* The operator will not wait for --grace: close every connection now. */
    kx_log("%s again: closing every connection now (exports already running finish)",
           strsignal(signum));
    kx_server_force_stop(&d->srv);
    return;
  }
  kx_log("%s: shutting down (no new connections; waiting for requests in flight)",
         strsignal(signum));
  kx_server_shutdown(&d->srv);
  kx_notify_stopping(&d->notify);
}

/* Rebuilds the configuration as at start (defaults, file, flags, token file) and takes
 * over what can change while running; see kx_config_apply. The worker threads read only
 * cfg.fsync, which is never changed here. */
static void on_sighup(uv_signal_t *h, int signum) {
  daemon_state *d = h->data;
  (void)signum;
  if (d->srv.shutting_down) {
    kx_log_info("SIGHUP: shutting down, not reloading");
    return;
  }
  kx_notify_reloading(&d->notify);
  const char *from = d->cfg.config_path != NULL ? d->cfg.config_path : "the command line";
  kx_config next;
  kx_strs *strs = NULL;
  kx_error err;
  if (kx_config_load(&d->cl, &next, &strs, &err) < 0) {
    kx_log_err("reload: %s; the running configuration is kept", err.message);
  } else {
    int n = kx_config_apply(&d->cfg, &d->strs, &next, &strs);
    kx_log_configure(d->cfg.log_level, d->cfg.log_format);
    kx_log_info("reloaded the configuration from %s: %d setting(s) changed", from, n);
    if (n > 0) {
      kx_server_config_changed(&d->srv); /* budget waiters, timers, paused readers */
      kx_fdlimit_fit(&d->cfg);           /* max-connections may have grown */
    }
    kx_server_tls_reload(&d->srv);     /* certificate and key, re-read every time */
    kx_root_reload(&d->cfg, d->store); /* S3 credentials, re-read every time */
  }
  kx_strs_free(strs);
  kx_notify_ready(&d->notify, d->cfg.status_interval_s);
}

static void close_signals(daemon_state *d) {
  if (!d->signals)
    return;
  d->signals = 0;
  uv_close((uv_handle_t *)&d->sigint, NULL);
  uv_close((uv_handle_t *)&d->sigterm, NULL);
  uv_close((uv_handle_t *)&d->sighup, NULL);
  kx_notify_close(&d->notify);
}

static void on_stopped(kx_server *s) {
  daemon_state *d = (daemon_state *)((char *)s - offsetof(daemon_state, srv));
  close_signals(d);
}

static void free_state(daemon_state *d) {
  kx_strs_free(d->strs);
  kx_cmdline_free(&d->cl);
  free(d);
}

/* Opens (creating it when missing) and locks the output root, and removes the temporaries
 * a crash left. */
/* The output root's store (kx_root_open: a folder or an s3:// bucket), recovered; errors name
 * --root. */
static int open_root(const kx_config *cfg, kx_store **store, kx_error *err) {
  if (kx_root_open(cfg, store, err) < 0) {
    char msg[sizeof err->message];
    snprintf(msg, sizeof msg, "%s", err->message);
    return kx_fail(err, err->code, "--root %s: %s", cfg->root, msg);
  }
  return 0;
}

/* --check-config: 0 when everything holds, after printing the settings; 1 otherwise. */
static int check_config(daemon_state *d) {
  kx_error err;
  if (kx_config_check(&d->cfg, &err) < 0) {
    kx_log_err("%s", err.message);
    return 1;
  }
  printf("# kimodo-exportd --check-config: configuration OK (%s)\n",
         d->cfg.config_path != NULL ? d->cfg.config_path : "no config file");
  kx_config_print(stdout, &d->cfg);
  return 0;
}

int main(int argc, char **argv) {
  /* Every request allocates and frees the same few 0.1-4 MiB arrays. With glibc's default,
   * sliding thresholds they are mmapped and unmapped each time and page-faulted in again,
   * most of a request's CPU (tests/bench/README.md). Fixed thresholds keep them in the heap;
   * larger payloads are still mmapped and returned at once. */
  mallopt(M_MMAP_THRESHOLD, 4 << 20);
  mallopt(M_TRIM_THRESHOLD, 64 << 20);
  daemon_state *d = calloc(1, sizeof *d);
  if (d == NULL) {
    kx_log_err("out of memory");
    return 1;
  }
  int rc = kx_cmdline_parse(&d->cl, argc, argv);
  if (rc != 0) {
    free_state(d);
    if (rc > 0)
      return 0;
    /* --check-config reports any problem as 1, also a flag refused before it was seen */
    for (int i = 1; i < argc; i++)
      if (strcmp(argv[i], "--check-config") == 0)
        return 1;
    return 2;
  }
  int refused = d->cl.check_config ? 1 : 2; /* exit status for a refused configuration */
  kx_error err;
  kx_error_clear(&err);
  int n_fds;
  if (kx_config_load(&d->cl, &d->cfg, &d->strs, &err) < 0 ||
      (n_fds = kx_activation_take(&err)) < 0) {
    kx_log_err("%s", err.message);
    free_state(d);
    return refused;
  }
  d->cfg.n_listen_fds = n_fds;
  kx_log_configure(d->cfg.log_level, d->cfg.log_format);
  if (d->cl.check_config) {
    rc = check_config(d);
    free_state(d);
    return rc;
  }
  if (n_fds == 0 && d->cfg.unix_path == NULL && d->cfg.tcp == NULL) {
    kx_log_err("nothing to listen on: give --unix PATH or --tcp HOST:PORT");
    free_state(d);
    return 2;
  }
  /* what --check-config refuses is refused before anything is created or bound */
  if (kx_config_check(&d->cfg, &err) < 0 || kx_activation_check(&d->cfg, &err) < 0) {
    kx_log_err("%s", err.message);
    free_state(d);
    return 2;
  }
  if (n_fds > 0)
    kx_log_info("socket activation: %d socket(s) from systemd, used instead of unix and tcp",
                n_fds);
  kx_config *cfg = &d->cfg;
  signal(SIGPIPE, SIG_IGN); /* a vanished client is a write error, not a death */
  signal(SIGXFSZ, SIG_IGN); /* past RLIMIT_FSIZE a write fails with EFBIG: an io_error */
  kx_fdlimit_fit(cfg);

  uv_loop_t loop;
  if ((rc = uv_loop_init(&loop)) != 0) {
    kx_log_err("uv_loop_init: %s", uv_strerror(rc));
    free_state(d);
    return 1;
  }
  uv_signal_init(&loop, &d->sigint);
  uv_signal_init(&loop, &d->sigterm);
  uv_signal_init(&loop, &d->sighup);
  d->sigint.data = d->sigterm.data = d->sighup.data = d;
  d->signals = 1;
  uv_signal_start(&d->sigint, on_signal, SIGINT);
  uv_signal_start(&d->sigterm, on_signal, SIGTERM);
  uv_signal_start(&d->sighup, on_sighup, SIGHUP);
  kx_notify_init(&d->notify, &loop, &d->srv);

  /* Listeners first, then the output root: a daemon that cannot bind creates no root
   * folder, and one that cannot open its root removes the socket it bound. The loop has
   * not run yet, so no connection is served before the store is set. */
  int status = 0;
  kx_store *store = NULL;
  if (kx_server_start(&d->srv, &loop, cfg, NULL, &err) < 0 || open_root(cfg, &store, &err) < 0) {
    kx_log_err("%s", err.message);
    kx_notify_failed(&d->notify, err.message);
    kx_server_shutdown(&d->srv);
    close_signals(d);
    status = 1;
  } else {
    kx_server_set_store(&d->srv, store);
    d->store = store;
    d->srv.on_stopped = on_stopped;
    char abs[PATH_MAX];
    kx_log("kimodo-exportd %s ready: output root %s, %d workers", KXP_VERSION,
           realpath(cfg->root, abs) != NULL ? abs : cfg->root, d->srv.pool.n_threads);
    kx_notify_ready(&d->notify, cfg->status_interval_s); /* every listener is listening */
  }
  uv_run(&loop, UV_RUN_DEFAULT);
  if (status == 0)
    kx_log("stopped");
  rc = uv_loop_close(&loop);
  if (rc != 0)
    kx_log_err("uv_loop_close: %s", uv_strerror(rc)); /* a handle left open: a bug */
  if (store != NULL)
    kx_store_close(store);
  free_state(d);
  return status;
}
