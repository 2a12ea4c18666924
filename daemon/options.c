/* The settings table and everything read from it: flags, the config file, --help and the
 * man page, --check-config and the SIGHUP reload. See options.h. */
#include "options.h"

#include <ctype.h>
#include <errno.h>
#include <fcntl.h>
#include <getopt.h>
#include <inttypes.h>
#include <limits.h>
#include <netdb.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include "log.h"
#include "net.h"
#include "pool.h"
#include "server.h" /* KX_MAX_TCP_LISTENERS, kx_server_resolve_tcp */
#include "file.h"
#include "token.h"

/* ---- the table ----------------------------------------------------------- */

typedef enum {
  K_PATH,      /* a non-empty string */
  K_STRING,    /* a string; empty means none (NULL) */
  K_TCP,       /* HOST:PORT or [V6]:PORT; empty means none */
  K_TOKEN,     /* a token file's path; empty means none; the file is read after loading */
  K_MODE,      /* octal permissions */
  K_COUNT,     /* int: decimal digits only */
  K_SIZE,      /* uint64_t: decimal digits, optional K/M/G (binary) suffix */
  K_SIZE32,    /* uint32_t, same syntax */
  K_SECONDS,   /* double, 0 to 86400 */
  K_BOOL       /* int 0/1: yes no true false on off 1 0 */
} kind;

#define LIVE 1u /* SIGHUP applies a new value while running */

typedef struct option_def {
  const char *name; /* the flag without "--" and the config-file key */
  const char *arg;  /* what the value is called in --help; NULL for yes/no settings */
  kind kind;
  unsigned flags;
  size_t off;       /* of the field in kx_config */
  uint64_t lo, hi;  /* K_COUNT, K_SIZE, K_SIZE32 */
  const char *expect; /* why a value was refused: "expected ..." */
  const char *help;
} option_def;

#define F(field) offsetof(kx_config, field)
#define SECONDS_EXPECT "expected seconds from 0 to 86400"

static const option_def OPTS[] = {
    {"root", "DIR", K_PATH, 0, F(root), 0, 0, "expected a folder",
     "output root: every file is written below it; created, with missing parents, when it "
     "does not exist"},
    {"unix", "PATH", K_STRING, 0, F(unix_path), 0, 0, "expected a path",
     "Unix socket to listen on; empty: none"},
    {"unix-mode", "MODE", K_MODE, 0, F(unix_mode), 0, 0777,
     "expected octal permissions such as 0660", "permissions of the Unix socket file, octal"},
    {"tcp", "HOST:PORT", K_TCP, 0, F(tcp), 0, 0,
     "expected HOST:PORT (write IPv6 addresses as [ADDRESS]:PORT) with PORT 0-65535",
     "also listen on TCP; HOST an IPv4 or [IPv6] literal or a name such as localhost "
     "(every address it resolves to); PORT 0 picks a free port. A non-loopback address "
     "needs token-file or insecure-tcp. Empty: no TCP"},
    {"workers", "N", K_COUNT, 0, F(workers), 1, 1024, "expected a number from 1 to 1024",
     "export worker threads, 1 to 1024"},
    {"max-header", "BYTES", K_SIZE32, LIVE, F(max_header), 2, UINT32_MAX - 1,
     "expected bytes, at least 2, below 4 GiB (suffix K, M or G allowed)",
     "largest JSON header accepted; suffixes K M G as for max-payload"},
    {"max-payload", "BYTES", K_SIZE, LIVE, F(max_payload), 0, (uint64_t)SIZE_MAX >> 1,
     "expected bytes (suffix K, M or G allowed)",
     "largest payload accepted; suffixes K, M, G for KiB, MiB, GiB. A payload is held in "
     "memory until its request is done"},
    {"max-outstanding", "N", K_COUNT, LIVE, F(max_outstanding), 1, 1 << 20,
     "expected a number from 1 to 1048576",
     "requests in flight per connection before reading from it pauses, 1 to 1048576"},
    {"max-connections", "N", K_COUNT, LIVE, F(max_connections), 1, 1 << 20,
     "expected a number from 1 to 1048576",
     "open connections, 1 to 1048576; more are answered busy"},
    {"max-elements", "N", K_SIZE, LIVE, F(max_elements), 1, UINT64_MAX,
     "expected a positive number (suffix K, M or G allowed)",
     "largest samples x frames x joints of one request; suffixes K M G"},
    {"max-inflight", "BYTES", K_SIZE, LIVE, F(max_inflight), 1, UINT64_MAX,
     "expected bytes, above 0 (suffix K, M or G allowed)",
     "payload bytes the whole daemon holds in memory; reading pauses beyond it; suffixes "
     "K M G"},
    {"idle-timeout", "SECONDS", K_SECONDS, LIVE, F(idle_timeout_s), 0, 0,
     SECONDS_EXPECT " (0: never)",
     "close a connection that has nothing in flight and sent nothing for this long (with "
     "frame-timeout 0 also one stopped inside a frame), or whose replies wait unread: the "
     "client took none of the bytes for this long; 0: never"},
    {"frame-timeout", "SECONDS", K_SECONDS, LIVE, F(frame_timeout_s), 0, 0,
     SECONDS_EXPECT " (0: never)",
     "close a connection whose started frame does not complete within this (a slow "
     "sender); 0: never (idle-timeout then closes a frame that stopped)"},
    {"token-file", "FILE", K_TOKEN, LIVE, F(token_file), 0, 0, "expected a file",
     "require this token (the file's first line) on exports; the file is read again on "
     "SIGHUP. Empty: no token"},
    {"insecure-tcp", NULL, K_BOOL, 0, F(insecure_tcp), 0, 0, "expected yes or no",
     "allow tcp on a non-loopback address without a token"},
    {"fsync", NULL, K_BOOL, 0, F(fsync), 0, 0, "expected yes or no",
     "fsync files and folders around each commit"},
    {"grace", "SECONDS", K_SECONDS, LIVE, F(grace_s), 0, 0, SECONDS_EXPECT,
     "on SIGINT or SIGTERM, how long busy connections may finish before they are closed"},
    {"status-interval", "SECONDS", K_SECONDS, LIVE, F(status_interval_s), 0, 0,
     SECONDS_EXPECT " (0: only at start and reload)",
     "how often STATUS= with the counters is sent to systemd (only when NOTIFY_SOCKET is "
     "set); 0: only at start and reload"},
};

