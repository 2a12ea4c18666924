/* S3 requests over libcurl; see s3_http.h. */
#include "store/s3_http.h"

#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <time.h>

#include "store/s3_sign.h"

static pthread_once_t global_once = PTHREAD_ONCE_INIT;
static void global_init(void) { curl_global_init(CURL_GLOBAL_DEFAULT); }
void kx_s3_http_init(void) { pthread_once(&global_once, global_init); }

CURL *kx_s3_handle_new(void) {
  kx_s3_http_init();
  return curl_easy_init();
}

long long kx_s3_now_ms(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (long long)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

void kx_s3_response_free(kx_s3_response *resp) {
  free(resp->body);
  memset(resp, 0, sizeof *resp);
}

static size_t on_body(char *p, size_t size, size_t n, void *ud) {
  kx_s3_response *r = ud;
  size_t len = size * n;
  /* an error's body is read whole: it names the error */
  if (r->max_body > 0 && r->seen_status / 100 == 2 && r->len + len > r->max_body) {
    r->too_large = 1;
    return 0; /* curl stops the transfer */
  }
  if (r->len + len + 1 > r->cap) {
    size_t cap = (r->len + len + 1) * 2;
    if (r->max_body > 0 && cap > r->max_body + 1 && r->len + len + 1 <= r->max_body + 1)
      cap = (size_t)r->max_body + 1; /* a bounded body never takes more */
    char *b = realloc(r->body, cap);
    if (b == NULL)
      return 0; /* curl fails the transfer: an io_error */
    r->body = b;
    r->cap = cap;
  }
  memcpy(r->body + r->len, p, len);
  r->len += len;
  r->body[r->len] = 0;
  return len;
}

/* The date of a "Name: value" header line p[0, len) when it is `name`, else -2. */
static long long header_date(const char *p, size_t len, const char *name) {
  size_t n = strlen(name);
  if (len <= n || strncasecmp(p, name, n) != 0 || len - n > 127)
    return -2;
  char v[128];
  memcpy(v, p + n, len - n);
  v[len - n] = 0;
  time_t t = curl_getdate(v, NULL);
  return t < 0 ? -1 : (long long)t;
}

static size_t on_header(char *p, size_t size, size_t n, void *ud) {
  kx_s3_response *r = ud;
  size_t len = size * n;
  long long t;
  if ((t = header_date(p, len, "Date:")) != -2)
    r->date = t;
  if ((t = header_date(p, len, "Last-Modified:")) != -2)
    r->last_modified = t;
  if (len > 9 && strncmp(p, "HTTP/", 5) == 0) { /* a status line (one per answer, 100 too) */
    const char *sp = memchr(p, ' ', len);
    r->seen_status = sp && (size_t)(sp - p) + 4 <= len ? strtol(sp + 1, NULL, 10) : 0;
  }
  if (r->max_body > 0 && r->seen_status / 100 == 2 && len > 15 &&
      strncasecmp(p, "Content-Length:", 15) == 0 &&
      strtoull(p + 15, NULL, 10) > r->max_body) { /* refused before the body comes */
    r->too_large = 1;
    return 0;
  }
  if (len > 5 && strncasecmp(p, "ETag:", 5) == 0) {
    size_t i = 5, e = len;
    while (i < e && (p[i] == ' ' || p[i] == '\t')) i++;
    while (e > i && (p[e - 1] == '\r' || p[e - 1] == '\n' || p[e - 1] == ' ')) e--;
    if (e - i < sizeof r->etag) {
      memcpy(r->etag, p + i, e - i);
      r->etag[e - i] = 0;
    }
  }
  return len;
}

/* The request's URL: path-style or virtual-hosted, the key encoded as SigV4 signs it. */
static int build_url(const kx_s3_config *cfg, const kx_s3_request *r, char *url, size_t cap) {
  char key[3 * KX_S3_KEY_MAX + 1] = "";
  if (r->key != NULL && kx_s3_uri_encode(r->key, 1, key, sizeof key) < 0)
    return -1;
  const char *q = r->query != NULL && *r->query ? r->query : NULL;
  int n;
  if (cfg->path_style) {
    n = snprintf(url, cap, "%s/%s%s%s%s%s", cfg->endpoint, cfg->bucket, r->key ? "/" : "", key,
                 q ? "?" : "", q ? q : "");
  } else {
    const char *host = strstr(cfg->endpoint, "://") + 3;
    n = snprintf(url, cap, "%.*s%s.%s/%s%s%s", (int)(host - cfg->endpoint), cfg->endpoint,
                 cfg->bucket, host, key, q ? "?" : "", q ? q : "");
  }
  return n < 0 || (size_t)n >= cap ? -1 : 0;
}

static int retryable_status(long s) {
  return s == 500 || s == 502 || s == 503 || s == 504 || s == 429;
}

/* Sleeps before the next attempt, never past the deadline (0: none). */
static void backoff(int attempt, long long deadline_ms) {
  static __thread unsigned seed;
  if (seed == 0)
    seed = (unsigned)time(NULL) ^ (unsigned)(size_t)&seed;
  long ms = 50L << (2 * attempt); /* 50, 200, 800 ms ... */
  ms += rand_r(&seed) % (ms / 2 + 1);
  long long left = deadline_ms > 0 ? deadline_ms - kx_s3_now_ms() : ms;
  if (left < ms)
    ms = left > 0 ? (long)left : 0;
  struct timespec ts = {ms / 1000, (ms % 1000) * 1000000L};
  nanosleep(&ts, NULL);
}

static CURLcode send_once(CURL *h, const kx_s3_config *cfg, const kx_s3_credentials *cred,
                          const kx_s3_request *r, const char *url, struct curl_slist *hdrs,
                          long left_ms, kx_s3_response *resp) {
  char sigv4[96];
  snprintf(sigv4, sizeof sigv4, "aws:amz:%s:s3", cfg->region);
  curl_easy_reset(h); /* keeps the connection cache */
  curl_easy_setopt(h, CURLOPT_URL, url);
  curl_easy_setopt(h, CURLOPT_NOSIGNAL, 1L);
  curl_easy_setopt(h, CURLOPT_AWS_SIGV4, sigv4);
  curl_easy_setopt(h, CURLOPT_USERNAME, cred->access_key);
  curl_easy_setopt(h, CURLOPT_PASSWORD, cred->secret_key);
  curl_easy_setopt(h, CURLOPT_HTTPHEADER, hdrs);
  curl_easy_setopt(h, CURLOPT_CONNECTTIMEOUT_MS,
                   left_ms > 0 && left_ms < cfg->connect_timeout_ms ? left_ms
                                                                    : cfg->connect_timeout_ms);
  if (left_ms > 0) /* the whole attempt, connection and answer included */
    curl_easy_setopt(h, CURLOPT_TIMEOUT_MS, left_ms);
  curl_easy_setopt(h, CURLOPT_LOW_SPEED_LIMIT, 1L);
  curl_easy_setopt(h, CURLOPT_LOW_SPEED_TIME, cfg->stall_timeout_s);
  curl_easy_setopt(h, CURLOPT_SSL_VERIFYPEER, cfg->verify_tls ? 1L : 0L);
  curl_easy_setopt(h, CURLOPT_SSL_VERIFYHOST, cfg->verify_tls ? 2L : 0L);
  curl_easy_setopt(h, CURLOPT_WRITEFUNCTION, on_body);
  curl_easy_setopt(h, CURLOPT_WRITEDATA, resp);
  curl_easy_setopt(h, CURLOPT_HEADERFUNCTION, on_header);
  curl_easy_setopt(h, CURLOPT_HEADERDATA, resp);
  if (strcmp(r->method, "HEAD") == 0) {
    curl_easy_setopt(h, CURLOPT_NOBODY, 1L);
  } else if (strcmp(r->method, "GET") != 0) {
    curl_easy_setopt(h, CURLOPT_CUSTOMREQUEST, r->method);
    if (strcmp(r->method, "DELETE") != 0) { /* a body of known length, never chunked */
      curl_easy_setopt(h, CURLOPT_POSTFIELDSIZE_LARGE, (curl_off_t)r->body_len);
      curl_easy_setopt(h, CURLOPT_POSTFIELDS, r->body_len ? (const char *)r->body : "");
    }
  }
  return curl_easy_perform(h);
}

int kx_s3_http(CURL *h, const kx_s3_config *cfg, const kx_s3_credentials *cred,
               const kx_s3_request *r, kx_s3_response *resp, kx_error *err) {
  memset(resp, 0, sizeof *resp);
  char url[4 * KX_S3_KEY_MAX + 1024];
  if (build_url(cfg, r, url, sizeof url) < 0)
    return kx_fail(err, KX_E_BAD_PATH, "S3: the key for '%s' is too long", kx_quote(r->key).s);
  char sha[65], h_sha[96], h_token[2100];
  kx_s3_sha256_hex(r->body_len ? r->body : "", r->body_len, sha);
  snprintf(h_sha, sizeof h_sha, "x-amz-content-sha256: %s", sha);
  struct curl_slist *hdrs = NULL, *p;
  /* only headers we send: curl 7.88 signs a removed one ("Expect:") as empty, and S3 then
   * answers 403 SignatureDoesNotMatch */
  int ok = (p = curl_slist_append(hdrs, h_sha)) != NULL && (hdrs = p);
  if (ok && cred->session_token[0]) {
    snprintf(h_token, sizeof h_token, "x-amz-security-token: %s", cred->session_token);
    ok = (p = curl_slist_append(hdrs, h_token)) != NULL && (hdrs = p);
  }
  if (ok && r->header != NULL)
    ok = (p = curl_slist_append(hdrs, r->header)) != NULL && (hdrs = p);
  if (!ok) {
    curl_slist_free_all(hdrs);
    return kx_fail(err, KX_E_INTERNAL, "S3: out of memory for the request's headers");
  }
  CURLcode cc = CURLE_OK;
  int late = 0; /* the deadline came before an answer */
  for (int attempt = 0;; attempt++) {
    resp->len = 0;
    resp->status = 0;
    resp->etag[0] = 0;
    resp->date = resp->last_modified = -1;
    resp->attempts = attempt + 1;
    resp->max_body = r->max_body;
    resp->seen_status = 0;
    resp->too_large = 0;
    long long left = r->deadline_ms > 0 ? r->deadline_ms - kx_s3_now_ms() : 0;
    if (r->deadline_ms > 0 && left < 1) {
      cc = CURLE_OPERATION_TIMEDOUT;
      late = 1;
      resp->attempts = attempt;
      break;
    }
    cc = send_once(h, cfg, cred, r, url, hdrs, (long)left, resp);
    if (cc == CURLE_OK)
      curl_easy_getinfo(h, CURLINFO_RESPONSE_CODE, &resp->status);
    late = r->deadline_ms > 0 && kx_s3_now_ms() >= r->deadline_ms;
    int again = (cc != CURLE_OK && !resp->too_large) || retryable_status(resp->status);
    if (!again || attempt >= cfg->retries || late)
      break;
    backoff(attempt, r->deadline_ms);
  }
  curl_slist_free_all(hdrs);
  if (resp->too_large)
    return kx_fail(err, KX_E_TOO_LARGE, "S3: %s s3://%s/%s: over %llu bytes", r->method,
                   cfg->bucket, r->key ? r->key : "", (unsigned long long)r->max_body);
  if (cc != CURLE_OK && late)
    return kx_fail(err, KX_E_IO_ERROR,
                   "S3: %s s3://%s/%s: no answer from the S3 server in time (%s, after %d "
                   "attempt(s); s3-timeout bounds an export's S3 requests)",
                   r->method, cfg->bucket, r->key ? r->key : "", curl_easy_strerror(cc),
                   resp->attempts);
  if (cc != CURLE_OK)
    return kx_fail(err, KX_E_IO_ERROR, "S3: %s s3://%s/%s: %s (after %d attempts)", r->method,
                   cfg->bucket, r->key ? r->key : "", curl_easy_strerror(cc), resp->attempts);
  return 0;
}

int kx_s3_status(const kx_s3_config *cfg, const kx_s3_request *r, const kx_s3_response *resp,
                 kx_error *err) {
  if (resp->status >= 200 && resp->status < 300)
    return 0;
  char code[64] = "", msg[160] = "";
  if (resp->len > 0) {
    kx_s3_xml_text(resp->body, resp->len, "Code", code, sizeof code);
    kx_s3_xml_text(resp->body, resp->len, "Message", msg, sizeof msg);
  }
  kx_code c = resp->status == 401 || resp->status == 403 ? KX_E_UNAUTHORIZED
              : resp->status == 412                      ? KX_E_EXISTS
                                                         : KX_E_IO_ERROR;
  return kx_fail(err, c, "S3: %s s3://%s/%s: HTTP %ld%s%s%s%s", r->method, cfg->bucket,
                 r->key ? r->key : "", resp->status, code[0] ? " " : "", kx_quote(code).s,
                 msg[0] ? ": " : "", msg[0] ? kx_quote(msg).s : "");
}
