/* See cli_connect.h. */
#include "cli_connect.h"

#include "common/escape.h"

#include <ctype.h>
#include <errno.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "common/kx_size.h"
#include "kxp.h"
#include "token.h"

int kx_cli_parse_bytes(const char *s, uint64_t *out) {
  return kx_parse_size(s, 1, UINT64_MAX, out);
}

const char *kx_cli_default_socket(void) {
  const char *env = getenv(KX_CLI_ENV_SOCKET);
  if (env != NULL && env[0] != '\0')
    return env;
  struct stat st;
  if (stat(KX_CLI_LOCAL_SOCKET, &st) == 0)
    return KX_CLI_LOCAL_SOCKET;
  return KX_CLI_UNIT_SOCKET;
}

void kx_cli_take_address(const char *address, const char **socket_path, const char **tcp,
                         int *tls) {
  *socket_path = *tcp = NULL;
  if (strncmp(address, "tls:", 4) == 0) {
    *tcp = address + 4;
    *tls = 1;
  } else if (strncmp(address, "tcp:", 4) == 0) {
    *tcp = address + 4;
  } else if (strncmp(address, "unix:", 5) == 0) {
    *socket_path = address + 5;
  } else {
    *socket_path = address; /* a plain path */
  }
}

const char *kx_cli_where(const char **socket_path, const char **tcp, int *tls,
                         const kx_client_tls *opts) {
  if (*socket_path != NULL && *tcp != NULL)
    return "give only one of --socket PATH or --tcp HOST:PORT";
  if (*socket_path == NULL && *tcp == NULL)
    kx_cli_take_address(kx_cli_default_socket(), socket_path, tcp, tls);
  else if (*tcp != NULL && (strncmp(*tcp, "tls:", 4) == 0 || strncmp(*tcp, "tcp:", 4) == 0))
    kx_cli_take_address(*tcp, socket_path, tcp, tls);
  if (*tls && *socket_path != NULL)
    return "TLS (--tls, --tls-ca, --tls-cert, --tls-key) is for --tcp HOST:PORT; a Unix "
           "socket takes none";
  if (opts->key_file != NULL && opts->cert_file == NULL)
    return "--tls-key needs --tls-cert";
  return NULL;
}

void kx_cli_local_error(const kx_error *err) {
  char shown[4 * sizeof err->message]; /* names from files (joints, members) stay text */
  kx_escape_controls(err->message, shown, sizeof shown);
  fprintf(stderr, "kimodo-export: %s\n", shown);
}

void kx_cli_daemon_error(const char *code, const char *message) {
  char shown[4096];
  kx_escape_controls(message, shown, sizeof shown);
  fprintf(stderr, "error: %s: %s\n", code, shown);
  if (strcmp(code, "exists") == 0)
    fprintf(stderr, "kimodo-export: add --overwrite to replace the existing files\n");
}

/* The reason in the client library's "connect PEER: Reason (hint)", as "reason". */
static void reason_of(const char *message, char *out, size_t cap) {
  const char *r = strstr(message, ": ");
  r = r != NULL ? r + 2 : message;
  snprintf(out, cap, "%s", r);
  char *hint = strstr(out, " (");
  if (hint != NULL)
    *hint = '\0';
  if (out[0] != '\0' && !(out[1] != '\0' && isupper((unsigned char)out[1])))
    out[0] = (char)tolower((unsigned char)out[0]);
}

static int connect_failed(const char *where, int e, const kx_error *err) {
  char reason[sizeof err->message];
  const char *what = "is kimodo-exportd running?";
  if (e == ENOENT)
    snprintf(reason, sizeof reason, "no such file");
  else if (e == ENOTSOCK)
    snprintf(reason, sizeof reason, "not a socket"), what = "is that the daemon's --unix path?";
  else
    reason_of(err->message, reason, sizeof reason);
  if (e == EACCES || strstr(err->message, strerror(EACCES)) != NULL)
    what = "check the socket's permissions (its group, --unix-mode)";
  else if (strncmp(err->message, "tls ", 4) == 0 && strstr(err->message, "certificate") != NULL)
    what = "check --tls-ca (the CA that signed the daemon's certificate) and the host name";
  else if (strncmp(err->message, "tls ", 4) == 0)
    what = "is the daemon listening with TLS (--tls-cert) there?";
  else if (strstr(err->message, "TLS module") != NULL)
    what = "kimodo-export-tls.so belongs beside the S3 module (LIBDIR/kimodo-export)";
  else if (strstr(err->message, "timed out") != NULL)
    what = "is the daemon reachable and not stopped?";
  fprintf(stderr, "kimodo-export: cannot connect to %s: %s — %s\n", where, reason, what);
  return -1;
}

