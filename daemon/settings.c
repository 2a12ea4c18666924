/* The settings table and its values: parsing, formatting and comparing each kind, the
 * defaults, and the strings a configuration holds. See options.h and options_table.h. */
#include "settings_table.h"

#include <ctype.h>
#include <errno.h>
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "common/kx_size.h"
#include "log.h"
#include "net.h"
#include "pool.h"

#define F(field) offsetof(kx_config, field)
#define SECONDS_EXPECT "expected seconds from 0 to 86400"

static const char *const log_formats[] = {"text", "json", NULL};

const kx_setting kx_settings[] = {
    {"root", "DIR", K_PATH, 0, F(root), 0, 0, "expected a folder",
     "output root: every file is written below it; created, with missing parents, when it "
     "does not exist. s3://BUCKET/PREFIX: objects in an S3 bucket (see the s3-* settings)",
     NULL},
    {"s3-endpoint", "URL", K_STRING, 0, F(s3_endpoint), 0, 0, "expected http(s)://HOST[:PORT]",
     "S3 server for an s3:// root (path-style addressing); empty: AWS for s3-region", NULL},
    {"s3-region", "REGION", K_STRING, 0, F(s3_region), 0, 0, "expected a region name",
     "S3 region signed into requests; empty: us-east-1", NULL},
    {"s3-credentials-file", "FILE", K_STRING, KX_SETTING_LIVE, F(s3_credentials_file), 0, 0,
     "expected a file",
     "AWS credentials file ([profile] from AWS_PROFILE, else default), read again on SIGHUP; "
     "empty: AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY, else ~/.aws/credentials",
     NULL},
    {"s3-virtual-hosted", NULL, K_BOOL, 0, F(s3_virtual_hosted), 0, 0, "expected yes or no",
     "address the bucket as BUCKET.HOST also with s3-endpoint", NULL},
    {"s3-timeout", "SECONDS", K_SECONDS, 0, F(s3_timeout_s), 0, 0, SECONDS_EXPECT " (0: none)",
     "every S3 request of an export, retries included, ends within this from the export's "
     "start, and undoing a failed one (aborts, deletes) within a quarter of it more (at "
     "most 5 s): io_error naming S3. Keep it below the clients' timeout (60 s by default); "
     "0: none (each attempt still fails after 15 s without a byte)",
     NULL},
    {"unix", "PATH", K_STRING, 0, F(unix_path), 0, 0, "expected a path",
     "Unix socket to listen on; empty: none", NULL},
    {"unix-mode", "MODE", K_MODE, 0, F(unix_mode), 0, 0777,
     "expected octal permissions such as 0660", "permissions of the Unix socket file, octal", NULL},
    {"tcp", "HOST:PORT", K_TCP, 0, F(tcp), 0, 0,
     "expected HOST:PORT (write IPv6 addresses as [ADDRESS]:PORT) with PORT 0-65535",
     "also listen on TCP; HOST an IPv4 or [IPv6] literal or a name such as localhost "
     "(every address it resolves to); PORT 0 picks a free port. A non-loopback address "
     "needs tls-cert and token-file (or tls-client-ca), or insecure-tcp. Empty: no TCP",
     NULL},
    {"workers", "N", K_COUNT, 0, F(workers), 1, 1024, "expected a number from 1 to 1024",
     "export worker threads, 1 to 1024", NULL},
    {"max-header", "BYTES", K_SIZE32, KX_SETTING_LIVE, F(max_header), 2, UINT32_MAX - 1,
     "expected bytes, at least 2, below 4 GiB (suffix K, M or G allowed)",
     "largest JSON header accepted; suffixes K M G as for max-payload", NULL},
    {"max-payload", "BYTES", K_SIZE, KX_SETTING_LIVE, F(max_payload), 0, (uint64_t)SIZE_MAX >> 1,
     "expected bytes (suffix K, M or G allowed)",
     "largest payload accepted; suffixes K, M, G for KiB, MiB, GiB. A payload is held in "
     "memory until its request is done",
     NULL},
    {"max-outstanding", "N", K_COUNT, KX_SETTING_LIVE, F(max_outstanding), 1, 1 << 20,
     "expected a number from 1 to 1048576",
     "requests in flight per connection before reading from it pauses, 1 to 1048576", NULL},
    {"max-connections", "N", K_COUNT, KX_SETTING_LIVE, F(max_connections), 1, 1 << 20,
     "expected a number from 1 to 1048576",
     "open connections, 1 to 1048576; more are answered busy", NULL},
    {"max-elements", "N", K_SIZE, KX_SETTING_LIVE, F(max_elements), 1, UINT64_MAX,
     "expected a positive number (suffix K, M or G allowed)",
     "largest samples x frames x joints of one request; suffixes K M G", NULL},
    {"max-inflight", "BYTES", K_SIZE, KX_SETTING_LIVE, F(max_inflight), 1, UINT64_MAX,
     "expected bytes, above 0 (suffix K, M or G allowed)",
     "memory the exports in flight may hold: each reserves its payload plus its working set "
     "(normalised arrays, copies, exporter buffers), computed from its header; one that "
     "cannot fit is too_large; reading pauses while the budget is full; suffixes K M G",
     NULL},
    {"idle-timeout", "SECONDS", K_SECONDS, KX_SETTING_LIVE, F(idle_timeout_s), 0, 0,
     SECONDS_EXPECT " (0: never)",
     "close a connection that has nothing in flight and sent nothing for this long (with "
     "frame-timeout 0 also one stopped inside a frame), or whose replies wait unread: the "
     "client took none of the bytes for this long; 0: never",
     NULL},
    {"frame-timeout", "SECONDS", K_SECONDS, KX_SETTING_LIVE, F(frame_timeout_s), 0, 0,
     SECONDS_EXPECT " (0: never)",
     "close a connection whose started frame does not complete within this (a slow "
     "sender); 0: never (idle-timeout then closes a frame that stopped)",
     NULL},
    {"token-file", "FILE", K_TOKEN, KX_SETTING_LIVE, F(token_file), 0, 0, "expected a file",
     "require this token (the file's first line) on exports; the file is read again on "
     "SIGHUP. Empty: no token",
     NULL},
    {"tls-cert", "FILE", K_STRING, KX_SETTING_LIVE | KX_SETTING_KEEP_PRESENCE, F(tls_cert), 0, 0,
     "expected a file",
     "PEM certificate (then its chain) every TCP listener presents: TCP becomes TLS (1.2 at "
     "least, 1.3 preferred, the system's cipher policy); with tls-key. Read again on SIGHUP "
     "(new connections get it; a file that does not load keeps the running pair). Empty: "
     "plaintext TCP",
     NULL},
    {"tls-key", "FILE", K_STRING, KX_SETTING_LIVE | KX_SETTING_KEEP_PRESENCE, F(tls_key), 0, 0,
     "expected a file", "PEM private key of tls-cert, readable by the daemon's user only", NULL},
    {"tls-client-ca", "FILE", K_STRING, KX_SETTING_LIVE | KX_SETTING_KEEP_PRESENCE,
     F(tls_client_ca), 0, 0, "expected a file",
     "require a client certificate issued by a CA of this PEM file (mutual TLS); its subject "
     "is logged with each request. Counts as authentication for a non-loopback tcp (as "
     "token-file, which stays an independent check). Empty: none asked",
     NULL},
    {"insecure-tcp", NULL, K_BOOL, 0, F(insecure_tcp), 0, 0, "expected yes or no",
     "allow tcp on a non-loopback address in plaintext (without tls-cert) or without a token "
     "or client certificates",
     NULL},
    {"fsync", NULL, K_BOOL, 0, F(fsync), 0, 0, "expected yes or no",
     "fsync files and folders around each commit", NULL},
    {"reuse-replaced", NULL, K_BOOL, 0, F(reuse_replaced), 0, 0, "expected yes or no",
     "keep up to 16 files an overwrite replaced, for a second, as hidden temporaries beside "
     "their targets, and write later files of those folders over them (when nothing else has "
     "them open) instead of making new ones: less kernel work for overwrites",
     NULL},
    {"grace", "SECONDS", K_SECONDS, KX_SETTING_LIVE, F(grace_s), 0, 0, SECONDS_EXPECT,
     "on SIGINT or SIGTERM, how long busy connections may finish before they are closed", NULL},
    {"status-interval", "SECONDS", K_SECONDS, KX_SETTING_LIVE, F(status_interval_s), 0, 0,
     SECONDS_EXPECT " (0: only at start and reload)",
     "how often STATUS= with the counters is sent to systemd (only when NOTIFY_SOCKET is "
     "set); 0: only at start and reload",
     NULL},
    {"log-level", "LEVEL", K_CHOICE, KX_SETTING_LIVE, F(log_level), 0, 0,
     "expected error, warn, info or debug",
     "least severe messages logged: error, warn, info (one line per request) or debug "
     "(also connections opened and closed)",
     kx_log_level_names},
    {"log-format", "FORMAT", K_CHOICE, KX_SETTING_LIVE, F(log_format), 0, 0,
     "expected text or json",
     "text: one line per message; json: one JSON object per line (level, msg and the "
     "request's fields as keys), for log shippers",
     log_formats},
    {"metrics", "HOST:PORT", K_TCP, 0, F(metrics), 0, 0,
     "expected HOST:PORT (write IPv6 addresses as [ADDRESS]:PORT) with PORT 0-65535",
     "serve GET /metrics (Prometheus text format) on this address; a non-loopback address "
     "needs token-file (scrapers then send Authorization: Bearer TOKEN) or insecure-metrics. "
     "Empty: none",
     NULL},
    {"insecure-metrics", NULL, K_BOOL, 0, F(insecure_metrics), 0, 0, "expected yes or no",
     "allow metrics on a non-loopback address without a token", NULL},
    {"metrics-max-connections", "N", K_COUNT, 0, F(metrics_max_connections), 2, 4096,
     "expected a number from 2 to 4096",
     "connections the metrics address holds at once, 2 to 4096; when they are all taken the "
     "oldest one without a request in progress is closed, so a new scraper always gets in; "
     "more wait in the listen queue",
     NULL},
    {"metrics-header-timeout", "SECONDS", K_SECONDS, 0, F(metrics_header_timeout_s), 1, 0,
     "expected seconds above 0, at most 86400",
     "a metrics connection must send its request's headers and take the reply within this "
     "long of being accepted (or of its previous reply), else it is closed: slow or idle "
     "clients cannot hold it",
     NULL},
};


