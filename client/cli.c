/* kimodo-export: push Kimodo NPZ files to kimodo-exportd, ping it, read its stats.
 * Exit status: 0 success, 1 usage or local error (bad arguments, unreadable file, cannot
 * connect, timeout; printed as "kimodo-export: MESSAGE"), 2 the daemon answered with an
 * error ("error: CODE: MESSAGE"). */
#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli_connect.h"
#include <cjson/cJSON.h>

#include "kxclient.h"
#include "export/formats.h"
#include "kxp.h"
#include "motion/motion.h"
#include "convert.h"
#include "net.h"
#include "format_flags.h"
#include "import/npz_read.h"
#include "push_batch.h"
#include "import_flags.h"
#include "json_text.h"
#include "list_options.h"
#include "push_each.h"
#include "export/qpos_csv.h"
#include "reply_parse.h"
#include "token.h"

#define EXIT_LOCAL 1
#define EXIT_DAEMON 2

/* The dtypes the protocol accepts; other members of a file are skipped with a warning. */

static const char usage_main[] =
    "usage: kimodo-export COMMAND [OPTIONS]\n"
    "\n"
    "Talks to kimodo-exportd over its KXP1 socket.\n"
    "\n"
    "commands:\n"
    "  push    send Kimodo NPZ files and have the daemon export them\n"
    "  ping    check that the daemon answers; prints \"ok VERSION\"\n"
    "  stats   print the daemon's counters as JSON\n"
    "  help    show this text, or `kimodo-export help COMMAND`\n"
    "\n"
    "Run `kimodo-export COMMAND --help` for a command's options.\n"
    "Exit status: 0 ok, 1 usage or local error (including cannot connect or timeout,\n"
    "printed as `kimodo-export: MESSAGE`), 2 the daemon answered with an error (printed\n"
    "as `error: CODE: MESSAGE`).\n";

static const char usage_conn[] =
    "connection (at most one; without either: $KIMODO_EXPORTD_SOCKET (a path, unix:PATH,\n"
    "tcp:HOST:PORT or tls:HOST:PORT), else\n"
    "./kimodo-exportd.sock when it exists, else /run/kimodo-exportd/kimodo-exportd.sock):\n"
    "  --socket PATH        the daemon's Unix socket\n"
    "  --tcp HOST:PORT      the daemon's TCP listener ([ADDR]:PORT for IPv6);\n"
    "                       tls:HOST:PORT is --tcp HOST:PORT --tls\n"
    "  --tls                TLS over --tcp, the daemon's certificate checked against the\n"
    "                       system's CAs and for HOST\n"
    "  --tls-ca FILE        trust the CAs of this PEM file instead (implies --tls)\n"
    "  --tls-cert FILE      client certificate, PEM, for a daemon with --tls-client-ca\n"
    "  --tls-key FILE       its private key (default: in --tls-cert's file)\n"
    "  --token-file FILE    send the token on FILE's first line (trailing blanks removed),\n"
    "                       read as the daemon reads its --token-file\n"
    "  --timeout SECONDS    give up when the daemon makes no progress for this long\n"
    "                       (default 60; 0 waits forever)\n"
    "  -h, --help           show this text\n";

