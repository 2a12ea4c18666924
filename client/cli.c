/* kimodo-export: push Kimodo NPZ files to kimodo-exportd, ping it, read its stats.
 * Exit status: 0 success, 1 usage or local error (bad arguments, unreadable file, cannot
 * connect, timeout; printed as "kimodo-export: MESSAGE"), 2 the daemon answered with an
 * error ("error: CODE: MESSAGE"). */
#include <malloc.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>

#include "cli_args.h"
#include "cli_connect.h"
#include "cli_usage.h"

#include "kxclient.h"
#include "export/formats.h"
#include "kxp.h"
#include "motion/motion.h"
#include "convert.h"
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

#define EXIT_LOCAL KX_CLI_EXIT_LOCAL
#define EXIT_DAEMON KX_CLI_EXIT_DAEMON

/* A failure here, not the daemon's answer: no protocol code. */
static void print_error(const kx_error *e) { kx_cli_local_error(e); }

/* A reply with ok=false, with the code as the daemon sent it (it may be newer than us). */
static void print_reply_error(const kx_reply *r) { kx_cli_daemon_error(r->code_name, r->message); }

/* For push --each: kx_cli_opts_connect prints why it failed itself. */
static int connect_each(void *ctx, kx_client **c, kx_error *err) {
  kx_error_clear(err);
  return kx_cli_opts_connect(ctx, c);
}

/* ---- push ------------------------------------------------------------- */

static int cmd_push(int argc, char **argv) {
  kx_cli_opts o;
  int first;
  int prc = kx_cli_parse_args("push", argc, argv, &o, &first);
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
      if (err.code == KX_E_BAD_REQUEST)
        kx_push_not_kimodo(paths[f], NULL, &err);
      if (err.code == KX_E_TOO_LARGE) {
        kx_error why = err;
        kx_fail(&err, KX_E_TOO_LARGE, "%.400s (--max-input %llu)", why.message,
                (unsigned long long)o.max_input);
      }
      goto out;
    }
    if (kx_push_not_kimodo(paths[f], &z[f], &err) ||
        (f > 0 && kx_push_set_check(&z[0], paths[0], &z[f], paths[f], &err) < 0))
      goto out;
  }
  if (kx_push_set_build(z, paths, n_files, &set, &err) < 0)
    goto out;
  if (kx_cli_opts_connect(&o, &c) < 0)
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
static int connect_for(const char *cmd, int argc, char **argv, kx_client **c, kx_cli_opts *o) {
  int first;
  int prc = kx_cli_parse_args(cmd, argc, argv, o, &first);
  if (prc != 0)
    return prc > 0 ? 0 : EXIT_LOCAL;
  if (kx_cli_opts_connect(o, c) < 0)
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
  kx_cli_opts o;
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
  kx_cli_opts o;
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
  /* convert allocates and frees the same 0.1-4 MiB arrays per file: with glibc's sliding
   * thresholds (per thread arena too) they are unmapped and page-faulted in again each time.
   * The daemon's fixed thresholds (daemon/main.c) keep them in the heap. */
  mallopt(M_MMAP_THRESHOLD, 4 << 20);
  mallopt(M_TRIM_THRESHOLD, 64 << 20);
  if (argc < 2) {
    fputs(kx_cli_usage_main, stderr);
    return EXIT_LOCAL;
  }
  const char *cmd = argv[1];
  if (strcmp(cmd, "-h") == 0 || strcmp(cmd, "--help") == 0) {
    fputs(kx_cli_usage_main, stdout);
    return 0;
  }
  if (strcmp(cmd, "--man") == 0)
    return kx_cli_print_man();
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
      kx_cli_print_usage(argv[2]);
    else
      fputs(kx_cli_usage_main, stdout);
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
  fprintf(stderr, "kimodo-export: unknown command '%s'\n\n%s", cmd, kx_cli_usage_main);
  return EXIT_LOCAL;
}
