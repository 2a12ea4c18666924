/* kimodo-exportd: flags, start-up, signals and shutdown. */
#include <ctype.h>
#include <errno.h>
#include <getopt.h>
#include <inttypes.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <unistd.h>
#include <uv.h>

#include "config.h"
#include "kxp.h"
#include "log.h"
#include "paths.h"
#include "pool.h"
#include "server.h"
#include "token.h"

static void usage(FILE *out) {
  fprintf(out,
          "usage: kimodo-exportd [options]\n"
          "Receives motion batches over the KXP1 protocol and writes Kimodo NPZ, BVH,\n"
          "G1 MuJoCo CSV and AMASS NPZ files below an output root.\n"
          "\n"
          "  --root DIR             output root, created if missing (default %s)\n"
          "  --unix PATH            Unix socket to listen on; empty to disable\n"
          "                         (default %s)\n"
          "  --unix-mode MODE       permissions of the Unix socket, octal (default %04o)\n"
          "  --tcp HOST:PORT        also listen on TCP; HOST an IPv4 or [IPv6] literal or a\n"
          "                         name such as localhost; PORT 0 picks a free port\n"
          "                         (default: no TCP)\n"
          "  --workers N            export worker threads, 1 to 1024 (default: the CPUs this\n"
          "                         process may use, %d here)\n"
          "  --max-header BYTES     largest JSON header accepted; suffixes K M G as for\n"
          "                         --max-payload (default %u = 1 MiB)\n"
          "  --max-payload BYTES    largest payload accepted; suffixes K M G (KiB, MiB, GiB)\n"
          "                         (default %" PRIu64 " = 1 GiB); a payload is held in\n"
          "                         memory until its request is done\n"
          "  --max-outstanding N    requests in flight per connection before reading from\n"
          "                         it pauses, 1 to 1048576 (default %d)\n"
          "  --max-connections N    open connections, 1 to 1048576; more are answered busy\n"
          "                         (default %d)\n"
          "  --max-elements N       largest samples x frames x joints of one request\n"
          "                         (default %" PRIu64 ")\n"
          "  --max-inflight BYTES   payload bytes the whole daemon holds in memory; reading\n"
          "                         pauses beyond it (default %" PRIu64 " = 4 GiB)\n"
          "  --idle-timeout SECONDS close a connection with nothing in flight that sent\n"
          "                         nothing for this long; 0 never (default %g)\n"
          "  --frame-timeout SECONDS close a connection whose started frame does not\n"
          "                         complete within this (slow sender); 0 never (default %g)\n"
          "  --token-file FILE      require this token (the file's first line) on exports\n"
          "                         (default: no token)\n"
          "  --insecure-tcp         allow --tcp on a non-loopback address without a token\n"
          "  --fsync                fsync files and folders around each commit (default off)\n"
          "  --grace SECONDS        on SIGINT/SIGTERM, how long busy connections may finish\n"
          "                         before they are closed (default %g)\n"
          "  --help                 this text\n"
          "  --version              print the version\n",
          KX_DEFAULT_ROOT, KX_DEFAULT_UNIX, KX_DEFAULT_UNIX_MODE, kx_pool_default_workers(),
          KX_DEFAULT_MAX_HEADER, KX_DEFAULT_MAX_PAYLOAD, KX_DEFAULT_MAX_OUTSTANDING,
          KX_DEFAULT_MAX_CONNECTIONS, KX_DEFAULT_MAX_ELEMENTS, KX_DEFAULT_MAX_INFLIGHT,
          KX_DEFAULT_IDLE_TIMEOUT_S, KX_DEFAULT_FRAME_TIMEOUT_S, KX_DEFAULT_GRACE_S);
}

/* Byte counts: decimal digits with an optional K/M/G (binary) suffix. */
static int parse_size(const char *s, uint64_t max, uint64_t *out) {
  char *end;
  errno = 0;
  if (!isdigit((unsigned char)*s)) /* strtoull would take a sign or blanks */
    return -1;
  uint64_t v = strtoull(s, &end, 10);
  if (errno != 0 || end == s)
    return -1;
  unsigned shift = 0;
  if (*end == 'K' || *end == 'k')
    shift = 10;
  else if (*end == 'M' || *end == 'm')
    shift = 20;
  else if (*end == 'G' || *end == 'g')
    shift = 30;
  if (shift != 0)
    end++;
  if (*end != '\0' || (shift != 0 && v > (UINT64_MAX >> shift)))
    return -1;
  v <<= shift;
  if (v > max)
    return -1;
  *out = v;
  return 0;
}