static const char usage_push[] =
    "usage: kimodo-export push [--socket PATH | --tcp HOST:PORT]\n"
    "                          (--skeleton S | --model M) [--fps HZ] --output STEM\n"
    "                          [--formats npz,bvh,csv,amass,glb] [--overwrite] [--compress]\n"
    "                          [--token-file FILE] [--id ID] [--max-input BYTES] FILE.npz...\n"
    "\n"
    "Reads each FILE.npz (stored or deflated) and sends all of its arrays in one export\n"
    "request. One file is sent as one sample (shapes [T,...]); several files are stacked\n"
    "into one batch [B,T,...] in the order given, so they must hold the same arrays with\n"
    "the same dtypes and shapes. Arrays whose dtype is not one of <f4 <f8 |b1 |u1 (the\n"
    "protocol's dtypes) are skipped with a warning on stderr; a file left with no array\n"
    "is an error.\n"
    "\n"
    "Prints the paths the daemon wrote, relative to its output root, one per line.\n"
    "\n"
    "export options:\n"
    "  --skeleton S         somaskel30 | somaskel77 | g1skel34 | smplx22\n"
    "  --model M            a Kimodo model name (e.g. Kimodo-SOMA-RP-v1), instead of --skeleton\n"
    "  -o, --output STEM    output stem, relative to the daemon's output root\n"
    "  --formats LIST       comma-separated formats (default: the daemon's, as Kimodo's CLI)\n"
    "  --compress           deflate the NPZ members\n"
    "  --id ID              request id (echoed by the daemon)\n"
    "  --max-input BYTES    uncompressed bytes all the files may hold together, checked\n"
    "                       from their zip directories before anything is inflated\n"
    "                       (default 1G, the daemon's default --max-payload; suffix K M G)\n"
    "\n"
    "push --each [-o PREFIX] [--keep-going] [options] INPUT...: one request per file (Kimodo\n"
    "NPZ, SOMA BVH, G1 CSV or AMASS NPZ; folders walked recursively), pipelined on one\n"
    "connection, each on its own skeleton and length; stems as `convert` gives them, under\n"
    "PREFIX when given. Progress on a terminal, then a summary line and one line per failed\n"
    "file; stops at the first failure unless --keep-going. Exit status 2 when a file failed.\n"
    "\n";

static const char usage_ping[] =
    "usage: kimodo-export ping [--socket PATH | --tcp HOST:PORT] [--token-file FILE]\n"
    "\n"
    "Sends a ping and prints \"ok VERSION\".\n"
    "\n";

static const char usage_stats[] =
    "usage: kimodo-export stats [--socket PATH | --tcp HOST:PORT] [--token-file FILE]\n"
    "\n"
    "Prints the daemon's counters (requests, errors, bytes, files, queue, workers, uptime)\n"
    "as JSON.\n"
    "\n"
    "  --prometheus         print the daemon's metrics in the Prometheus text format\n"
    "                       instead (as GET /metrics serves them; for the node\n"
    "                       exporter's textfile collector)\n"
    "\n";

typedef struct cli_opts {
  const char *socket_path;
  const char *tcp;
  const char *token_file;
  int tls; /* over tcp */
  kx_client_tls tls_opts;
  double timeout_s;
  const char *skeleton;
  const char *model;
  const char *output;
  const char *formats;
  int compress;
  const char *id;
  int prometheus;
  uint64_t max_input;
  int each, keep_going;
  kx_reqopts reqopts;       /* the request-option table's, from their flags */
  kx_option_set options;    /* the format table's, from their flags */
  kx_import_options import; /* --each: how the files are read */
  int import_flag;          /* an import flag was given */
} cli_opts;


/* A failure here, not the daemon's answer: no protocol code. */
static void print_error(const kx_error *e) { kx_cli_local_error(e); }

/* A reply with ok=false, with the code as the daemon sent it (it may be newer than us). */
static void print_reply_error(const kx_reply *r) { kx_cli_daemon_error(r->code_name, r->message); }

static int usage_error(const char *cmd, const char *msg) {
  fprintf(stderr, "kimodo-export %s: %s\nTry `kimodo-export %s --help`.\n", cmd, msg, cmd);
  return EXIT_LOCAL;
}

static void print_usage(const char *cmd) {
  kx_reqopts push_defaults;
  kx_reqopts_init(&push_defaults); /* push sends only what is given: the daemon's defaults */
  if (strcmp(cmd, "push") == 0) {
    fputs(usage_push, stdout);
    kx_request_flags_usage(stdout, KX_REQOPT_PUSH, &push_defaults);
    fputs("import options (push --each):\n", stdout);
    kx_import_flags_usage(stdout);
    kx_format_flags_usage(stdout);
    fputs("\n", stdout);
  } else if (strcmp(cmd, "ping") == 0)
    fputs(usage_ping, stdout);
  else
    fputs(usage_stats, stdout);
  fputs(usage_conn, stdout);
}

/* ---- options ---------------------------------------------------------- */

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

/* Parses argv (argv[0] is the command). Returns -1 on a usage error (already reported),
 * 1 when --help was shown, 0 otherwise; *first_file is the index of the first operand. */
