/* kimodo-export's help texts: the usage of each command, --help and --man from them (the
 * option sections come from the tables, as convert's do), and usage errors. */
#include "cli_usage.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli_connect.h"
#include "convert.h"
#include "format_flags.h"
#include "import_flags.h"
#include "reqopts.h"

const char kx_cli_usage_main[] =
    "usage: kimodo-export COMMAND [OPTIONS]\n"
    "\n"
    "Talks to kimodo-exportd over its KXP1 socket.\n"
    "\n"
    "commands:\n"
    "  push    send Kimodo NPZ files and have the daemon export them\n"
    "  ping    check that the daemon answers; prints \"ok VERSION\"\n"
    "  stats   print the daemon's counters as JSON\n"
    "  convert convert motion files between formats, without a daemon\n"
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
    "A file over the daemon's --max-payload is refused before it is sent; when the daemon\n"
    "refuses a frame and closes the connection, that file fails with its answer and the\n"
    "files after it go on a new connection.\n"
    "\n";

static const char usage_ping[] =
    "usage: kimodo-export ping [--socket PATH | --tcp HOST:PORT] [--token-file FILE]\n"
    "\n"
    "Sends a ping and prints \"ok VERSION\".\n"
    "\n";

static const char usage_stats[] =
    "usage: kimodo-export stats [--socket PATH | --tcp HOST:PORT] [--token-file FILE]\n"
    "                           [--prometheus]\n"
    "\n"
    "Prints the daemon's counters (requests, errors, bytes, files, queue, workers, uptime)\n"
    "as JSON.\n"
    "\n"
    "  --prometheus         print the daemon's metrics in the Prometheus text format\n"
    "                       instead (as GET /metrics serves them; for the node\n"
    "                       exporter's textfile collector)\n"
    "\n";

int kx_cli_usage_error(const char *cmd, const char *msg) {
  fprintf(stderr, "kimodo-export %s: %s\nTry `kimodo-export %s --help`.\n", cmd, msg, cmd);
  return KX_CLI_EXIT_LOCAL;
}

void kx_cli_print_usage(const char *cmd) {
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

int kx_cli_print_man(void) {
  /* the option sections come from the tables, as --help prints them */
  char *flags[4] = {NULL, NULL, NULL, NULL};
  size_t len[4];
  for (int k = 0; k < 4; k++) {
    FILE *f = open_memstream(&flags[k], &len[k]);
    if (f == NULL)
      return KX_CLI_EXIT_LOCAL;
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
  kx_cli_man(stdout, kx_cli_usage_main, titles, texts, 8, usage_conn);
  for (int k = 0; k < 4; k++) free(flags[k]);
  return 0;
}