/* Counts (workers, requests, connections): decimal digits only, from lo to hi. A size
 * suffix is refused here, so "--workers 1K" is an error rather than 1024 threads. */
static int parse_count(const char *s, int lo, int hi, int *out) {
  char *end;
  errno = 0;
  if (!isdigit((unsigned char)*s))
    return -1;
  unsigned long long v = strtoull(s, &end, 10);
  if (errno != 0 || *end != '\0' || v < (unsigned long long)lo || v > (unsigned long long)hi)
    return -1;
  *out = (int)v;
  return 0;
}

static int read_token(const char *path, kx_config *cfg) {
  kx_error err;
  if (kx_token_read_file(path, cfg->token, &err) < 0) {
    kx_log("--token-file: %s", err.message);
    return -1;
  }
  cfg->has_token = 1;
  return 0;
}

enum {
  OPT_ROOT = 256, OPT_UNIX, OPT_UNIX_MODE, OPT_TCP, OPT_WORKERS, OPT_MAX_HEADER,
  OPT_MAX_PAYLOAD, OPT_MAX_OUTSTANDING, OPT_MAX_CONNECTIONS, OPT_TOKEN_FILE, OPT_FSYNC,
  OPT_GRACE, OPT_MAX_ELEMENTS, OPT_MAX_INFLIGHT, OPT_IDLE_TIMEOUT, OPT_FRAME_TIMEOUT,
  OPT_INSECURE_TCP, OPT_HELP, OPT_VERSION
};