_Static_assert(sizeof kx_settings / sizeof kx_settings[0] == KX_N_SETTINGS,
               "KX_N_SETTINGS counts the settings table");

const kx_action kx_actions[KX_N_ACTIONS] = {
    [KX_A_CONFIG] = {"config", "FILE",
                     "read settings from FILE (see CONFIGURATION FILE); the flags override it. "
                     "Without --config no file is read"},
    [KX_A_CHECK_CONFIG] = {"check-config", NULL,
                           "check the configuration (file and flags), the output root, the "
                           "token file and the listen addresses without binding or creating "
                           "anything; print the settings as a config file and exit 0, or the "
                           "problem and exit 1"},
    [KX_A_HELP] = {"help", NULL, "this text"},
    [KX_A_MAN] = {"man", NULL, "this text as a man page (roff)"},
    [KX_A_VERSION] = {"version", NULL, "print the version"},
};


void *kx_settings_field(kx_config *cfg, const kx_setting *o) { return (char *)cfg + o->off; }
const void *kx_settings_cfield(const kx_config *cfg, const kx_setting *o) {
  return (const char *)cfg + o->off;
}

void kx_config_defaults(kx_config *cfg) {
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
  cfg->s3_timeout_s = KX_DEFAULT_S3_TIMEOUT_S;
  cfg->max_elements = KX_DEFAULT_MAX_ELEMENTS;
  cfg->max_inflight = KX_DEFAULT_MAX_INFLIGHT;
  cfg->status_interval_s = KX_DEFAULT_STATUS_INTERVAL_S;
  cfg->log_level = KX_DEFAULT_LOG_LEVEL;
  cfg->metrics_max_connections = KX_DEFAULT_METRICS_MAX_CONNECTIONS;
  cfg->metrics_header_timeout_s = KX_DEFAULT_METRICS_HEADER_TIMEOUT_S;
}