int kx_cli_connect(const char *socket_path, const char *tcp, const kx_client_tls *tls,
                   const char *token_file, int timeout_ms, kx_client **c) {
  *c = NULL;
  kx_error err;
  kx_error_clear(&err);
  char tok[KX_TOKEN_MAX];
  /* a bad token file is a local error that needs no daemon, read by the daemon's own rule */
  if (token_file != NULL && kx_token_read_file(token_file, tok, &err) < 0) {
    kx_cli_local_error(&err);
    return -1;
  }
  if (socket_path != NULL) {
    struct stat st;
    if (stat(socket_path, &st) < 0 && errno == ENOENT)
      return connect_failed(socket_path, ENOENT, &err);
    if (stat(socket_path, &st) == 0 && !S_ISSOCK(st.st_mode))
      return connect_failed(socket_path, ENOTSOCK, &err);
    if (kx_client_connect_unix(socket_path, timeout_ms, c, &err) < 0)
      return connect_failed(socket_path, 0, &err);
  } else if (tls != NULL ? kx_client_connect_tls_addr(tcp, tls, timeout_ms, c, &err) < 0
                         : kx_client_connect_tcp_addr(tcp, timeout_ms, c, &err) < 0) {
    if (strncmp(err.message, "tls-", 4) == 0) { /* --tls-ca, --tls-cert, --tls-key: ours */
      kx_cli_local_error(&err);
      return -1;
    }
    return connect_failed(tcp, 0, &err);
  }
  if (token_file != NULL && kx_client_set_token(*c, tok, &err) < 0) {
    kx_client_close(*c);
    *c = NULL;
    kx_cli_local_error(&err);
    return -1;
  }
  return 0;
}

/* ---- the man page ---------------------------------------------------------- */

/* Text as roff: a leading '.' or '\'' escaped, backslashes doubled. */
static void roff_line(FILE *out, const char *s, size_t n) {
  if (n > 0 && (s[0] == '.' || s[0] == '\''))
    fputs("\\&", out);
  for (size_t i = 0; i < n; i++) {
    if (s[i] == '\\')
      fputs("\\e", out);
    else if (s[i] == '-')
      fputs("\\-", out);
    else
      fputc(s[i], out);
  }
  fputc('\n', out);
}

/* A --help text as it is printed, in a no-fill block. */
static void verbatim(FILE *out, const char *text) {
  fputs(".nf\n", out);
  for (const char *p = text; *p != '\0';) {
    const char *nl = strchr(p, '\n');
    size_t n = nl != NULL ? (size_t)(nl - p) : strlen(p);
    roff_line(out, p, n);
    p += n + (nl != NULL);
  }
  fputs(".fi\n", out);
}

void kx_cli_man(FILE *out, const char *usage_main, const char *const *titles,
                const char *const *texts, int n, const char *usage_conn) {
  fprintf(out, ".TH KIMODO-EXPORT 1 \"\" \"kimodo-export %s\" \"User Commands\"\n", KXP_VERSION);
  fputs(
      ".SH NAME\nkimodo-export \\- push Kimodo motions to kimodo-exportd, convert them "
      "without it, ping it, read its stats\n.SH SYNOPSIS\n.B kimodo-export\n.I COMMAND\n[\\fIOPTIONS\\fR]\n"
      ".SH DESCRIPTION\n",
      out);
  verbatim(out, usage_main);
  for (int i = 0; i < n; i++) {
    fprintf(out, ".SH %s\n", titles[i]);
    verbatim(out, texts[i]);
  }
  fputs(".SH CONNECTION\n", out);
  verbatim(out, usage_conn);
  fputs(".SH ENVIRONMENT\n.TP\n.B " KX_CLI_ENV_SOCKET "\nthe daemon's address when "
        "neither \\-\\-socket nor \\-\\-tcp is given: a Unix socket path, unix:PATH, "
        "tcp:HOST:PORT or tls:HOST:PORT (TLS, as \\-\\-tls)\n"
        ".SH FILES\n.TP\n.B " KX_CLI_LOCAL_SOCKET "\nused when it exists and " KX_CLI_ENV_SOCKET
        " is not set\n.TP\n.B " KX_CLI_UNIT_SOCKET "\nthe systemd unit's "
        "socket, used otherwise\n"
        ".SH EXIT STATUS\n.TP\n.B 0\nsuccess\n.TP\n.B 1\na local failure: usage, an "
        "unreadable file or token file, cannot connect, the connection lost, a timeout "
        "(printed as \\fBkimodo-export: MESSAGE\\fR)\n.TP\n.B 2\nthe daemon answered with an "
        "error (printed as \\fBerror: CODE: MESSAGE\\fR); for convert and push \\-\\-each, a "
        "file failed (named with its error)\n"
        ".SH SEE ALSO\n.BR kimodo-exportd (8)\n",
        out);
}