/* Returns 0 to run, 1 to exit 0 (help, version), -1 on a bad flag. */
static int parse_flags(int argc, char **argv, kx_config *cfg) {
  static const struct option opts[] = {
      {"root", required_argument, NULL, OPT_ROOT},
      {"unix", required_argument, NULL, OPT_UNIX},
      {"unix-mode", required_argument, NULL, OPT_UNIX_MODE},
      {"tcp", required_argument, NULL, OPT_TCP},
      {"workers", required_argument, NULL, OPT_WORKERS},
      {"max-header", required_argument, NULL, OPT_MAX_HEADER},
      {"max-payload", required_argument, NULL, OPT_MAX_PAYLOAD},
      {"max-outstanding", required_argument, NULL, OPT_MAX_OUTSTANDING},
      {"max-connections", required_argument, NULL, OPT_MAX_CONNECTIONS},
      {"token-file", required_argument, NULL, OPT_TOKEN_FILE},
      {"fsync", no_argument, NULL, OPT_FSYNC},
      {"grace", required_argument, NULL, OPT_GRACE},
      {"max-elements", required_argument, NULL, OPT_MAX_ELEMENTS},
      {"max-inflight", required_argument, NULL, OPT_MAX_INFLIGHT},
      {"idle-timeout", required_argument, NULL, OPT_IDLE_TIMEOUT},
      {"frame-timeout", required_argument, NULL, OPT_FRAME_TIMEOUT},
      {"insecure-tcp", no_argument, NULL, OPT_INSECURE_TCP},
      {"help", no_argument, NULL, OPT_HELP},
      {"version", no_argument, NULL, OPT_VERSION},
      {NULL, 0, NULL, 0}};
  memset(cfg, 0, sizeof *cfg);
  cfg->root = KX_DEFAULT_ROOT;
  cfg->unix_path = KX_DEFAULT_UNIX;
  cfg->unix_mode = KX_DEFAULT_UNIX_MODE;
  cfg->workers = kx_pool_default_workers();
  cfg->max_header = KX_DEFAULT_MAX_HEADER;
  cfg->max_payload = KX_DEFAULT_MAX_PAYLOAD;
  cfg->max_outstanding = KX_DEFAULT_MAX_OUTSTANDING;
  cfg->max_connections = KX_DEFAULT_MAX_CONNECTIONS;
  cfg->max_reply_bytes = KX_DEFAULT_MAX_REPLY_BYTES;
  cfg->grace_s = KX_DEFAULT_GRACE_S;
  cfg->idle_timeout_s = KX_DEFAULT_IDLE_TIMEOUT_S;
  cfg->frame_timeout_s = KX_DEFAULT_FRAME_TIMEOUT_S;
  cfg->max_elements = KX_DEFAULT_MAX_ELEMENTS;
  cfg->max_inflight = KX_DEFAULT_MAX_INFLIGHT;

  opterr = 0;
  int c;
  uint64_t v;
  char *end;
  while ((c = getopt_long(argc, argv, "", opts, NULL)) != -1) {
    switch (c) {
    case OPT_ROOT:
      if (*optarg == '\0') {
        kx_log("--root: empty");
        return -1;
      }
      cfg->root = optarg;
      break;
    case OPT_UNIX:
      cfg->unix_path = *optarg != '\0' ? optarg : NULL;
      break;
    case OPT_UNIX_MODE: {
      long m = strtol(optarg, &end, 8);
      if (*optarg == '\0' || *end != '\0' || m < 0 || m > 0777) {
        kx_log("--unix-mode %s: expected octal permissions such as 0660", optarg);
        return -1;
      }
      cfg->unix_mode = (int)m;
      break;
    }
    case OPT_TCP:
      cfg->tcp = optarg;
      break;
    case OPT_WORKERS:
      if (parse_count(optarg, 1, 1024, &cfg->workers) < 0) {
        kx_log("--workers %s: expected a number from 1 to 1024", optarg);
        return -1;
      }
      break;
    case OPT_MAX_HEADER:
      if (parse_size(optarg, UINT32_MAX - 1, &v) < 0 || v < 2) {
        kx_log("--max-header %s: expected bytes, at least 2, below 4 GiB (suffix K, M or G "
               "allowed)", optarg);
        return -1;
      }
      cfg->max_header = (uint32_t)v;
      break;
    case OPT_MAX_PAYLOAD:
      if (parse_size(optarg, (uint64_t)SIZE_MAX >> 1, &v) < 0) {
        kx_log("--max-payload %s: expected bytes (suffix K, M or G allowed)", optarg);
        return -1;
      }
      cfg->max_payload = v;
      break;
    case OPT_MAX_OUTSTANDING:
      if (parse_count(optarg, 1, 1 << 20, &cfg->max_outstanding) < 0) {
        kx_log("--max-outstanding %s: expected a number from 1 to %d", optarg, 1 << 20);
        return -1;
      }
      break;
    case OPT_MAX_CONNECTIONS:
      if (parse_count(optarg, 1, 1 << 20, &cfg->max_connections) < 0) {
        kx_log("--max-connections %s: expected a number from 1 to %d", optarg, 1 << 20);
        return -1;
      }
      break;
    case OPT_TOKEN_FILE:
      if (read_token(optarg, cfg) < 0)
        return -1;
      break;
    case OPT_FSYNC:
      cfg->fsync = 1;
      break;
    case OPT_GRACE:
      cfg->grace_s = strtod(optarg, &end);
      if (*optarg == '\0' || *end != '\0' || !(cfg->grace_s >= 0 && cfg->grace_s <= 86400)) {
        kx_log("--grace %s: expected seconds from 0 to 86400", optarg);
        return -1;
      }
      break;
    case OPT_MAX_ELEMENTS:
      if (parse_size(optarg, UINT64_MAX, &cfg->max_elements) < 0 || cfg->max_elements == 0) {
        kx_log("--max-elements %s: expected a positive number (suffix K, M or G allowed)",
               optarg);
        return -1;
      }
      break;
    case OPT_MAX_INFLIGHT:
      if (parse_size(optarg, UINT64_MAX, &cfg->max_inflight) < 0 || cfg->max_inflight == 0) {
        kx_log("--max-inflight %s: expected bytes, above 0 (suffix K, M or G allowed)", optarg);
        return -1;
      }
      break;
    case OPT_IDLE_TIMEOUT:
    case OPT_FRAME_TIMEOUT: {
      double *t = c == OPT_IDLE_TIMEOUT ? &cfg->idle_timeout_s : &cfg->frame_timeout_s;
      *t = strtod(optarg, &end);
      if (*optarg == '\0' || *end != '\0' || !(*t >= 0 && *t <= 86400)) {
        kx_log("%s %s: expected seconds from 0 to 86400 (0: never)",
               c == OPT_IDLE_TIMEOUT ? "--idle-timeout" : "--frame-timeout", optarg);
        return -1;
      }
      break;
    }
    case OPT_INSECURE_TCP:
      cfg->insecure_tcp = 1;
      break;
    case OPT_HELP:
      usage(stdout);
      return 1;
    case OPT_VERSION:
      printf("kimodo-exportd %s (protocol KXP1)\n", KXP_VERSION);
      return 1;
    default:
      if (optopt != 0 && optopt < 256)
        kx_log("unknown option -%c (try --help)", optopt);
      else if (optopt >= OPT_ROOT)
        kx_log("option %s needs a value (try --help)", argv[optind - 1]);
      else
        kx_log("unknown option %s (try --help)", argv[optind - 1]);
      return -1;
    }
  }
  if (optind < argc) {
    kx_log("unexpected argument %s (try --help)", argv[optind]);
    return -1;
  }
  if (cfg->unix_path == NULL && cfg->tcp == NULL) {
    kx_log("nothing to listen on: give --unix PATH or --tcp HOST:PORT");
    return -1;
  }
  return 0;
}

