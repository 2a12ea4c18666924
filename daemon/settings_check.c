/* --check-config: what kx_config_load cannot see, checked without binding or creating
 * anything, and the settings printed as a config file. See options.h. */
#include "settings_table.h"
#include "root.h"

#include <errno.h>
#include <limits.h>
#include <netdb.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include "log.h"
#include "server.h" /* kx_server_resolve_tcp */
#include "tls.h"

static int writable_dir(const char *path, const char *what, kx_error *err) {
  struct stat st;
  if (stat(path, &st) < 0)
    return kx_fail(err, KX_E_IO_ERROR, "%s: %s", what, strerror(errno));
  if (!S_ISDIR(st.st_mode))
    return kx_fail(err, KX_E_IO_ERROR, "%s: %s is not a folder", what, path);
  if (access(path, W_OK | X_OK) < 0)
    return kx_fail(err, KX_E_IO_ERROR, "%s: %s is not writable: %s", what, path, strerror(errno));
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
    if (stat(buf, &st) == 0 || errno != ENOENT || strcmp(buf, ".") == 0 || strcmp(buf, "/") == 0)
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
                "once it does (systemd's RuntimeDirectory= creates it)",
                path, dir);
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
  if (kx_s3_is_uri(cfg->root) ? kx_root_check_s3(cfg, err) < 0 : check_root(cfg->root, err) < 0)
    return -1;
  if (cfg->metrics != NULL) {
    struct addrinfo *res;
    if (kx_metrics_http_resolve(cfg, &res, err) < 0)
      return -1;
    freeaddrinfo(res);
  }
  void *tls = NULL; /* the certificate, key and CA load as the daemon loads them */
  if (kx_tls_ctx_new(cfg, &tls, err) < 0)
    return -1;
  kx_tls_ctx_free(tls);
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
  for (int i = 0; i < KX_N_SETTINGS; i++) {
    kx_settings_format(v, sizeof v, &kx_settings[i], cfg);
    fprintf(out, "%s =%s%s\n", kx_settings[i].name, v[0] != '\0' ? " " : "", v);
  }
}