#define N_OPTS ((int)(sizeof OPTS / sizeof OPTS[0]))

/* Command-line-only actions. */
typedef struct action_def {
  const char *name, *arg, *help;
} action_def;

enum { A_CONFIG, A_CHECK_CONFIG, A_HELP, A_MAN, A_VERSION, N_ACTIONS };

static const action_def ACTIONS[N_ACTIONS] = {
    [A_CONFIG] = {"config", "FILE",
                  "read settings from FILE (see CONFIGURATION FILE); the flags override it. "
                  "Without --config no file is read"},
    [A_CHECK_CONFIG] = {"check-config", NULL,
                        "check the configuration (file and flags), the output root, the "
                        "token file and the listen addresses without binding or creating "
                        "anything; print the settings as a config file and exit 0, or the "
                        "problem and exit 1"},
    [A_HELP] = {"help", NULL, "this text"},
    [A_MAN] = {"man", NULL, "this text as a man page (roff)"},
    [A_VERSION] = {"version", NULL, "print the version"},
};

#define VAL_ACTION 1000 /* getopt values: a setting is 256 + its index */

static void *field(kx_config *cfg, const option_def *o) { return (char *)cfg + o->off; }
static const void *cfield(const kx_config *cfg, const option_def *o) {
  return (const char *)cfg + o->off;
}

static void set_defaults(kx_config *cfg) {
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
  cfg->status_interval_s = KX_DEFAULT_STATUS_INTERVAL_S;
}

/* ---- values -------------------------------------------------------------- */

/* Byte counts: decimal digits with an optional K/M/G (binary) suffix. */
static int parse_size(const char *s, uint64_t lo, uint64_t hi, uint64_t *out) {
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
  if (v < lo || v > hi)
    return -1;
  *out = v;
  return 0;
}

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
static int parse_value(const option_def *o, const char *v, kx_config *cfg) {
  void *f = field(cfg, o);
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
    return parse_size(v, o->lo, o->hi, (uint64_t *)f);
  case K_SIZE32:
    if (parse_size(v, o->lo, o->hi, &u) < 0)
      return -1;
    *(uint32_t *)f = (uint32_t)u;
    return 0;
  case K_SECONDS: {
    char *end;
    if (!isdigit((unsigned char)*v) && *v != '.') /* no blanks, signs, inf or nan */
      return -1;
    double d = strtod(v, &end);
    if (*end != '\0' || !(d >= 0 && d <= 86400))
      return -1;
    *(double *)f = d;
    return 0;
  }
  case K_BOOL:
    return parse_bool(v, (int *)f);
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
static void fmt_value(char *buf, size_t cap, const option_def *o, const kx_config *cfg) {
  const void *f = cfield(cfg, o);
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
  }
}

