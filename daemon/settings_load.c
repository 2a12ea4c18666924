/* Where a configuration comes from: the command line, the --config file and the token
 * file (kx_config_load), and what a SIGHUP reload takes over (kx_config_apply). See
 * options.h. */
#include "settings_table.h"

#include <errno.h>
#include <getopt.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "common/file.h"
#include "log.h"
#include "tls.h"
#include "token.h"

#define VAL_ACTION 1000 /* getopt values: a setting is 256 + its index */

/* ---- the command line ---------------------------------------------------- */

int kx_cmdline_parse(kx_cmdline *cl, int argc, char **argv) {
  memset(cl, 0, sizeof *cl);
  struct option opts[KX_N_SETTINGS + KX_N_ACTIONS + 1];
  for (int i = 0; i < KX_N_SETTINGS; i++)
    opts[i] = (struct option){kx_settings[i].name,
                              kx_settings[i].kind == K_BOOL ? optional_argument : required_argument,
                              NULL, 256 + i};
  for (int i = 0; i < KX_N_ACTIONS; i++)
    opts[KX_N_SETTINGS + i] = (struct option){kx_actions[i].name,
                                              kx_actions[i].arg ? required_argument : no_argument,
                                              NULL, VAL_ACTION + i};
  opts[KX_N_SETTINGS + KX_N_ACTIONS] = (struct option){NULL, 0, NULL, 0};
  cl->set = calloc((size_t)argc + 1, sizeof *cl->set);
  if (cl->set == NULL) {
    kx_log_err("out of memory");
    return -1;
  }
  kx_config scratch; /* each value is checked as it comes, so errors follow argv's order */
  kx_config_defaults(&scratch);
  opterr = 0;
  int c;
  while ((c = getopt_long(argc, argv, "", opts, NULL)) != -1) {
    if (c >= 256 && c < 256 + KX_N_SETTINGS) {
      const kx_setting *o = &kx_settings[c - 256];
      const char *v = optarg != NULL ? optarg : "yes"; /* a bare yes/no flag means yes */
      if (kx_settings_parse(o, v, &scratch) < 0) {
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
    case VAL_ACTION + KX_A_CONFIG:
      if (*optarg == '\0') {
        kx_log_err("--config: empty path");
        kx_cmdline_free(cl);
        return -1;
      }
      cl->config_path = optarg;
      continue;
    case VAL_ACTION + KX_A_CHECK_CONFIG:
      cl->check_config = 1;
      continue;
    case VAL_ACTION + KX_A_HELP:
    case VAL_ACTION + KX_A_MAN:
      kx_settings_help(stdout, c == VAL_ACTION + KX_A_MAN);
      kx_cmdline_free(cl);
      return 1;
    case VAL_ACTION + KX_A_VERSION:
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
  while (*s == ' ' || *s == '\t') s++;
  size_t n = strlen(s);
  while (n > 0 && (s[n - 1] == ' ' || s[n - 1] == '\t' || s[n - 1] == '\r' || s[n - 1] == '\n'))
    s[--n] = '\0';
  return s;
}

static int find_option(const char *name) {
  for (int i = 0; i < KX_N_SETTINGS; i++)
    if (strcmp(kx_settings[i].name, name) == 0)
      return i;
  return -1;
}

/* One line: 0 (applied or a comment) or -1 with err naming FILE:LINE. line_of[i] is the line
 * that set kx_settings[i] (0: none yet). */
static int file_line(const char *path, int lineno, char *line, kx_config *cfg, kx_strs **strs,
                     int *line_of, kx_error *err) {
  char *s = trim(line);
  if (*s == '\0' || *s == '#')
    return 0;
  char *eq = strchr(s, '=');
  if (eq == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s:%d: expected key = value, got '%.100s'", path, lineno,
                   s);
  *eq = '\0';
  char *key = trim(s), *value = trim(eq + 1);
  if (*key == '\0')
    return kx_fail(err, KX_E_BAD_REQUEST, "%s:%d: no key before '='", path, lineno);
  int i = find_option(key);
  if (i < 0) {
    if (strncmp(key, "--", 2) == 0 && find_option(key + 2) >= 0)
      return kx_fail(err, KX_E_BAD_REQUEST,
                     "%s:%d: %.100s: write the key without the "
                     "leading --",
                     path, lineno, key);
    for (int a = 0; a < KX_N_ACTIONS; a++)
      if (strcmp(kx_actions[a].name, key) == 0)
        return kx_fail(err, KX_E_BAD_REQUEST,
                       "%s:%d: %s: only a command-line flag, not a "
                       "config-file key",
                       path, lineno, key);
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "%s:%d: unknown key '%.100s' (see kimodo-exportd "
                   "--help)",
                   path, lineno, key);
  }
  const kx_setting *o = &kx_settings[i];
  if (line_of[i] != 0)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s:%d: %s: already set on line %d", path, lineno,
                   o->name, line_of[i]);
  const char *v = kx_strs_dup(strs, value);
  if (v == NULL)
    return kx_fail(err, KX_E_INTERNAL, "%s:%d: out of memory", path, lineno);
  if (kx_settings_parse(o, v, cfg) < 0)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s:%d: %s = %.100s: %s", path, lineno, o->name, value,
                   o->expect);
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
  int line_of[KX_N_SETTINGS] = {0}; /* > 0: the file's line; -1: a flag */
  kx_config_defaults(cfg);
  cfg->config_path = cl->config_path;
  *strs = NULL;
  if (cl->config_path != NULL && load_file(cl->config_path, cfg, strs, line_of, err) < 0)
    return -1;
  for (int i = 0; i < cl->n; i++) {
    const kx_setting *o = &kx_settings[cl->set[i].opt];
    if (kx_settings_parse(o, cl->set[i].value, cfg) < 0) /* checked by kx_cmdline_parse */
      return kx_fail(err, KX_E_BAD_REQUEST, "--%s %s: %s", o->name, cl->set[i].value, o->expect);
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
  return kx_tls_check_settings(cfg, err); /* the files themselves: kx_tls_ctx_new */
}

/* ---- SIGHUP -------------------------------------------------------------- */

int kx_config_apply(kx_config *cur, kx_strs **cur_strs, const kx_config *next,
                    kx_strs **next_strs) {
  int changed = 0;
  char was[PATH_MAX + 32], now[PATH_MAX + 32];
  for (int i = 0; i < KX_N_SETTINGS; i++) {
    const kx_setting *o = &kx_settings[i];
    int token = o->kind == K_TOKEN;
    /* the same file may hold a new token */
    int same = kx_settings_same(o, cur, next) &&
               (!token || !next->has_token || strcmp(cur->token, next->token) == 0);
    if (same)
      continue;
    kx_settings_format(was, sizeof was, o, cur);
    kx_settings_format(now, sizeof now, o, next);
    int presence = (o->flags & KX_SETTING_KEEP_PRESENCE) &&
                   (*(const char *const *)kx_settings_cfield(cur, o) == NULL) !=
                       (*(const char *const *)kx_settings_cfield(next, o) == NULL);
    if (!(o->flags & KX_SETTING_LIVE) || presence ||
        (token && cur->has_token && !next->has_token)) {
      kx_log_warn("reload: %s changed from '%s' to '%s': needs a restart; keeping '%s'", o->name,
                  was, now, was);
      continue;
    }
    memcpy(kx_settings_field(cur, o), kx_settings_cfield(next, o),
           o->kind == K_SIZE32        ? sizeof(uint32_t)
           : o->kind == K_SIZE        ? sizeof(uint64_t)
           : o->kind == K_SECONDS     ? sizeof(double)
           : kx_settings_is_string(o) ? sizeof(const char *)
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
  for (int i = 0; i < KX_N_SETTINGS; i++) {
    const kx_setting *o = &kx_settings[i];
    const char **f = kx_settings_field(cur, o);
    if (!kx_settings_is_string(o) || *f == NULL ||
        *f == *(const char *const *)kx_settings_cfield(next, o))
      continue;
    const char *copy = kx_strs_dup(next_strs, *f);
    if (copy == NULL) { /* out of memory: keep both lists */
      kx_strs **tail = next_strs;
      while (*tail != NULL) tail = &(*tail)->next;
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
