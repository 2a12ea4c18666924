/* The command line of push, ping and stats: one set of flags (the connection's, push's own
 * and the option tables'), each refused by the commands it is not for. */
#ifndef KX_CLI_ARGS_H
#define KX_CLI_ARGS_H

#include <stdint.h>

#include "export/options.h"
#include "import/import.h"
#include "kxclient.h"
#include "reqopts.h"

typedef struct kx_cli_opts {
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
} kx_cli_opts;

/* Parses argv (argv[0] is the command: push, ping or stats). Returns -1 on a usage error
 * (already reported), 1 when --help was shown, 0 otherwise; *first_file is the index of
 * the first operand. */
int kx_cli_parse_args(const char *cmd, int argc, char **argv, kx_cli_opts *o, int *first_file);

/* Connects as the flags say; prints why when it fails (cli_connect.c). */
int kx_cli_opts_connect(const kx_cli_opts *o, kx_client **c);

#endif