static int same_value(const option_def *o, const kx_config *a, const kx_config *b) {
  const void *fa = cfield(a, o), *fb = cfield(b, o);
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

static int is_string(const option_def *o) {
  return o->kind == K_PATH || o->kind == K_STRING || o->kind == K_TCP || o->kind == K_TOKEN;
}

/* ---- strings ------------------------------------------------------------- */

struct kx_strs {
  struct kx_strs *next;
  char s[];
};

static const char *strs_dup(kx_strs **list, const char *s) {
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

/* ---- the command line ---------------------------------------------------- */

int kx_cmdline_parse(kx_cmdline *cl, int argc, char **argv) {
  memset(cl, 0, sizeof *cl);
  struct option opts[N_OPTS + N_ACTIONS + 1];
  for (int i = 0; i < N_OPTS; i++)
    opts[i] = (struct option){OPTS[i].name,
                              OPTS[i].kind == K_BOOL ? optional_argument : required_argument,
                              NULL, 256 + i};
  for (int i = 0; i < N_ACTIONS; i++)
    opts[N_OPTS + i] = (struct option){ACTIONS[i].name,
                                       ACTIONS[i].arg ? required_argument : no_argument, NULL,
                                       VAL_ACTION + i};
  opts[N_OPTS + N_ACTIONS] = (struct option){NULL, 0, NULL, 0};
  cl->set = calloc((size_t)argc + 1, sizeof *cl->set);
  if (cl->set == NULL) {
    kx_log_err("out of memory");
    return -1;
  }
  kx_config scratch; /* each value is checked as it comes, so errors follow argv's order */
  set_defaults(&scratch);
  opterr = 0;
  int c;
  while ((c = getopt_long(argc, argv, "", opts, NULL)) != -1) {
    if (c >= 256 && c < 256 + N_OPTS) {
      const option_def *o = &OPTS[c - 256];
      const char *v = optarg != NULL ? optarg : "yes"; /* a bare yes/no flag means yes */
      if (parse_value(o, v, &scratch) < 0) {
        if (o->kind == K_BOOL)
          kx_log_err("--%s=%s: %s", o->name, v, o->expect);
        else
          kx_log_err("--%s %s: %s", o->name, v, o->expect);
        kx_cmdline_free(cl);
        return -1;
      }
      cl->set[cl->n++] = (struct kx_cmd_setting){c - 256, v};
      continue;
    }
    switch (c) {
    case VAL_ACTION + A_CONFIG:
      if (*optarg == '\0') {
        kx_log_err("--config: empty path");
        kx_cmdline_free(cl);
        return -1;
      }
      cl->config_path = optarg;
      continue;
    case VAL_ACTION + A_CHECK_CONFIG:
      cl->check_config = 1;
      continue;
    case VAL_ACTION + A_HELP:
    case VAL_ACTION + A_MAN:
      kx_options_help(stdout, c == VAL_ACTION + A_MAN);
      kx_cmdline_free(cl);
      return 1;
    case VAL_ACTION + A_VERSION:
      printf("kimodo-exportd %s (protocol KXP1)\n", KXP_VERSION);
      kx_cmdline_free(cl);
      return 1;
    default:
      if (optopt != 0 && optopt < 256)
        kx_log_err("unknown option -%c (try --help)", optopt);
      else if (optopt >= 256)
        kx_log_err("option %s needs a value (try --help)", argv[optind - 1]);
      else
        kx_log_err("unknown option %s (try --help)", argv[optind - 1]);
      kx_cmdline_free(cl);
      return -1;
    }
  }
  if (optind < argc) {
    kx_log_err("unexpected argument %s (try --help)", argv[optind]);
    kx_cmdline_free(cl);
    return -1;
  }
  return 0;
}

void kx_cmdline_free(kx_cmdline *cl) {
  free(cl->set);
  cl->set = NULL;
  cl->n = 0;
}

/* ---- the config file ----------------------------------------------------- */

static char *trim(char *s) {
  while (*s == ' ' || *s == '\t')
    s++;
  size_t n = strlen(s);
  while (n > 0 && (s[n - 1] == ' ' || s[n - 1] == '\t' || s[n - 1] == '\r' || s[n - 1] == '\n'))
    s[--n] = '\0';
  return s;
}

static int find_option(const char *name) {
  for (int i = 0; i < N_OPTS; i++)
    if (strcmp(OPTS[i].name, name) == 0)
      return i;
  return -1;
}

/* One line: 0 (applied or a comment) or -1 with err naming FILE:LINE. line_of[i] is the line
 * that set OPTS[i] (0: none yet). */
static int file_line(const char *path, int lineno, char *line, kx_config *cfg, kx_strs **strs,
                     int *line_of, kx_error *err) {
  char *s = trim(line);
  if (*s == '\0' || *s == '#')
    return 0;
  char *eq = strchr(s, '=');
  if (eq == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s:%d: expected key = value, got '%.100s'", path,
                   lineno, s);
  *eq = '\0';
  char *key = trim(s), *value = trim(eq + 1);
  if (*key == '\0')
    return kx_fail(err, KX_E_BAD_REQUEST, "%s:%d: no key before '='", path, lineno);
  int i = find_option(key);
  if (i < 0) {
    if (strncmp(key, "--", 2) == 0 && find_option(key + 2) >= 0)
      return kx_fail(err, KX_E_BAD_REQUEST, "%s:%d: %.100s: write the key without the "
                     "leading --", path, lineno, key);
    for (int a = 0; a < N_ACTIONS; a++)
      if (strcmp(ACTIONS[a].name, key) == 0)
        return kx_fail(err, KX_E_BAD_REQUEST, "%s:%d: %s: only a command-line flag, not a "
                       "config-file key", path, lineno, key);
    return kx_fail(err, KX_E_BAD_REQUEST, "%s:%d: unknown key '%.100s' (see kimodo-exportd "
                   "--help)", path, lineno, key);
  }
  const option_def *o = &OPTS[i];
  if (line_of[i] != 0)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s:%d: %s: already set on line %d", path, lineno,
                   o->name, line_of[i]);
  const char *v = strs_dup(strs, value);
  if (v == NULL)
    return kx_fail(err, KX_E_INTERNAL, "%s:%d: out of memory", path, lineno);
  if (parse_value(o, v, cfg) < 0)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s:%d: %s = %.100s: %s", path, lineno, o->name,
                   value, o->expect);
  line_of[i] = lineno;
  return 0;
}