typedef struct daemon_state {
  kx_server srv;
  uv_signal_t sigint, sigterm;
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
}

static void close_signals(daemon_state *d) {
  if (!d->signals)
    return;
  d->signals = 0;
  uv_close((uv_handle_t *)&d->sigint, NULL);
  uv_close((uv_handle_t *)&d->sigterm, NULL);
}

static void on_stopped(kx_server *s) {
  daemon_state *d = (daemon_state *)((char *)s - offsetof(daemon_state, srv));
  close_signals(d);
}

int main(int argc, char **argv) {
  kx_config cfg;
  int rc = parse_flags(argc, argv, &cfg);
  if (rc != 0)
    return rc > 0 ? 0 : 2;
  signal(SIGPIPE, SIG_IGN); /* a vanished client is a write error, not a death */
  signal(SIGXFSZ, SIG_IGN); /* past RLIMIT_FSIZE a write fails with EFBIG: an io_error */

  kx_error err;
  kx_error_clear(&err);
  int root_fd = kx_paths_open_root(cfg.root, &err);
  if (root_fd < 0) {
    kx_log("--root %s: %s", cfg.root, err.message);
    return 1;
  }
  /* One daemon per root: the sweep below would delete another live daemon's temporaries.
   * The lock lives as long as root_fd, i.e. the process. */
  if (flock(root_fd, LOCK_EX | LOCK_NB) < 0) {
    if (errno == EWOULDBLOCK) {
      kx_log("--root %s: another kimodo-exportd is already using this output root; "
          "refusing to start", cfg.root);
      close(root_fd);
      return 1;
    }
    /* A file system without locks (ENOLCK on some NFS): run, but without the sweep, which
     * is only safe when no other daemon can be writing here. */
    kx_log("--root %s: cannot lock the output root (%s); leftover temporaries are not removed",
        cfg.root, strerror(errno));
  } else {
    int n_tmp = kx_paths_remove_temporaries(root_fd);
    if (n_tmp > 0)
      kx_log("removed %d leftover temporary file(s) below %s", n_tmp, cfg.root);
  }

  uv_loop_t loop;
  if ((rc = uv_loop_init(&loop)) != 0) {
    kx_log("uv_loop_init: %s", uv_strerror(rc));
    close(root_fd);
    return 1;
  }
  daemon_state *d = calloc(1, sizeof *d);
  if (d == NULL) {
    kx_log("out of memory");
    return 1;
  }
  uv_signal_init(&loop, &d->sigint);
  uv_signal_init(&loop, &d->sigterm);
  d->sigint.data = d->sigterm.data = d;
  d->signals = 1;
  uv_signal_start(&d->sigint, on_signal, SIGINT);
  uv_signal_start(&d->sigterm, on_signal, SIGTERM);

  int status = 0;
  if (kx_server_start(&d->srv, &loop, &cfg, root_fd, &err) < 0) {
    kx_log("%s", err.message);
    close_signals(d);
    status = 1;
  } else {
    d->srv.on_stopped = on_stopped;
    kx_log("kimodo-exportd %s ready", KXP_VERSION);
  }
  uv_run(&loop, UV_RUN_DEFAULT);
  if (status == 0)
    kx_log("stopped");
  rc = uv_loop_close(&loop);
  if (rc != 0)
    kx_log("uv_loop_close: %s", uv_strerror(rc)); /* a handle left open: a bug */
  free(d);
  close(root_fd);
  return status;
}
