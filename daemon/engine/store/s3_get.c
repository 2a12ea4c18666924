/* The S3 reader and its GET; see s3_read.h. */
#include "store/s3_read.h"

#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <libxml/parser.h>

struct kx_s3_reader {
  kx_s3_config cfg;
  pthread_mutex_t lock; /* the idle handles */
  int n_idle, cap_idle;
  CURL **idle;
};

int kx_s3_reader_open(const kx_s3_config *cfg, kx_s3_reader **out, kx_error *err) {
  *out = NULL;
  if (!cfg->cred.access_key[0] || !cfg->cred.secret_key[0])
    return kx_fail(err, KX_E_UNAUTHORIZED, "S3: no credentials for s3://%s", cfg->bucket);
  kx_s3_reader *r = calloc(1, sizeof *r);
  if (r == NULL)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  xmlInitParser(); /* once, before threads parse */
  kx_s3_http_init();
  r->cfg = *cfg;
  pthread_mutex_init(&r->lock, NULL);
  *out = r;
  return 0;
}

void kx_s3_reader_close(kx_s3_reader *r) {
  if (r == NULL)
    return;
  for (int i = 0; i < r->n_idle; i++) curl_easy_cleanup(r->idle[i]);
  free(r->idle);
  pthread_mutex_destroy(&r->lock);
  memset(&r->cfg.cred, 0, sizeof r->cfg.cred);
  free(r);
}

const kx_s3_config *kx_s3_reader_config(const kx_s3_reader *r) { return &r->cfg; }

static CURL *take_handle(kx_s3_reader *r) {
  CURL *h = NULL;
  pthread_mutex_lock(&r->lock);
  if (r->n_idle > 0)
    h = r->idle[--r->n_idle];
  pthread_mutex_unlock(&r->lock);
  return h ? h : kx_s3_handle_new();
}

static void give_handle(kx_s3_reader *r, CURL *h) {
  pthread_mutex_lock(&r->lock);
  if (r->n_idle == r->cap_idle) {
    int cap = r->cap_idle ? r->cap_idle * 2 : 8;
    void *p = realloc(r->idle, (size_t)cap * sizeof *r->idle);
    if (p != NULL) {
      r->idle = p;
      r->cap_idle = cap;
    }
  }
  if (r->n_idle < r->cap_idle) {
    r->idle[r->n_idle++] = h;
    h = NULL;
  }
  pthread_mutex_unlock(&r->lock);
  if (h != NULL)
    curl_easy_cleanup(h);
}

int kx_s3_reader_call(kx_s3_reader *r, const kx_s3_request *req, kx_s3_response *resp,
                      kx_error *err) {
  memset(resp, 0, sizeof *resp);
  CURL *h = take_handle(r);
  if (h == NULL)
    return kx_fail(err, KX_E_INTERNAL, "S3: curl_easy_init failed");
  int rc = kx_s3_http(h, &r->cfg, &r->cfg.cred, req, resp, err);
  give_handle(r, h);
  return rc < 0 ? -1 : kx_s3_status(&r->cfg, req, resp, err);
}

int kx_s3_get(kx_s3_reader *r, const char *key, uint64_t max, uint8_t **buf, size_t *len,
              kx_error *err) {
  *buf = NULL;
  *len = 0;
  if (max >= SIZE_MAX)
    max = SIZE_MAX - 1;
  /* max_body 0 would be no bound: with max 0, a body of 1 byte is asked for, and refused */
  kx_s3_request req = {.method = "GET", .key = key, .max_body = max ? max : 1};
  kx_s3_response resp;
  int rc = kx_s3_reader_call(r, &req, &resp, err);
  if (rc == 0 && resp.len > max)
    rc = kx_fail(err, KX_E_TOO_LARGE, "over");
  if (rc < 0 && err->code == KX_E_TOO_LARGE)
    kx_fail(err, KX_E_TOO_LARGE, "s3://%s/%s: over %llu bytes, the most it may have here",
            r->cfg.bucket, key, (unsigned long long)max);
  if (rc < 0) {
    kx_s3_response_free(&resp);
    return -1;
  }
  if (resp.body == NULL) { /* an empty object */
    resp.body = malloc(1);
    if (resp.body == NULL)
      return kx_fail(err, KX_E_INTERNAL, "s3://%s/%s: out of memory", r->cfg.bucket, key);
    resp.body[0] = 0;
  }
  *buf = (uint8_t *)resp.body; /* NUL-terminated by the body's reader */
  *len = resp.len;
  return 0;
}