static int parse_args(const char *cmd, int argc, char **argv, cli_opts *o, int *first_file) {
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
  struct option longopts[sizeof fixed / sizeof *fixed + KX_FLAG_LONGOPTS];
  kx_flags_longopts(fixed, KX_REQOPT_PUSH, longopts);
  int push = strcmp(cmd, "push") == 0;
  char msg[512];
  memset(o, 0, sizeof *o);
  kx_reqopts_init(&o->reqopts);
  kx_options_init(&o->options);
  o->timeout_s = KX_CLIENT_DEFAULT_TIMEOUT_MS / 1000.0;
  o->max_input = KX_CLI_DEFAULT_MAX_INPUT;
  optind = 1;
  opterr = 0;
  int ch, idx;
  while ((idx = -1, ch = getopt_long(argc, argv, ":ho:", longopts, &idx)) != -1) {
    if (ch == OPT_PROMETHEUS && strcmp(cmd, "stats") != 0) {
      snprintf(msg, sizeof msg, "option '--prometheus' is only for stats");
      return usage_error(cmd, msg), -1;
    }
    if (!push && ch != OPT_PROMETHEUS && (ch >= OPT_SKELETON || ch == 'o')) {
      snprintf(msg, sizeof msg, "option '%s%s' is only for push", idx >= 0 ? "--" : "-",
               idx >= 0 ? longopts[idx].name : "o");
      return usage_error(cmd, msg), -1;
    }
    switch (ch) {
    case 'h':
      print_usage(cmd);
      return 1;
    case OPT_SOCKET:
      o->socket_path = optarg;
      break;
    case OPT_TCP:
      o->tcp = optarg;
      break;
    case OPT_TOKEN_FILE:
      o->token_file = optarg;
      break;
    case OPT_TLS:
      o->tls = 1;
      break;
    case OPT_TLS_CA:
      o->tls_opts.ca_file = optarg;
      o->tls = 1;
      break;
    case OPT_TLS_CERT:
      o->tls_opts.cert_file = optarg;
      o->tls = 1;
      break;
    case OPT_TLS_KEY:
      o->tls_opts.key_file = optarg;
      o->tls = 1;
      break;
    case OPT_TIMEOUT:
      if (parse_positive(optarg, &o->timeout_s, 1) < 0 || o->timeout_s > 86400)
        return usage_error(cmd, "--timeout: expected seconds between 0 and 86400"), -1;
      break;
    case OPT_SKELETON:
      o->skeleton = optarg;
      break;
    case OPT_MODEL:
      o->model = optarg;
      break;
    case 'o':
      o->output = optarg;
      break;
    case OPT_FORMATS:
      o->formats = optarg;
      break;
    case OPT_COMPRESS:
      o->compress = 1;
      break;
    case OPT_ID:
      o->id = optarg;
      break;
    case OPT_PROMETHEUS:
      o->prometheus = 1;
      break;
    case OPT_MAX_INPUT:
      if (kx_cli_parse_bytes(optarg, &o->max_input) < 0)
        return usage_error(cmd, "--max-input: expected bytes above 0 (suffix K, M or G)"), -1;
      break;
    case OPT_EACH:
      o->each = 1;
      break;
    case OPT_KEEP_GOING:
      o->keep_going = 1;
      break;
    default: {
      kx_error ferr;
      int t = kx_flags_take(ch, optarg, &o->reqopts, &o->options, &o->import, &ferr);
      if (t < 0)
        return usage_error(cmd, ferr.message), -1;
      if (t > 0) {
        o->import_flag |= ch >= KX_FLAG_IMPORT && ch < KX_FLAG_FORMAT;
        break;
      }
      kx_flags_getopt_error(ch, argv, msg, sizeof msg);
      return usage_error(cmd, msg), -1;
    }
    }
  }
  *first_file = optind;
  const char *where = kx_cli_where(&o->socket_path, &o->tcp, &o->tls, &o->tls_opts);
  if (where != NULL)
    return usage_error(cmd, where), -1;
  char host[256], port[16];
  const char *why;
  if (o->tcp != NULL &&
      kx_net_split_host_port(o->tcp, 0, host, sizeof host, port, sizeof port, &why) < 0) {
    snprintf(msg, sizeof msg, "--tcp: expected HOST:PORT ([ADDRESS]:PORT for IPv6), got '%s'",
             o->tcp);
    return usage_error(cmd, msg), -1;
  }
  if (push && o->each) {
    if (o->skeleton != NULL || o->model != NULL)
      return usage_error(cmd, "--each takes each file's skeleton; drop --skeleton/--model"), -1;
    if (optind >= argc)
      return usage_error(cmd, "no FILE given"), -1;
  } else if (push) {
    if (o->keep_going)
      return usage_error(cmd, "--keep-going is for --each"), -1;
    if (o->import_flag)
      return usage_error(cmd, "import options are for --each (push alone sends Kimodo NPZ)"), -1;
    if (o->skeleton == NULL && o->model == NULL)
      return usage_error(cmd, "give --skeleton S or --model M"), -1;
    if (o->output == NULL)
      return usage_error(cmd, "--output STEM is required"), -1;
    if (optind >= argc)
      return usage_error(cmd, "no FILE.npz given"), -1;
  } else if (optind < argc) {
    snprintf(msg, sizeof msg, "unexpected argument '%s'", argv[optind]);
    return usage_error(cmd, msg), -1;
  }
  return 0;
}