/* A config file is read whole, up to this: far more than every setting needs, and a bound
 * on what a wrong path (a log, a disk image) makes the daemon read and hold. */
#define KX_CONFIG_MAX ((size_t)1 << 20)

/* The file's bytes (NUL-terminated, *len without the NUL) into a malloc'd *out; a regular
 * file only (kx_file_open_regular: a FIFO must not block SIGHUP on the loop thread). */
static int read_config(const char *path, char **out, size_t *len, kx_error *err) {
  int fd = kx_file_open_regular(path, "--config", err);
  if (fd < 0)
    return -1;
  char *buf = malloc(KX_CONFIG_MAX + 1);
  if (buf == NULL) {
    close(fd);
    return kx_fail(err, KX_E_INTERNAL, "--config %s: out of memory", path);
  }
  /* one byte past the cap tells "too long" from "exactly" */
  ssize_t got = kx_file_read_upto(fd, buf, KX_CONFIG_MAX + 1, 0);
  if (got < 0) {
    int e = errno;
    close(fd);
    free(buf);
    return kx_fail(err, KX_E_IO_ERROR, "--config %s: %s", path, strerror(e));
  }
  size_t n = (size_t)got;
  close(fd);
  if (n > KX_CONFIG_MAX) {
    free(buf);
    return kx_fail(err, KX_E_BAD_REQUEST, "--config %s: too long (over %zu KiB)", path,
                   KX_CONFIG_MAX >> 10);
  }
  buf[n] = '\0';
  *out = buf;
  *len = n;
  return 0;
}

static int load_file(const char *path, kx_config *cfg, kx_strs **strs, int *line_of,
                     kx_error *err) {
  char *text = NULL;
  size_t len = 0;
  if (read_config(path, &text, &len, err) < 0)
    return -1;
  int lineno = 0, rc = 0;
  for (size_t pos = 0; rc == 0 && pos < len;) {
    char *line = text + pos;
    char *nl = memchr(line, '\n', len - pos);
    size_t n = nl != NULL ? (size_t)(nl - line) : len - pos;
    line[n] = '\0'; /* the '\n', or the buffer's final NUL */
    pos += n + 1;
    lineno++;
    if (memchr(line, '\0', n) != NULL)
      rc = kx_fail(err, KX_E_BAD_REQUEST, "%s:%d: a NUL byte", path, lineno);
    else
      rc = file_line(path, lineno, line, cfg, strs, line_of, err);
  }
  free(text);
  return rc;
}