/* ---- values -------------------------------------------------------------- */

/* Byte counts: decimal digits with an optional K/M/G (binary) suffix. */

/* Counts (workers, requests, connections): decimal digits only. A size suffix is refused
 * here, so "--workers 1K" is an error rather than 1024 threads. */
static int parse_count(const char *s, uint64_t lo, uint64_t hi, int *out) {
  char *end;
  errno = 0;
  if (!isdigit((unsigned char)*s))
    return -1;
  unsigned long long v = strtoull(s, &end, 10);
  if (errno != 0 || *end != '\0' || v < lo || v > hi)
    return -1;
  *out = (int)v;
  return 0;
}

static int parse_bool(const char *s, int *out) {
  static const char *const yes[] = {"yes", "true", "on", "1"};
  static const char *const no[] = {"no", "false", "off", "0"};
  for (size_t i = 0; i < sizeof yes / sizeof yes[0]; i++) {
    if (strcasecmp(s, yes[i]) == 0)
      return *out = 1, 0;
    if (strcasecmp(s, no[i]) == 0)
      return *out = 0, 0;
  }
  return -1;
}

/* Parses v (which outlives cfg) into o's field. Returns 0, or -1 when v is refused. */
int kx_settings_parse(const kx_setting *o, const char *v, kx_config *cfg) {
  void *f = kx_settings_field(cfg, o);
  uint64_t u;
  switch (o->kind) {
  case K_PATH:
    if (*v == '\0')
      return -1;
    *(const char **)f = v;
    return 0;
  case K_STRING:
  case K_TOKEN:
    *(const char **)f = *v != '\0' ? v : NULL;
    return 0;
  case K_TCP: {
    char host[256], port[16];
    const char *why;
    if (*v != '\0' && kx_net_split_host_port(v, KX_NET_PORT_NUMBER, host, sizeof host, port,
                                             sizeof port, &why) < 0)
      return -1;
    *(const char **)f = *v != '\0' ? v : NULL;
    return 0;
  }
  case K_MODE: {
    char *end;
    if (!isdigit((unsigned char)*v))
      return -1;
    long m = strtol(v, &end, 8);
    if (*end != '\0' || m < (long)o->lo || m > (long)o->hi)
      return -1;
    *(int *)f = (int)m;
    return 0;
  }
  case K_COUNT:
    return parse_count(v, o->lo, o->hi, (int *)f);
  case K_SIZE:
    return kx_parse_size(v, o->lo, o->hi, (uint64_t *)f);
  case K_SIZE32:
    if (kx_parse_size(v, o->lo, o->hi, &u) < 0)
      return -1;
    *(uint32_t *)f = (uint32_t)u;
    return 0;
  case K_SECONDS: {
    char *end;
    if (!isdigit((unsigned char)*v) && *v != '.') /* no blanks, signs, inf or nan */
      return -1;
    double d = strtod(v, &end);
    if (*end != '\0' || !(d >= 0 && d <= 86400) || (o->lo > 0 && d == 0))
      return -1;
    *(double *)f = d;
    return 0;
  }
  case K_BOOL:
    return parse_bool(v, (int *)f);
  case K_CHOICE:
    for (int i = 0; o->choices[i] != NULL; i++)
      if (strcmp(v, o->choices[i]) == 0)
        return *(int *)f = i, 0;
    return -1;
  }
  return -1;
}

