/* push, ping and stats's flags (see cli_args.h): getopt_long over the commands' own flags
 * and the option tables', then the checks that need every flag seen. */
#include "cli_args.h"

#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli_connect.h"
#include "cli_usage.h"
#include "format_flags.h"
#include "net.h"

enum {
  OPT_SOCKET = 256,
  OPT_TCP,
  OPT_TOKEN_FILE,
  OPT_TIMEOUT,
  OPT_TLS,
  OPT_TLS_CA,
  OPT_TLS_CERT,
  OPT_TLS_KEY,
  OPT_SKELETON, /* push's options from here on */
  OPT_MODEL,
  OPT_FORMATS,
  OPT_COMPRESS,
  OPT_ID,
  OPT_PROMETHEUS,
  OPT_MAX_INPUT,
  OPT_EACH,
  OPT_KEEP_GOING,
};

static const struct option fixed[] = {
    {"socket", required_argument, NULL, OPT_SOCKET},
    {"tcp", required_argument, NULL, OPT_TCP},
    {"token-file", required_argument, NULL, OPT_TOKEN_FILE},
    {"timeout", required_argument, NULL, OPT_TIMEOUT},
    {"tls", no_argument, NULL, OPT_TLS},
    {"tls-ca", required_argument, NULL, OPT_TLS_CA},
    {"tls-cert", required_argument, NULL, OPT_TLS_CERT},
    {"tls-key", required_argument, NULL, OPT_TLS_KEY},
    {"skeleton", required_argument, NULL, OPT_SKELETON},
    {"model", required_argument, NULL, OPT_MODEL},
    {"output", required_argument, NULL, 'o'},
    {"formats", required_argument, NULL, OPT_FORMATS},
    {"compress", no_argument, NULL, OPT_COMPRESS},
    {"id", required_argument, NULL, OPT_ID},
    {"prometheus", no_argument, NULL, OPT_PROMETHEUS},
    {"max-input", required_argument, NULL, OPT_MAX_INPUT},
    {"each", no_argument, NULL, OPT_EACH},
    {"keep-going", no_argument, NULL, OPT_KEEP_GOING},
    {"help", no_argument, NULL, 'h'},
    {NULL, 0, NULL, 0},
};

/* A finite number, above 0 (or 0 too with allow_zero). */
static int parse_positive(const char *s, double *out, int allow_zero) {
  char *end;
  errno = 0;
  double v = strtod(s, &end);
  if (errno != 0 || end == s || *end != '\0' || !isfinite(v) || v < 0 || (!allow_zero && v == 0))
    return -1;
  *out = v;
  return 0;
}

/* A flag for another command: --prometheus is stats's, push's own and the tables' are
 * push's. Returns -1 (reported) or 0. */
static int check_scope(const char *cmd, int ch, int idx, const struct option *longopts) {
  char msg[512];
  if (ch == OPT_PROMETHEUS && strcmp(cmd, "stats") != 0) {
    snprintf(msg, sizeof msg, "option '--prometheus' is only for stats");
    return kx_cli_usage_error(cmd, msg), -1;
  }
  if (strcmp(cmd, "push") != 0 && ch != OPT_PROMETHEUS && (ch >= OPT_SKELETON || ch == 'o')) {
    snprintf(msg, sizeof msg, "option '%s%s' is only for push", idx >= 0 ? "--" : "-",
             idx >= 0 ? longopts[idx].name : "o");
    return kx_cli_usage_error(cmd, msg), -1;
  }
  return 0;
}

/* The connection's flags. 1 taken, 0 not one of them, -1 a bad value (reported). */
static int take_conn_flag(const char *cmd, int ch, kx_cli_opts *o) {
  switch (ch) {
  case OPT_SOCKET:
    o->socket_path = optarg;
    return 1;
  case OPT_TCP:
    o->tcp = optarg;
    return 1;
  case OPT_TOKEN_FILE:
    o->token_file = optarg;
    return 1;
  case OPT_TLS:
    o->tls = 1;
    return 1;
  case OPT_TLS_CA:
    o->tls_opts.ca_file = optarg;
    o->tls = 1;
    return 1;
  case OPT_TLS_CERT:
    o->tls_opts.cert_file = optarg;
    o->tls = 1;
    return 1;
  case OPT_TLS_KEY:
    o->tls_opts.key_file = optarg;
    o->tls = 1;
    return 1;
  case OPT_TIMEOUT:
    if (parse_positive(optarg, &o->timeout_s, 1) < 0 || o->timeout_s > 86400)
      return kx_cli_usage_error(cmd, "--timeout: expected seconds between 0 and 86400"), -1;
    return 1;
  default:
    return 0;
  }
}