int kx_config_load(const kx_cmdline *cl, kx_config *cfg, kx_strs **strs, kx_error *err) {
  int line_of[N_OPTS] = {0}; /* > 0: the file's line; -1: a flag */
  set_defaults(cfg);
  cfg->config_path = cl->config_path;
  *strs = NULL;
  if (cl->config_path != NULL && load_file(cl->config_path, cfg, strs, line_of, err) < 0)
    return -1;
  for (int i = 0; i < cl->n; i++) {
    const option_def *o = &OPTS[cl->set[i].opt];
    if (parse_value(o, cl->set[i].value, cfg) < 0) /* checked by kx_cmdline_parse */
      return kx_fail(err, KX_E_BAD_REQUEST, "--%s %s: %s", o->name, cl->set[i].value,
                     o->expect);
    line_of[cl->set[i].opt] = -1;
  }
  if (cfg->token_file != NULL) {
    int line = line_of[find_option("token-file")];
    kx_error terr;
    if (kx_token_read_file(cfg->token_file, cfg->token, &terr) < 0) {
      if (line > 0)
        return kx_fail(err, terr.code, "%s:%d: token-file: %s", cl->config_path, line,
                       terr.message);
      return kx_fail(err, terr.code, "--token-file: %s", terr.message);
    }
    cfg->has_token = 1;
  }
  return 0;
}

/* ---- --check-config ------------------------------------------------------ */

/* The folder exists and this process may create entries in it. */
static int writable_dir(const char *path, const char *what, kx_error *err) {
  struct stat st;
  if (stat(path, &st) < 0)
    return kx_fail(err, KX_E_IO_ERROR, "%s: %s", what, strerror(errno));
  if (!S_ISDIR(st.st_mode))
    return kx_fail(err, KX_E_IO_ERROR, "%s: %s is not a folder", what, path);
  if (access(path, W_OK | X_OK) < 0)
    return kx_fail(err, KX_E_IO_ERROR, "%s: %s is not writable: %s", what, path,
                   strerror(errno));
  return 0;
}

static int check_root(const char *root, kx_error *err) {
  char what[PATH_MAX + 16];
  snprintf(what, sizeof what, "root %s", root);
  struct stat st;
  if (stat(root, &st) == 0 || errno != ENOENT)
    return writable_dir(root, what, err);
  /* missing: the daemon creates it, so its nearest existing ancestor must be writable */
  char buf[PATH_MAX];
  if (strlen(root) >= sizeof buf)
    return kx_fail(err, KX_E_IO_ERROR, "%s: path too long", what);
  strcpy(buf, root);
  for (;;) {
    char *slash = strrchr(buf, '/');
    while (slash != NULL && slash > buf && slash[1] == '\0') { /* "a/b/" */
      *slash = '\0';
      slash = strrchr(buf, '/');
    }
    if (slash == NULL) {
      strcpy(buf, ".");
    } else if (slash == buf) {
      strcpy(buf, "/");
    } else {
      *slash = '\0';
    }
    if (stat(buf, &st) == 0 || errno != ENOENT || strcmp(buf, ".") == 0 ||
        strcmp(buf, "/") == 0)
      return writable_dir(buf, what, err);
  }
}

static int check_unix(const char *path, kx_error *err) {
  struct sockaddr_un sa;
  if (strlen(path) >= sizeof sa.sun_path)
    return kx_fail(err, KX_E_BAD_PATH, "unix %s: path too long (at most %zu bytes)", path,
                   sizeof sa.sun_path - 1);
  char dir[sizeof sa.sun_path];
  strcpy(dir, path);
  char *slash = strrchr(dir, '/');
  if (slash == NULL)
    strcpy(dir, ".");
  else if (slash == dir)
    strcpy(dir, "/");
  else
    *slash = '\0';
  char what[sizeof sa.sun_path + 8];
  snprintf(what, sizeof what, "unix %s", path);
  struct stat st;
  /* as the daemon's bind: a socket file (a stale one is replaced) or nothing; anything else
   * is not the daemon's to delete */
  if (lstat(path, &st) == 0 && !S_ISSOCK(st.st_mode))
    return kx_fail(err, KX_E_IO_ERROR, "unix %s: exists and is not a socket", path);
  if (stat(dir, &st) < 0 && errno == ENOENT) {
    /* under systemd, RuntimeDirectory= creates it when the service starts */
    kx_log_warn("unix %s: the folder %s does not exist yet; the daemon can only bind there "
                "once it does (systemd's RuntimeDirectory= creates it)", path, dir);
    return 0;
  }
  return writable_dir(dir, what, err);
}

static int check_tcp(const kx_config *cfg, const char *spec, kx_error *err) {
  struct addrinfo *res;
  if (kx_server_resolve_tcp(cfg, spec, &res, err) < 0) /* the daemon's own rules */
    return -1;
  freeaddrinfo(res);
  return 0;
}