/* Prints why when it fails (cli_connect.c). */
static int connect_to(const cli_opts *o, kx_client **c) {
  return kx_cli_connect(o->socket_path, o->tcp, o->tls ? &o->tls_opts : NULL, o->token_file,
                        (int)(o->timeout_s * 1000), c);
}

/* For push --each: connect_to prints why it failed itself. */
static int connect_each(void *ctx, kx_client **c, kx_error *err) {
  kx_error_clear(err);
  return connect_to(ctx, c);
}

/* ---- push ------------------------------------------------------------- */

/* Splits "npz,bvh" in place into list (at most cap entries). */

static int cmd_push(int argc, char **argv) {
  cli_opts o;
  int first;
  int prc = parse_args("push", argc, argv, &o, &first);
  if (prc != 0)
    return prc > 0 ? 0 : EXIT_LOCAL;

  kx_error err;
  kx_error_clear(&err);
  int n_files = argc - first;
  char **paths = argv + first;
  const char *formats[KX_MAX_FORMATS * 2];
  char *fmt_buf = NULL;
  int n_formats = -1;
  if (o.formats != NULL) {
    fmt_buf = strdup(o.formats);
    if (fmt_buf == NULL ||
        (n_formats = kx_format_list_split(fmt_buf, "--formats", formats,
                                          (int)(sizeof formats / sizeof *formats), &err)) < 0) {
      free(fmt_buf);
      print_error(&err);
      return EXIT_LOCAL;
    }
  }
  if (o.each) {
    if (kx_reqopt_given(&o.reqopts, kx_reqopt_index("fps")))
      o.import.source_fps = o.reqopts.fps; /* the files' rate, as push sends it */
    o.import.g1_rule = kx_qpos_csv_rule(&o.options);
    kx_push_each_opts po = {.output = o.output,
                            .formats = formats,
                            .n_formats = n_formats,
                            .compress = o.compress,
                            .keep_going = o.keep_going,
                            .import = o.import,
                            .reqopts = &o.reqopts,
                            .options = &o.options,
                            .max_input = o.max_input,
                            .connect = connect_each,
                            .connect_ctx = &o};
    int st = kx_push_each(paths, n_files, &po);
    free(fmt_buf);
    return st;
  }

  int rc = EXIT_LOCAL;
  kx_npz *z = calloc((size_t)n_files, sizeof *z);
  char *extra_json = kx_format_flags_extra_json(&o.options, &o.reqopts);
  kx_push_set set = {0};
  kx_client *c = NULL;
  if (z == NULL || extra_json == NULL) {
    kx_fail(&err, KX_E_INTERNAL, "out of memory");
    goto out;
  }
  uint64_t input_left = o.max_input; /* one cap for all the files */
  for (int f = 0; f < n_files; f++) {
    if (kx_npz_read_file_within(paths[f], &input_left, &z[f], &err) < 0) { /* names the file */
      if (err.code == KX_E_TOO_LARGE) {
        kx_error why = err;
        kx_fail(&err, KX_E_TOO_LARGE, "%.400s (--max-input %llu)", why.message,
                (unsigned long long)o.max_input);
      }
      goto out;
    }
    if (f > 0 && kx_push_set_check(&z[0], paths[0], &z[f], paths[f], &err) < 0)
      goto out;
  }
  if (kx_push_set_build(z, paths, n_files, &set, &err) < 0)
    goto out;
  if (connect_to(&o, &c) < 0)
    goto out; /* the reason is printed */

  kx_export_opts eo = {
      .skeleton = o.skeleton,
      .model = o.model,
      .output = o.output, /* fps, overwrite, ...: the request options in extra_json */
      .formats = n_formats >= 0 ? formats : NULL,
      .n_formats = n_formats,
      .compress = o.compress,
      .id = o.id,
      .extra_json = extra_json,
  };
  kx_reply r;
  if (kx_client_export(c, set.arrays, set.n, &eo, &r, &err) < 0)
    goto out;
  if (r.ok) {
    for (int i = 0; i < r.n_paths; i++) printf("%s\n", r.paths[i]);
    rc = fflush(stdout) == 0 ? 0 : EXIT_LOCAL;
  } else {
    print_reply_error(&r);
    rc = EXIT_DAEMON;
  }
  kx_reply_free(&r);
  kx_error_clear(&err);
out:
  if (err.code != KX_OK)
    print_error(&err);
  kx_client_close(c);
  kx_push_set_free(&set);
  for (int f = 0; z != NULL && f < n_files; f++) kx_npz_free(&z[f]);
  free(z);
  free(fmt_buf);
  cJSON_free(extra_json);
  return rc;
}