/* A size as --help shows it: the largest binary suffix that divides it. */
static void fmt_size(char *buf, size_t cap, uint64_t v) {
  static const char suffix[] = "KMG";
  int i = -1;
  while (i < 2 && v != 0 && v % 1024 == 0) {
    v /= 1024;
    i++;
  }
  if (i < 0)
    snprintf(buf, cap, "%" PRIu64, v);
  else
    snprintf(buf, cap, "%" PRIu64 "%c", v, suffix[i]);
}

/* The value of o in cfg as it is written in a config file. */
void kx_settings_format(char *buf, size_t cap, const kx_setting *o, const kx_config *cfg) {
  const void *f = kx_settings_cfield(cfg, o);
  switch (o->kind) {
  case K_PATH:
  case K_STRING:
  case K_TCP:
  case K_TOKEN: {
    const char *s = *(const char *const *)f;
    snprintf(buf, cap, "%s", s != NULL ? s : "");
    return;
  }
  case K_MODE:
    snprintf(buf, cap, "%04o", *(const int *)f);
    return;
  case K_COUNT:
    snprintf(buf, cap, "%d", *(const int *)f);
    return;
  case K_SIZE:
    fmt_size(buf, cap, *(const uint64_t *)f);
    return;
  case K_SIZE32:
    fmt_size(buf, cap, *(const uint32_t *)f);
    return;
  case K_SECONDS:
    snprintf(buf, cap, "%g", *(const double *)f);
    return;
  case K_BOOL:
    snprintf(buf, cap, "%s", *(const int *)f ? "yes" : "no");
    return;
  case K_CHOICE:
    snprintf(buf, cap, "%s", o->choices[*(const int *)f]);
    return;
  }
}

int kx_settings_same(const kx_setting *o, const kx_config *a, const kx_config *b) {
  const void *fa = kx_settings_cfield(a, o), *fb = kx_settings_cfield(b, o);
  switch (o->kind) {
  case K_PATH:
  case K_STRING:
  case K_TCP:
  case K_TOKEN: {
    const char *x = *(const char *const *)fa, *y = *(const char *const *)fb;
    return x == y || (x != NULL && y != NULL && strcmp(x, y) == 0);
  }
  case K_MODE:
  case K_COUNT:
  case K_BOOL:
  case K_CHOICE:
    return *(const int *)fa == *(const int *)fb;
  case K_SIZE:
    return *(const uint64_t *)fa == *(const uint64_t *)fb;
  case K_SIZE32:
    return *(const uint32_t *)fa == *(const uint32_t *)fb;
  case K_SECONDS:
    return *(const double *)fa == *(const double *)fb;
  }
  return 0;
}

int kx_settings_is_string(const kx_setting *o) {
  return o->kind == K_PATH || o->kind == K_STRING || o->kind == K_TCP || o->kind == K_TOKEN;
}

/* ---- strings ------------------------------------------------------------- */

const char *kx_strs_dup(kx_strs **list, const char *s) {
  size_t n = strlen(s) + 1;
  kx_strs *node = malloc(sizeof *node + n);
  if (node == NULL)
    return NULL;
  memcpy(node->s, s, n);
  node->next = *list;
  *list = node;
  return node->s;
}

void kx_strs_free(kx_strs *s) {
  while (s != NULL) {
    kx_strs *next = s->next;
    free(s);
    s = next;
  }
}