int kx_config_check(const kx_config *cfg, kx_error *err) {
  if (check_root(cfg->root, err) < 0)
    return -1;
  if (cfg->n_listen_fds > 0)
    return 0; /* systemd's sockets replace unix and tcp */
  if (cfg->unix_path == NULL && cfg->tcp == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "nothing to listen on: set unix or tcp (or start under socket activation)");
  if (cfg->unix_path != NULL && check_unix(cfg->unix_path, err) < 0)
    return -1;
  if (cfg->tcp != NULL && check_tcp(cfg, cfg->tcp, err) < 0)
    return -1;
  return 0;
}

void kx_config_print(FILE *out, const kx_config *cfg) {
  char v[PATH_MAX + 32];
  for (int i = 0; i < N_OPTS; i++) {
    fmt_value(v, sizeof v, &OPTS[i], cfg);
    fprintf(out, "%s =%s%s\n", OPTS[i].name, v[0] != '\0' ? " " : "", v);
  }
}

/* ---- SIGHUP -------------------------------------------------------------- */

int kx_config_apply(kx_config *cur, kx_strs **cur_strs, const kx_config *next,
                    kx_strs **next_strs) {
  int changed = 0;
  char was[PATH_MAX + 32], now[PATH_MAX + 32];
  for (int i = 0; i < N_OPTS; i++) {
    const option_def *o = &OPTS[i];
    int token = o->kind == K_TOKEN;
    /* the same file may hold a new token */
    int same = same_value(o, cur, next) &&
               (!token || !next->has_token || strcmp(cur->token, next->token) == 0);
    if (same)
      continue;
    fmt_value(was, sizeof was, o, cur);
    fmt_value(now, sizeof now, o, next);
    if (!(o->flags & LIVE) || (token && cur->has_token && !next->has_token)) {
      kx_log_warn("reload: %s changed from '%s' to '%s': needs a restart; keeping '%s'",
                  o->name, was, now, was);
      continue;
    }
    memcpy(field(cur, o), cfield(next, o), o->kind == K_SIZE32   ? sizeof(uint32_t)
                                           : o->kind == K_SIZE    ? sizeof(uint64_t)
                                           : o->kind == K_SECONDS ? sizeof(double)
                                           : is_string(o)         ? sizeof(const char *)
                                                                  : sizeof(int));
    if (token) {
      memcpy(cur->token, next->token, sizeof cur->token);
      cur->has_token = next->has_token;
      kx_log_info("reload: token-file: token read from %s", now);
    } else {
      kx_log_info("reload: %s: %s -> %s", o->name, was, now);
    }
    changed++;
  }
  /* the strings cur kept still point into *cur_strs: copy them over to *next_strs so that
   * one list backs cur from now on */
  for (int i = 0; i < N_OPTS; i++) {
    const option_def *o = &OPTS[i];
    const char **f = field(cur, o);
    if (!is_string(o) || *f == NULL || *f == *(const char *const *)cfield(next, o))
      continue;
    const char *copy = strs_dup(next_strs, *f);
    if (copy == NULL) { /* out of memory: keep both lists */
      kx_strs **tail = next_strs;
      while (*tail != NULL)
        tail = &(*tail)->next;
      *tail = *cur_strs;
      *cur_strs = NULL;
      break;
    }
    *f = copy;
  }
  kx_strs_free(*cur_strs);
  *cur_strs = *next_strs;
  *next_strs = NULL;
  return changed;
}

/* ---- --help and the man page --------------------------------------------- */

/* Writes the same document as text (man-style layout, 79 columns) or as roff. */
typedef struct doc {
  FILE *out;
  int man;
} doc;

#define TEXT_WIDTH 79

static void roff_escaped(FILE *out, const char *s) {
  if (*s == '.' || *s == '\'')
    fputs("\\&", out);
  for (; *s != '\0'; s++) {
    if (*s == '\\')
      fputs("\\e", out);
    else if (*s == '-')
      fputs("\\-", out);
    else
      fputc(*s, out);
  }
}

static void wrap(FILE *out, const char *s, int indent) {
  int col = 0;
  while (*s != '\0') {
    while (*s == ' ')
      s++;
    size_t w = strcspn(s, " ");
    if (w == 0)
      break;
    if (col > indent && col + 1 + (int)w > TEXT_WIDTH) {
      fputc('\n', out);
      col = 0;
    }
    if (col == 0) {
      fprintf(out, "%*s", indent, "");
      col = indent;
    } else {
      fputc(' ', out);
      col++;
    }
    fwrite(s, 1, w, out);
    col += (int)w;
    s += w;
  }
  if (col > 0)
    fputc('\n', out);
}

static void doc_section(doc *d, const char *title) {
  if (d->man)
    fprintf(d->out, ".SH %s\n", title);
  else
    fprintf(d->out, "\n%s\n", title);
}

