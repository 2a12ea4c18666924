/* One S3 request over libcurl: SigV4 by curl (CURLOPT_AWS_SIGV4) with the payload hash
 * we supply, a known Content-Length (S3 answers a chunked upload with 411), TLS verified
 * unless the config says otherwise, and bounded retries with backoff on 5xx, throttling
 * and lost connections. A handle keeps its connection between requests. */
#ifndef KX_S3_HTTP_H
#define KX_S3_HTTP_H

#include <curl/curl.h>
#include <stddef.h>
#include <stdint.h>

#include "common/kx_error.h"
#include "store/s3_config.h"
#include "store/s3_xml.h"

typedef struct kx_s3_request {
  const char *method; /* GET, HEAD, PUT, POST, DELETE */
  const char *key;    /* the object's key; NULL for the bucket */
  const char *query;  /* canonical (kx_s3_query); NULL for none */
  const void *body;
  size_t body_len;
  const char *header; /* one more header line, or NULL */
  /* CLOCK_MONOTONIC ms by which the request, its retries included, has its answer or
   * fails with io_error; 0: none (then each attempt only has the stall limit) */
  long long deadline_ms;
  uint64_t max_body; /* > 0: an answer's body over this many bytes fails (too_large), and is
                         not asked for again */
} kx_s3_request;

typedef struct kx_s3_response {
  long status;
  int attempts;
  char *body; /* NUL-terminated, len bytes */
  size_t len, cap;
  char etag[KX_S3_ETAG_MAX];
  long long date, last_modified; /* the Date and Last-Modified headers, Unix s; -1 none */
  uint64_t max_body;             /* the request's, for a 2xx answer's body */
  long seen_status;              /* the last status line's, as the headers come in */
  int too_large;                 /* the body went over max_body */
} kx_s3_response;

/* Now on CLOCK_MONOTONIC, in ms (for deadline_ms). */
long long kx_s3_now_ms(void);

/* curl_global_init, once per process (kx_s3_handle_new calls it). */
void kx_s3_http_init(void);
CURL *kx_s3_handle_new(void);

/* Sends r. 0 with resp->status once the server answered (after the retries a 5xx or 429 gets);
 * -1 with io_error when it could not be reached or gave no answer by r->deadline_ms,
 * too_large when the body went over r->max_body. Free resp with kx_s3_response_free. */
int kx_s3_http(CURL *h, const kx_s3_config *cfg, const kx_s3_credentials *cred,
               const kx_s3_request *r, kx_s3_response *resp, kx_error *err);
void kx_s3_response_free(kx_s3_response *resp);

/* 0 for a 2xx answer, else -1 with *err naming S3, the request and the server's error:
 * unauthorized for 401/403, exists for 412, io_error otherwise. */
int kx_s3_status(const kx_s3_config *cfg, const kx_s3_request *r, const kx_s3_response *resp,
                 kx_error *err);

#endif