/* ---- ping and stats --------------------------------------------------- */

/* ping and stats: their flags, then the connection. Returns -1 once connected, else the
 * exit status (0 after --help). */
static int connect_for(const char *cmd, int argc, char **argv, kx_client **c, cli_opts *o) {
  int first;
  int prc = parse_args(cmd, argc, argv, o, &first);
  if (prc != 0)
    return prc > 0 ? 0 : EXIT_LOCAL;
  if (connect_to(o, c) < 0)
    return EXIT_LOCAL;
  return -1;
}

/* Sends op and reads its reply, as push does: a reply with ok=false is the daemon's error
 * (exit 2, whatever its code); no reply at all is a local or transport failure (exit 1).
 * Returns -1 with *r holding an ok reply, else the exit status (the error printed). */
static int op_reply(kx_client *c, const char *op, int prometheus, kx_reply *r) {
  kx_error err;
  int sent = prometheus ? kx_client_send_stats_prometheus(c, &err)
                        : kx_client_send_op(c, op, NULL, &err);
  if (sent < 0 || kx_client_recv_reply(c, r, &err) < 0) {
    print_error(&err);
    return EXIT_LOCAL;
  }
  if (!r->ok) {
    print_reply_error(r);
    kx_reply_free(r);
    return EXIT_DAEMON;
  }
  return -1;
}

static int cmd_ping(int argc, char **argv) {
  kx_client *c;
  cli_opts o;
  int status = connect_for("ping", argc, argv, &c, &o);
  if (status >= 0)
    return status;
  kx_reply r;
  status = op_reply(c, "ping", 0, &r);
  kx_client_close(c);
  if (status >= 0)
    return status;
  const char *v = kx_reply_string(&r, "version");
  printf("ok %s\n", v ? v : "");
  kx_reply_free(&r);
  return fflush(stdout) == 0 ? 0 : EXIT_LOCAL;
}