static void doc_para(doc *d, const char *text, int first) {
  if (d->man) {
    fputs(".PP\n", d->out);
    roff_escaped(d->out, text);
    fputc('\n', d->out);
  } else {
    if (!first)
      fputc('\n', d->out);
    wrap(d->out, text, 7);
  }
}

/* Lines kept as they are (SYNOPSIS). */
static void doc_line(doc *d, const char *text) {
  if (d->man) {
    roff_escaped(d->out, text);
    fputs("\n.br\n", d->out);
  } else {
    fprintf(d->out, "       %s\n", text);
  }
}

/* A term and its description; in roff the flag part is bold and its argument italic. */
static void doc_item(doc *d, const char *flag, const char *arg, const char *text) {
  if (d->man) {
    fputs(".TP\n\\fB", d->out);
    roff_escaped(d->out, flag);
    fputs("\\fR", d->out);
    if (arg != NULL) {
      fputs(arg[0] == '[' ? "" : " \\fI", d->out);
      roff_escaped(d->out, arg);
      fputs(arg[0] == '[' ? "" : "\\fR", d->out);
    }
    fputc('\n', d->out);
    roff_escaped(d->out, text);
    fputc('\n', d->out);
  } else {
    fprintf(d->out, "       %s%s%s\n", flag, arg != NULL && arg[0] != '[' ? " " : "",
            arg != NULL ? arg : "");
    wrap(d->out, text, 14);
  }
}

static void default_text(char *buf, size_t cap, const option_def *o, const kx_config *dflt,
                         int man) {
  char v[256];
  fmt_value(v, sizeof v, o, dflt);
  if (o->off == F(workers)) {
    if (man)
      snprintf(buf, cap, "the CPUs this process may use");
    else
      snprintf(buf, cap, "the CPUs this process may use, %s here", v);
  } else if (is_string(o) && v[0] == '\0') {
    snprintf(buf, cap, "none");
  } else {
    snprintf(buf, cap, "%s", v);
  }
}

/* The names of the settings that SIGHUP applies (live = 1) or does not, as "a, b and c". */
static void name_list(char *buf, size_t cap, int live) {
  size_t len = 0;
  int n = 0, total = 0;
  for (int i = 0; i < N_OPTS; i++)
    total += !!(OPTS[i].flags & LIVE) == live;
  buf[0] = '\0';
  for (int i = 0; i < N_OPTS && len < cap; i++) {
    if (!!(OPTS[i].flags & LIVE) != live)
      continue;
    n++;
    len += (size_t)snprintf(buf + len, cap - len, "%s%s", n == 1 ? "" : n == total ? " and " : ", ",
                            OPTS[i].name);
  }
}

