/* --help and --man: one document from the settings table, as text or roff. See
 * options.h. */
#include "settings_table.h"

#include <stdio.h>
#include <string.h>

#include "export/formats.h"
#include "server.h" /* KX_MAX_TCP_LISTENERS */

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
    while (*s == ' ') s++;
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

static void default_text(char *buf, size_t cap, const kx_setting *o, const kx_config *dflt,
                         int man) {
  char v[256];
  kx_settings_format(v, sizeof v, o, dflt);
  if (o->off == offsetof(kx_config, workers)) {
    if (man)
      snprintf(buf, cap, "the CPUs this process may use");
    else
      snprintf(buf, cap, "the CPUs this process may use, %s here", v);
  } else if (kx_settings_is_string(o) && v[0] == '\0') {
    snprintf(buf, cap, "none");
  } else {
    snprintf(buf, cap, "%s", v);
  }
}

/* The names of the settings that SIGHUP applies (live = 1) or does not, as "a, b and c". */
static void name_list(char *buf, size_t cap, int live) {
  size_t len = 0;
  int n = 0, total = 0;
  for (int i = 0; i < KX_N_SETTINGS; i++)
    total += !!(kx_settings[i].flags & KX_SETTING_LIVE) == live;
  buf[0] = '\0';
  for (int i = 0; i < KX_N_SETTINGS && len < cap; i++) {
    if (!!(kx_settings[i].flags & KX_SETTING_LIVE) != live)
      continue;
    n++;
    len += (size_t)snprintf(buf + len, cap - len, "%s%s",
                            n == 1       ? ""
                            : n == total ? " and "
                                         : ", ",
                            kx_settings[i].name);
  }
}

/* "somaskel30, somaskel77" for a set of skeleton bits, "none" for 0 */
static void skeleton_list(char *buf, size_t cap, unsigned bits) {
  size_t len = 0;
  buf[0] = '\0';
  for (int s = 0; s < KX_SKEL_COUNT && len < cap; s++)
    if (bits & KX_SKEL_BIT(s))
      len += (size_t)snprintf(buf + len, cap - len, "%s%s", len ? ", " : "",
                              kx_skel_name((kx_skel_id)s));
  if (len == 0)
    snprintf(buf, cap, "none (only when asked)");
}

/* The format table: each format a request may name, what it applies to, its options. */
static void doc_formats(doc *d) {
  doc_section(d, "FORMATS");
  doc_para(d,
           "The formats an export request names in \"formats\" (kimodo-export push --formats, "
           "convert --to), from the daemon's format table; see PROTOCOL.md section 5.",
           1);
  for (int f = 0; f < kx_format_count(); f++) {
    const kx_format_desc *fd = kx_format_at(f);
    if (fd->export_fn == NULL)
      continue;
    char skels[128], dflt[128], opts[256], text[640];
    size_t len = 0;
    skeleton_list(skels, sizeof skels, fd->skeletons);
    skeleton_list(dflt, sizeof dflt, fd->defaults);
    opts[0] = '\0';
    for (int k = 0; fd->options != NULL && fd->options[k] != NULL && len < sizeof opts; k++)
      len += (size_t)snprintf(opts + len, sizeof opts - len, "%s%s", k ? ", " : "",
                              fd->options[k]->name);
    snprintf(text, sizeof text, "for %s; written by default for %s; options: %s", skels, dflt,
             opts[0] ? opts : "none");
    doc_item(d, fd->name, NULL, text);
  }
}

/* The title line (roff: .TH and the layout) and NAME. */
static void doc_name(doc *d) {
  if (d->man)
    fprintf(d->out,
            ".TH KIMODO-EXPORTD 8 \"\" \"kimodo-exportd %s\" \"System Administration\"\n"
            ".nh\n.ad l\n", /* flags read better unhyphenated and ragged */
            KXP_VERSION);
  else
    fputs("KIMODO-EXPORTD(8)\n", d->out);
  doc_section(d, "NAME");
  doc_para(d,
           "kimodo-exportd - write motion batches received over KXP1 as Kimodo NPZ, BVH, "
           "G1 MuJoCo CSV, G1 TRACKER NPZ, AMASS NPZ, GLB and FBX files",
           1);
}

/* SYNOPSIS: the two ways to start. */
static void doc_synopsis(doc *d) {
  doc_section(d, "SYNOPSIS");
  doc_line(d, "kimodo-exportd [--config FILE] [OPTION]...");
  doc_line(d, "kimodo-exportd --check-config [--config FILE] [OPTION]...");
}

