/* The S3 store's settings and credentials; see s3_config.h. */
#include "store/s3_config.h"

#include <ctype.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "common/file.h"

int kx_s3_is_uri(const char *root) { return root != NULL && strncmp(root, "s3://", 5) == 0; }

/* AWS's rules for new buckets: 3-63 of [a-z0-9.-], a letter or digit at both ends. */
static int bucket_ok(const char *b, size_t n) {
  if (n < 3 || n > 63)
    return 0;
  for (size_t i = 0; i < n; i++)
    if (!(islower((unsigned char)b[i]) || isdigit((unsigned char)b[i]) || b[i] == '.' ||
          b[i] == '-'))
      return 0;
  return isalnum((unsigned char)b[0]) && isalnum((unsigned char)b[n - 1]);
}

static int parse_root(kx_s3_config *cfg, const char *root, kx_error *err) {
  if (!kx_s3_is_uri(root))
    return kx_fail(err, KX_E_BAD_REQUEST, "root: '%s' is not s3://BUCKET[/PREFIX]",
                   kx_quote(root).s);
  const char *b = root + 5, *slash = strchr(b, '/');
  size_t bn = slash ? (size_t)(slash - b) : strlen(b);
  if (!bucket_ok(b, bn))
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "root: bucket '%.*s' is not a bucket name (3-63 of a-z 0-9 . -, a letter "
                   "or digit at both ends)",
                   (int)(bn > 63 ? 63 : bn), b);
  memcpy(cfg->bucket, b, bn);
  cfg->bucket[bn] = 0;
  const char *p = slash ? slash : "";
  while (*p == '/') p++;
  size_t pn = strlen(p);
  for (size_t i = 0; i < pn; i++)
    if ((unsigned char)p[i] < 0x20 || p[i] == 0x7f || p[i] == '\\')
      return kx_fail(err, KX_E_BAD_REQUEST, "root: the prefix holds a control character or '\\'");
  if (strstr(p, "//") != NULL || strcmp(p, "..") == 0 || strncmp(p, "../", 3) == 0 ||
      strstr(p, "/../") != NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "root: the prefix '%s' has an empty or '..' segment",
                   kx_quote(p).s);
  int trail = pn > 0 && p[pn - 1] != '/';
  if (pn + (size_t)trail >= sizeof cfg->prefix - 256)
    return kx_fail(err, KX_E_BAD_REQUEST, "root: the prefix is longer than %zu bytes",
                   sizeof cfg->prefix - 256);
  snprintf(cfg->prefix, sizeof cfg->prefix, "%s%s", p, trail ? "/" : "");
  return 0;
}

int kx_s3_config_init(kx_s3_config *cfg, const char *root, const char *endpoint, const char *region,
                      kx_error *err) {
  memset(cfg, 0, sizeof *cfg);
  if (parse_root(cfg, root, err) < 0)
    return -1;
  if (region == NULL || !*region)
    region = "us-east-1";
  if (strlen(region) >= sizeof cfg->region ||
      strspn(region, "abcdefghijklmnopqrstuvwxyz0123456789-") != strlen(region))
    return kx_fail(err, KX_E_BAD_REQUEST, "s3-region: '%s' is not a region name",
                   kx_quote(region).s);
  strcpy(cfg->region, region);
  if (endpoint == NULL || !*endpoint) {
    snprintf(cfg->endpoint, sizeof cfg->endpoint, "https://s3.%s.amazonaws.com", region);
    cfg->path_style = 0;
  } else {
    size_t n = strlen(endpoint);
    while (n > 0 && endpoint[n - 1] == '/') n--;
    int http = strncmp(endpoint, "http://", 7) == 0, https = strncmp(endpoint, "https://", 8) == 0;
    const char *host = endpoint + (http ? 7 : 8);
    if ((!http && !https) || n >= sizeof cfg->endpoint || (size_t)(host - endpoint) >= n ||
        memchr(host, '/', n - (size_t)(host - endpoint)) != NULL)
      return kx_fail(err, KX_E_BAD_REQUEST, "s3-endpoint: '%s' is not http(s)://HOST[:PORT]",
                     kx_quote(endpoint).s);
    memcpy(cfg->endpoint, endpoint, n);
    cfg->endpoint[n] = 0;
    cfg->path_style = 1;
  }
  cfg->verify_tls = 1;
  cfg->connect_timeout_ms = 5000;
  cfg->stall_timeout_s = 15;
  cfg->retries = 3;
  cfg->timeout_ms = KX_S3_DEFAULT_TIMEOUT_MS;
  return 0;
}

long kx_s3_undo_ms(const kx_s3_config *cfg) {
  if (cfg->timeout_ms <= 0)
    return 5000;
  long q = cfg->timeout_ms / 4;
  return q < 5000 ? (q > 0 ? q : 1) : 5000;
}

static char *trim(char *s) {
  while (isspace((unsigned char)*s)) s++;
  size_t n = strlen(s);
  while (n > 0 && isspace((unsigned char)s[n - 1])) s[--n] = 0;
  return s;
}

static int put(char *dst, size_t cap, const char *v, const char *file, int line, kx_error *err) {
  if (strlen(v) >= cap)
    return kx_fail(err, KX_E_BAD_REQUEST, "s3-credentials-file: %s line %d: the value is too long",
                   file, line);
  strcpy(dst, v);
  return 0;
}