void kx_options_help(FILE *out, int man) {
  doc d = {out, man};
  char text[2048], lists[2][512];
  kx_config dflt;
  set_defaults(&dflt);
  name_list(lists[0], sizeof lists[0], 1);
  name_list(lists[1], sizeof lists[1], 0);

  if (man)
    fprintf(out, ".TH KIMODO-EXPORTD 8 \"\" \"kimodo-exportd %s\" \"System Administration\"\n"
            ".nh\n.ad l\n", /* flags read better unhyphenated and ragged */
            KXP_VERSION);
  else
    fputs("KIMODO-EXPORTD(8)\n", out);
  doc_section(&d, "NAME");
  doc_para(&d, "kimodo-exportd - write motion batches received over KXP1 as Kimodo NPZ, BVH, "
           "G1 MuJoCo CSV and AMASS NPZ files", 1);

  doc_section(&d, "SYNOPSIS");
  doc_line(&d, "kimodo-exportd [--config FILE] [OPTION]...");
  doc_line(&d, "kimodo-exportd --check-config [--config FILE] [OPTION]...");

  doc_section(&d, "DESCRIPTION");
  doc_para(&d, "kimodo-exportd receives motion batches over the KXP1 protocol, on a Unix "
           "socket and optionally TCP, and writes them below an output root as Kimodo NPZ, "
           "BVH, G1 MuJoCo CSV and AMASS NPZ files; the files of one request are committed "
           "all together or not at all. kimodo-export(1) and libkimodo-export are its "
           "clients.", 1);
  doc_para(&d, "Each setting is taken from its default, then from the configuration file "
           "given with --config, then from the command line: a flag overrides the file.", 0);

  doc_section(&d, "OPTIONS");
  for (int i = 0; i < N_OPTS; i++) {
    const option_def *o = &OPTS[i];
    char flag[64], dtext[300];
    snprintf(flag, sizeof flag, "--%s", o->name);
    default_text(dtext, sizeof dtext, o, &dflt, man);
    snprintf(text, sizeof text, "%s (default: %s%s)", o->help, dtext,
             o->flags & LIVE ? "; reloaded by SIGHUP" : "");
    doc_item(&d, flag, o->kind == K_BOOL ? "[=yes|no]" : o->arg, text);
  }
  for (int i = 0; i < N_ACTIONS; i++) {
    char flag[64];
    snprintf(flag, sizeof flag, "--%s", ACTIONS[i].name);
    doc_item(&d, flag, ACTIONS[i].arg, ACTIONS[i].help);
  }

  doc_section(&d, "CONFIGURATION FILE");
  doc_para(&d, "Without --config no file is read (the systemd unit passes --config "
           "/etc/kimodo-exportd.conf). The file holds one setting per line, key = value, the "
           "key being the flag's name without the leading -- (root = /var/lib/kimodo-exportd). "
           "Blanks around the key and the value are ignored and the value is the rest of the "
           "line. Empty lines and lines whose first non-blank character is # are comments; "
           "a # after a value is part of it. yes/no settings take yes, no, true, false, on, "
           "off, 1 or 0; an empty value turns unix, tcp and token-file off. Relative paths "
           "are taken from the daemon's working folder (/ under systemd).", 1);
  doc_para(&d, "The file is strict: an unknown key, a value that is refused or a key given "
           "twice is an error naming FILE:LINE and the key, and the daemon does not start.",
           0);
  snprintf(text, sizeof text,
           "SIGHUP reads the configuration again (defaults, file, flags, token file) and "
           "applies %s at once, without closing any connection: each limit holds from its "
           "next check (max-header and max-payload for connections opened after the "
           "reload). A change to %s is logged as needing a restart and the running value is "
           "kept; so is removing the token. A file that does not load is logged and changes "
           "nothing.",
           lists[0], lists[1]);
  doc_para(&d, text, 0);

  doc_section(&d, "SIGNALS");
  doc_item(&d, "SIGTERM, SIGINT", NULL,
           "stop accepting, answer every request whose bytes have arrived, remove the Unix "
           "socket file (never one passed by systemd) and exit 0; busy connections get grace "
           "seconds. A second signal closes every connection at once (exports already "
           "running finish).");
  doc_item(&d, "SIGHUP", NULL,
           "reload the configuration (see CONFIGURATION FILE). The log is stderr, so there is "
           "no log file to reopen.");
  doc_item(&d, "SIGPIPE, SIGXFSZ", NULL,
           "ignored: a vanished client is a write error, a file past RLIMIT_FSIZE an "
           "io_error reply.");

  doc_section(&d, "SYSTEMD");
  doc_para(&d, "With Type=notify the daemon sends READY=1 once every listener accepts "
           "connections, STATUS= with its counters (connections, requests, files written, "
           "errors, queued exports) every status-interval seconds, RELOADING=1 then READY=1 "
           "around a SIGHUP reload, and STOPPING=1 at shutdown.", 1);
  snprintf(text, sizeof text,
           "Socket activation: sockets passed by systemd (LISTEN_FDS, from a .socket unit or "
           "systemd-socket-activate) are used instead of unix and tcp: at most one Unix "
           "stream socket and %d TCP ones, already listening. The daemon never removes the "
           "file of a socket it was given.",
           KX_MAX_TCP_LISTENERS);
  doc_para(&d, text, 0);
  doc_para(&d, "Logs are one line per event on stderr. When stderr is the journal "
           "(JOURNAL_STREAM), each line starts with its priority, <3> error, <4> warning or "
           "<6> info, and carries no time or program name; otherwise lines read "
           "\"kimodo-exportd: message\".", 0);

  doc_section(&d, "EXIT STATUS");
  doc_item(&d, "0", NULL, "stopped by SIGTERM or SIGINT; --help, --man, --version; "
           "--check-config found the configuration valid");
  doc_item(&d, "1", NULL, "could not start (output root, listeners, worker threads) or "
           "--check-config found a problem");
  doc_item(&d, "2", NULL, "the configuration was refused: a flag, the configuration file, "
           "the token file, the sockets systemd passed, or nothing to listen on");

  doc_section(&d, "FILES");
  doc_item(&d, "/etc/kimodo-exportd.conf", NULL, "the configuration the systemd unit reads");
  doc_item(&d, "/var/lib/kimodo-exportd", NULL, "the output root under systemd "
           "(StateDirectory=)");
  doc_item(&d, "/run/kimodo-exportd/kimodo-exportd.sock", NULL, "the Unix socket of "
           "kimodo-exportd.socket");

  doc_section(&d, "SEE ALSO");
  doc_para(&d, "kimodo-export(1), systemd.service(5), systemd.socket(5), sd_notify(3)", 1);
}