/* DESCRIPTION: what the daemon does, where settings come from. */
static void doc_description(doc *d) {
  doc_section(d, "DESCRIPTION");
  doc_para(d,
           "kimodo-exportd receives motion batches over the KXP1 protocol, on a Unix "
           "socket and optionally TCP, and writes them below an output root as Kimodo NPZ, "
           "BVH, G1 MuJoCo CSV, G1 TRACKER NPZ (mjlab's motion.npz), AMASS NPZ, GLB (glTF "
           "binary) and FBX (binary FBX 7.4) files (see "
           "FORMATS); the files of one request are committed "
           "all together or not at all. kimodo-export(1) and libkimodo-export are its "
           "clients.",
           1);
  doc_para(d,
           "Each setting is taken from its default, then from the configuration file "
           "given with --config, then from the command line: a flag overrides the file.",
           0);
}

/* OPTIONS: every setting of the table with its default, then the actions. */
static void doc_options(doc *d) {
  char text[2048];
  kx_config dflt;
  kx_config_defaults(&dflt);
  doc_section(d, "OPTIONS");
  for (int i = 0; i < KX_N_SETTINGS; i++) {
    const kx_setting *o = &kx_settings[i];
    char flag[64], dtext[300];
    snprintf(flag, sizeof flag, "--%s", o->name);
    default_text(dtext, sizeof dtext, o, &dflt, d->man);
    snprintf(text, sizeof text, "%s (default: %s%s)", o->help, dtext,
             o->flags & KX_SETTING_LIVE ? "; reloaded by SIGHUP" : "");
    doc_item(d, flag, o->kind == K_BOOL ? "[=yes|no]" : o->arg, text);
  }
  for (int i = 0; i < KX_N_ACTIONS; i++) {
    char flag[64];
    snprintf(flag, sizeof flag, "--%s", kx_actions[i].name);
    doc_item(d, flag, kx_actions[i].arg, kx_actions[i].help);
  }
}

/* CONFIGURATION FILE: its syntax, and what SIGHUP applies. */
static void doc_config_file(doc *d) {
  char text[2048], lists[2][640];
  name_list(lists[0], sizeof lists[0], 1);
  name_list(lists[1], sizeof lists[1], 0);
  doc_section(d, "CONFIGURATION FILE");
  doc_para(
      d,
      "Without --config no file is read (the systemd unit passes --config "
      "/etc/kimodo-exportd.conf). The file holds one setting per line, key = value, the "
      "key being the flag's name without the leading -- (root = /var/lib/kimodo-exportd). "
      "Blanks around the key and the value are ignored and the value is the rest of the "
      "line. Empty lines and lines whose first non-blank character is # are comments; "
      "a # after a value is part of it. yes/no settings take yes, no, true, false, on, "
      "off, 1 or 0; an empty value turns unix, tcp, token-file and the tls- files off. Relative paths "
      "are taken from the daemon's working folder (/ under systemd).",
      1);
  doc_para(d,
           "The file is strict: an unknown key, a value that is refused or a key given "
           "twice is an error naming FILE:LINE and the key, and the daemon does not start.",
           0);
  snprintf(text, sizeof text,
           "SIGHUP reads the configuration again (defaults, file, flags, token file, TLS "
           "certificate and key) and applies %s at once, without closing any connection: each "
           "limit holds from its next check (max-header and max-payload for connections "
           "opened after the reload; a new certificate for new connections, open ones go on "
           "with theirs). A change to %s is logged as needing a restart and the running "
           "value is kept; so is removing the token or turning TLS on or off. A file that "
           "does not load (a certificate and key that do not load or match keep the running "
           "pair) is logged and changes nothing.",
           lists[0], lists[1]);
  doc_para(d, text, 0);
}

/* MEMORY: the bound on resident memory. */
static void doc_memory(doc *d) {
  char text[2048];
  doc_section(d, "MEMORY");
  snprintf(text, sizeof text,
           "Peak resident memory stays within max-inflight + %d MiB (code, libraries, the "
           "worker threads and their malloc arenas; measured), plus, for each open "
           "connection, its 64 KiB read buffer, a header being received (at most "
           "max-header) and the replies it has not read. Every export reserves its whole "
           "working set of max-inflight from its header before its payload is read, and "
           "gives it back with its reply; exporters stream through fixed buffers.",
           KX_FIXED_OVERHEAD_MIB);
  doc_para(d, text, 0);
  doc_para(d,
           "Open files: at most max-connections, plus metrics-max-connections with metrics, "
           "plus a reserve for listeners, files and S3 sockets; a burst on the metrics "
           "address waits in its listen queue and takes no more. At start (and on a reload "
           "that raises max-connections) the daemon raises its soft RLIMIT_NOFILE that far, "
           "up to the hard limit, and warns when the hard limit is lower.",
           0);
}