/* Largest credentials file read: a few profiles */
#define CREDENTIALS_MAX (64 << 10)

int kx_s3_credentials_read(const char *file, const char *profile, kx_s3_credentials *out,
                           kx_error *err) {
  memset(out, 0, sizeof *out);
  /* an operator's file: a regular file, read without blocking, bounded */
  int fd = kx_file_open_regular(file, "s3-credentials-file", err);
  if (fd < 0)
    return -1;
  char *text = malloc(CREDENTIALS_MAX + 1);
  ssize_t len = text ? kx_file_read_upto(fd, text, CREDENTIALS_MAX + 1, 0) : -1;
  int read_errno = errno;
  close(fd);
  if (len < 0 || len > CREDENTIALS_MAX) {
    free(text);
    if (len > CREDENTIALS_MAX)
      return kx_fail(err, KX_E_BAD_REQUEST, "s3-credentials-file: %s: over %d bytes", file,
                     CREDENTIALS_MAX);
    return kx_fail(err, KX_E_IO_ERROR, "s3-credentials-file: %s: %s", file,
                   text ? strerror(read_errno) : "out of memory");
  }
  text[len] = '\0';
  int line = 0, in = 0, found = 0, rc = 0;
  for (char *next = text, *buf; rc == 0 && next != NULL;) {
    buf = next;
    next = strchr(buf, '\n');
    if (next != NULL)
      *next++ = '\0';
    else if (*buf == '\0')
      break;
    line++;
    char *s = trim(buf);
    if (!*s || *s == '#' || *s == ';')
      continue;
    if (*s == '[') {
      char *end = strchr(s, ']');
      if (end == NULL) {
        rc = kx_fail(err, KX_E_BAD_REQUEST, "s3-credentials-file: %s line %d: '[' without ']'",
                     file, line);
        break;
      }
      *end = 0;
      char *name = trim(s + 1);
      if (strncmp(name, "profile ", 8) == 0)
        name = trim(name + 8); /* the config file's form */
      in = strcmp(name, profile) == 0;
      found |= in;
      continue;
    }
    char *eq = strchr(s, '=');
    if (eq == NULL) {
      rc = kx_fail(err, KX_E_BAD_REQUEST, "s3-credentials-file: %s line %d: not KEY = VALUE", file,
                   line);
      break;
    }
    if (!in)
      continue;
    *eq = 0;
    char *k = trim(s), *v = trim(eq + 1);
    if (strcmp(k, "aws_access_key_id") == 0)
      rc = put(out->access_key, sizeof out->access_key, v, file, line, err);
    else if (strcmp(k, "aws_secret_access_key") == 0)
      rc = put(out->secret_key, sizeof out->secret_key, v, file, line, err);
    else if (strcmp(k, "aws_session_token") == 0)
      rc = put(out->session_token, sizeof out->session_token, v, file, line, err);
  }
  explicit_bzero(text, (size_t)len); /* the secrets' copy */
  free(text);
  if (rc == 0 && !found)
    rc = kx_fail(err, KX_E_BAD_REQUEST, "s3-credentials-file: %s has no [%s] profile", file,
                 kx_quote(profile).s);
  else if (rc == 0 && (!out->access_key[0] || !out->secret_key[0]))
    rc = kx_fail(err, KX_E_BAD_REQUEST,
                 "s3-credentials-file: %s [%s] lacks aws_access_key_id or aws_secret_access_key",
                 file, kx_quote(profile).s);
  if (rc < 0)
    memset(out, 0, sizeof *out);
  return rc;
}

int kx_s3_credentials_load(const char *file, kx_s3_credentials *out, kx_error *err) {
  const char *profile = getenv("AWS_PROFILE");
  if (profile == NULL || !*profile)
    profile = "default";
  if (file != NULL && *file)
    return kx_s3_credentials_read(file, profile, out, err);
  const char *id = getenv("AWS_ACCESS_KEY_ID"), *secret = getenv("AWS_SECRET_ACCESS_KEY");
  if (id != NULL && *id && secret != NULL && *secret) {
    memset(out, 0, sizeof *out);
    const char *token = getenv("AWS_SESSION_TOKEN");
    if (put(out->access_key, sizeof out->access_key, id, "$AWS_ACCESS_KEY_ID", 1, err) < 0 ||
        put(out->secret_key, sizeof out->secret_key, secret, "$AWS_SECRET_ACCESS_KEY", 1, err) <
            0 ||
        (token && put(out->session_token, sizeof out->session_token, token, "$AWS_SESSION_TOKEN", 1,
                      err) < 0))
      return -1;
    return 0;
  }
  char path[1024];
  const char *shared = getenv("AWS_SHARED_CREDENTIALS_FILE"), *home = getenv("HOME");
  if (shared != NULL && *shared)
    snprintf(path, sizeof path, "%s", shared);
  else if (home != NULL && *home)
    snprintf(path, sizeof path, "%s/.aws/credentials", home);
  else
    return kx_fail(err, KX_E_UNAUTHORIZED,
                   "S3: no credentials (set AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY, or give "
                   "--s3-credentials-file)");
  return kx_s3_credentials_read(path, profile, out, err);
}