/* push's own flags and stats's --prometheus, as take_conn_flag. */
static int take_command_flag(const char *cmd, int ch, kx_cli_opts *o) {
  switch (ch) {
  case OPT_SKELETON:
    o->skeleton = optarg;
    return 1;
  case OPT_MODEL:
    o->model = optarg;
    return 1;
  case 'o':
    o->output = optarg;
    return 1;
  case OPT_FORMATS:
    o->formats = optarg;
    return 1;
  case OPT_COMPRESS:
    o->compress = 1;
    return 1;
  case OPT_ID:
    o->id = optarg;
    return 1;
  case OPT_PROMETHEUS:
    o->prometheus = 1;
    return 1;
  case OPT_MAX_INPUT:
    if (kx_cli_parse_bytes(optarg, &o->max_input) < 0)
      return kx_cli_usage_error(cmd, "--max-input: expected bytes above 0 (suffix K, M or G)"), -1;
    return 1;
  case OPT_EACH:
    o->each = 1;
    return 1;
  case OPT_KEEP_GOING:
    o->keep_going = 1;
    return 1;
  default:
    return 0;
  }
}

/* A request, format or import flag; anything else is getopt's complaint. 1 taken, -1 a
 * usage error (reported). */
static int take_table_flag(const char *cmd, int ch, char **argv, kx_cli_opts *o) {
  kx_error ferr;
  int t = kx_flags_take(ch, optarg, &o->reqopts, &o->options, &o->import, &ferr);
  if (t < 0)
    return kx_cli_usage_error(cmd, ferr.message), -1;
  if (t > 0) {
    o->import_flag |= ch >= KX_FLAG_IMPORT && ch < KX_FLAG_FORMAT;
    return 1;
  }
  char msg[512];
  kx_flags_getopt_error(ch, argv, msg, sizeof msg);
  return kx_cli_usage_error(cmd, msg), -1;
}

/* What needs every flag seen: where to connect, and the operands each command takes.
 * Returns -1 (reported) or 0. */
static int check_operands(const char *cmd, int argc, char **argv, int first, kx_cli_opts *o) {
  char msg[512];
  const char *where = kx_cli_where(&o->socket_path, &o->tcp, &o->tls, &o->tls_opts);
  if (where != NULL)
    return kx_cli_usage_error(cmd, where), -1;
  char host[256], port[16];
  const char *why;
  if (o->tcp != NULL &&
      kx_net_split_host_port(o->tcp, 0, host, sizeof host, port, sizeof port, &why) < 0) {
    snprintf(msg, sizeof msg, "--tcp: expected HOST:PORT ([ADDRESS]:PORT for IPv6), got '%s'",
             o->tcp);
    return kx_cli_usage_error(cmd, msg), -1;
  }
  int push = strcmp(cmd, "push") == 0;
  if (push && o->each) {
    if (o->skeleton != NULL || o->model != NULL)
      return kx_cli_usage_error(cmd, "--each takes each file's skeleton; drop --skeleton/--model"),
             -1;
    if (first >= argc)
      return kx_cli_usage_error(cmd, "no FILE given"), -1;
  } else if (push) {
    if (o->keep_going)
      return kx_cli_usage_error(cmd, "--keep-going is for --each"), -1;
    if (o->import_flag)
      return kx_cli_usage_error(cmd, "import options are for --each (push alone sends Kimodo NPZ)"),
             -1;
    if (o->skeleton == NULL && o->model == NULL)
      return kx_cli_usage_error(cmd, "give --skeleton S or --model M"), -1;
    if (o->output == NULL)
      return kx_cli_usage_error(cmd, "--output STEM is required"), -1;
    if (first >= argc)
      return kx_cli_usage_error(cmd, "no FILE.npz given"), -1;
  } else if (first < argc) {
    snprintf(msg, sizeof msg, "unexpected argument '%s'", argv[first]);
    return kx_cli_usage_error(cmd, msg), -1;
  }
  return 0;
}

int kx_cli_parse_args(const char *cmd, int argc, char **argv, kx_cli_opts *o, int *first_file) {
  struct option longopts[sizeof fixed / sizeof *fixed + KX_FLAG_LONGOPTS];
  kx_flags_longopts(fixed, KX_REQOPT_PUSH, longopts);
  memset(o, 0, sizeof *o);
  kx_reqopts_init(&o->reqopts);
  kx_options_init(&o->options);
  o->timeout_s = KX_CLIENT_DEFAULT_TIMEOUT_MS / 1000.0;
  o->max_input = KX_CLI_DEFAULT_MAX_INPUT;
  optind = 1;
  opterr = 0;
  int ch, idx;
  while ((idx = -1, ch = getopt_long(argc, argv, ":ho:", longopts, &idx)) != -1) {
    if (check_scope(cmd, ch, idx, longopts) < 0)
      return -1;
    if (ch == 'h') {
      kx_cli_print_usage(cmd);
      return 1;
    }
    int t = take_conn_flag(cmd, ch, o);
    if (t == 0)
      t = take_command_flag(cmd, ch, o);
    if (t == 0)
      t = take_table_flag(cmd, ch, argv, o);
    if (t < 0)
      return -1;
  }
  *first_file = optind;
  return check_operands(cmd, argc, argv, optind, o);
}

int kx_cli_opts_connect(const kx_cli_opts *o, kx_client **c) {
  return kx_cli_connect(o->socket_path, o->tcp, o->tls ? &o->tls_opts : NULL, o->token_file,
                        (int)(o->timeout_s * 1000), c);
}