/* SIGNALS. */
static void doc_signals(doc *d) {
  doc_section(d, "SIGNALS");
  doc_item(d, "SIGTERM, SIGINT", NULL,
           "stop accepting, answer every request whose bytes have arrived, remove the Unix "
           "socket file (never one passed by systemd) and exit 0; busy connections get grace "
           "seconds. A second signal closes every connection at once (exports already "
           "running finish).");
  doc_item(d, "SIGHUP", NULL,
           "reload the configuration (see CONFIGURATION FILE). The log is stderr, so there is "
           "no log file to reopen.");
  doc_item(d, "SIGPIPE, SIGXFSZ", NULL,
           "ignored: a vanished client is a write error, a file past RLIMIT_FSIZE an "
           "io_error reply.");
}

/* SYSTEMD: notify, socket activation, the journal. */
static void doc_systemd(doc *d) {
  char text[2048];
  doc_section(d, "SYSTEMD");
  doc_para(d,
           "With Type=notify the daemon sends READY=1 once every listener accepts "
           "connections, STATUS= with its counters (connections, requests, files written, "
           "errors, queued exports) every status-interval seconds, RELOADING=1 then READY=1 "
           "around a SIGHUP reload, and STOPPING=1 at shutdown.",
           1);
  snprintf(text, sizeof text,
           "Socket activation: sockets passed by systemd (LISTEN_FDS, from a .socket unit or "
           "systemd-socket-activate) are used instead of unix and tcp: at most one Unix "
           "stream socket and %d TCP ones, already listening. The daemon never removes the "
           "file of a socket it was given.",
           KX_MAX_TCP_LISTENERS);
  doc_para(d, text, 0);
  doc_para(d,
           "Logs are one line per event on stderr, one per request at info (log-level, "
           "log-format text or json). When stderr is the journal (JOURNAL_STREAM), each text "
           "line starts with its priority, <3> error, <4> warning, <6> info or <7> debug, and "
           "carries no time or program name; otherwise lines read "
           "\"kimodo-exportd: message\".",
           0);
}

/* EXIT STATUS. */
static void doc_exit_status(doc *d) {
  doc_section(d, "EXIT STATUS");
  doc_item(d, "0", NULL,
           "stopped by SIGTERM or SIGINT; --help, --man, --version; "
           "--check-config found the configuration valid");
  doc_item(d, "1", NULL,
           "could not start (output root, listeners, worker threads) or "
           "--check-config found a problem");
  doc_item(d, "2", NULL,
           "the configuration was refused: a flag, the configuration file, "
           "the token file, the TLS certificate, key or client CA, a non-loopback TCP "
           "listener without TLS and a token (see tcp), the sockets systemd passed, or "
           "nothing to listen on");
}

/* FILES: where the systemd unit keeps things. */
static void doc_files(doc *d) {
  doc_section(d, "FILES");
  doc_item(d, "/etc/kimodo-exportd.conf", NULL, "the configuration the systemd unit reads");
  doc_item(d, "/var/lib/kimodo-exportd", NULL,
           "the output root under systemd "
           "(StateDirectory=)");
  doc_item(d, "/run/kimodo-exportd/kimodo-exportd.sock", NULL,
           "the Unix socket of "
           "kimodo-exportd.socket");
}

/* SEE ALSO. */
static void doc_see_also(doc *d) {
  doc_section(d, "SEE ALSO");
  doc_para(d, "kimodo-export(1), systemd.service(5), systemd.socket(5), sd_notify(3)", 1);
}

void kx_settings_help(FILE *out, int man) {
  doc d = {out, man};
  doc_name(&d);
  doc_synopsis(&d);
  doc_description(&d);
  doc_options(&d);
  doc_formats(&d);
  doc_config_file(&d);
  doc_memory(&d);
  doc_signals(&d);
  doc_systemd(&d);
  doc_exit_status(&d);
  doc_files(&d);
  doc_see_also(&d);
}