static int cmd_stats(int argc, char **argv) {
  kx_client *c;
  cli_opts o;
  int status = connect_for("stats", argc, argv, &c, &o);
  if (status >= 0)
    return status;
  kx_reply r;
  status = op_reply(c, "stats", o.prometheus, &r);
  kx_client_close(c);
  if (status >= 0)
    return status;
  if (o.prometheus) {
    const char *p = kx_reply_string(&r, "prometheus");
    if (p == NULL) {
      kx_reply_free(&r);
      fprintf(stderr, "kimodo-export: the daemon sent no metrics text (older than this "
                      "client?)\n");
      return EXIT_LOCAL;
    }
    fputs(p, stdout);
    kx_reply_free(&r);
    return fflush(stdout) == 0 ? 0 : EXIT_LOCAL;
  }
  char *text = kxc_json_print(kxc_reply_doc(&r), 1); /* the reply as parsed */
  kx_reply_free(&r);
  if (text == NULL) {
    fprintf(stderr, "kimodo-export: out of memory\n");
    return EXIT_LOCAL;
  }
  printf("%s\n", text);
  free(text);
  return fflush(stdout) == 0 ? 0 : EXIT_LOCAL;
}

int main(int argc, char **argv) {
  if (argc < 2) {
    fputs(usage_main, stderr);
    return EXIT_LOCAL;
  }
  const char *cmd = argv[1];
  if (strcmp(cmd, "-h") == 0 || strcmp(cmd, "--help") == 0) {
    fputs(usage_main, stdout);
    return 0;
  }
  if (strcmp(cmd, "--man") == 0) {
    /* the option sections come from the tables, as --help prints them */
    char *flags[4] = {NULL, NULL, NULL, NULL};
    size_t len[4];
    for (int k = 0; k < 4; k++) {
      FILE *f = open_memstream(&flags[k], &len[k]);
      if (f == NULL)
        return EXIT_LOCAL;
      if (k == 0) {
        kx_reqopts push_defaults;
        kx_reqopts_init(&push_defaults);
        kx_request_flags_usage(f, KX_REQOPT_PUSH, &push_defaults);
      } else if (k == 1)
        kx_convert_request_usage(f);
      else
        (k == 3 ? kx_format_flags_usage : kx_import_flags_usage)(f);
      fclose(f);
    }
    const char *const titles[] = {"COMMAND: push",
                                  "COMMAND: convert",
                                  "COMMAND: ping",
                                  "COMMAND: stats",
                                  "REQUEST OPTIONS (push, push --each)",
                                  "REQUEST OPTIONS (convert)",
                                  "IMPORT OPTIONS (convert, push --each)",
                                  "FORMAT OPTIONS (push, convert)"};
    const char *const texts[] = {usage_push, kx_convert_usage, usage_ping, usage_stats,
                                 flags[0],   flags[1],         flags[2],   flags[3]};
    kx_cli_man(stdout, usage_main, titles, texts, 8, usage_conn);
    for (int k = 0; k < 4; k++) free(flags[k]);
    return 0;
  }
  /* the option tables as JSON, for the checks that hold the documents to them (kept out
   * of the usage text, which the Python CLI's must equal) */
  if (strcmp(cmd, "--list-options") == 0)
    return kx_list_options(stdout) == 0 && fflush(stdout) == 0 ? 0 : EXIT_LOCAL;
  if (strcmp(cmd, "--version") == 0) {
    printf("kimodo-export %s\n", KXP_VERSION);
    return 0;
  }
  if (strcmp(cmd, "help") == 0) {
    if (argc > 2 && strcmp(argv[2], "convert") == 0) {
      char *args[] = {argv[2], "--help", NULL};
      return kx_cli_convert(2, args);
    }
    if (argc > 2 && (strcmp(argv[2], "push") == 0 || strcmp(argv[2], "ping") == 0 ||
                     strcmp(argv[2], "stats") == 0))
      print_usage(argv[2]);
    else
      fputs(usage_main, stdout);
    return 0;
  }
  if (strcmp(cmd, "convert") == 0)
    return kx_cli_convert(argc - 1, argv + 1);
  if (strcmp(cmd, "push") == 0)
    return cmd_push(argc - 1, argv + 1);
  if (strcmp(cmd, "ping") == 0)
    return cmd_ping(argc - 1, argv + 1);
  if (strcmp(cmd, "stats") == 0)
    return cmd_stats(argc - 1, argv + 1);
  fprintf(stderr, "kimodo-export: unknown command '%s'\n\n%s", cmd, usage_main);
  return EXIT_LOCAL;
}
